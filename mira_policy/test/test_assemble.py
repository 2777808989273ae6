"""Assembled checkpoints: an ensemble's pick is the mean of its networks', the Transport is the chosen run's."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from mira_policy.agent import AgentConfig, MiraAgent
from mira_policy.assemble import AssemblyRefused, assemble, main, read_source
from mira_policy.checkpoints import checkpoint_digest, load_agent, write_run_info
from mira_policy.dataset import DemoDataset
from mira_policy.inference import Policy
from mira_policy.models import FCNConfig, PickConfig, TransportConfig
from mira_policy.synthetic import SyntheticConfig, synthetic_demonstration
from mira_policy.training import TrainConfig, save_checkpoint, train

SMALL = AgentConfig(
    pick=PickConfig(FCNConfig(out_channels=1, base_width=4, levels=2)),
    transport=TransportConfig(FCNConfig(out_channels=4, base_width=4, levels=2), crop_radius_px=4, n_rotations=8),
    fine_pairs=4,
    view_batch=4,
)


def trained_run(directory, seed: int, config: AgentConfig = SMALL):
    """A checkpoint and run.json as the training command leaves them (random weights of ``seed``)."""
    torch.manual_seed(seed)
    agent = MiraAgent(config)
    save_checkpoint(
        directory / "last.pt", agent, torch.optim.Adam(agent.parameters()), 10 * seed, np.random.default_rng(0)
    )
    write_run_info(directory, {"command": f"train --seed {seed}", "surface_offsets_m": {"pick": 0.001 * seed}}, config)
    return directory / "last.pt", agent.eval()


def scene_inputs():
    demo = synthetic_demonstration(np.random.default_rng(3), SyntheticConfig())
    rgb = (demo.rgb * 255).astype(np.uint8)
    return rgb, demo.depth_m, demo.views


def test_an_ensemble_picks_by_the_mean_of_its_networks_and_keeps_one_transport(tmp_path):
    (a_dir := tmp_path / "a").mkdir()
    (b_dir := tmp_path / "b").mkdir()
    a_path, a = trained_run(a_dir, 1)
    b_path, b = trained_run(b_dir, 2)
    assert (
        main(
            [
                "--pick-from",
                str(a_path),
                "--pick-from",
                str(b_path),
                "--transport-from",
                str(b_path),
                "--out",
                str(tmp_path / "ab"),
            ]
        )
        == 0
    )

    ensemble, step = load_agent(tmp_path / "ab" / "last.pt")
    assert ensemble.config.pick_ensemble == 2 and step == 0
    info = json.loads((tmp_path / "ab" / "run.json").read_text())
    assert [s["sha256"] for s in info["assembled_from"]["pick"]] == [
        checkpoint_digest(a_path.read_bytes()),
        checkpoint_digest(b_path.read_bytes()),
    ]
    assert info["assembled_from"]["transport"]["command"] == "train --seed 2"
    assert info["surface_offsets_m"] == {"pick": 0.002}  # the Transport's run's
    assert info["projection"] == "orthographic"

    policy = Policy.from_checkpoint(tmp_path / "ab" / "last.pt")
    prepared = policy.prepare(*scene_inputs())
    x = prepared.x
    mean = (a.pick_logits(x) + b.pick_logits(x)) / 2
    assert torch.allclose(ensemble.pick_logits(x), mean, atol=1e-5)
    assert not torch.allclose(mean, a.pick_logits(x), atol=1e-3)  # the two networks do differ
    pick = policy.pick(prepared)
    assert np.isclose(pick.value, float(mean[pick.view_index, pick.v, pick.u]), atol=1e-5)
    # The place is B's alone, for whatever pick it is asked about.
    for name, value in b.transport.state_dict().items():
        assert torch.equal(ensemble.transport.state_dict()[name], value)
    assert torch.allclose(
        ensemble.place_logits_in_view(x, pick.view_index, (pick.u, pick.v), 1),
        b.place_logits_in_view(x, pick.view_index, (pick.u, pick.v), 1),
    )

    # An ensemble as a source gives all its networks; one network's checkpoint keeps its old keys.
    (c_dir := tmp_path / "c").mkdir()
    c_path, c = trained_run(c_dir, 3)
    assert (
        main(
            [
                "--pick-from",
                str(tmp_path / "ab" / "last.pt"),
                "--pick-from",
                str(c_path),
                "--transport-from",
                str(a_path),
                "--out",
                str(tmp_path / "abc"),
            ]
        )
        == 0
    )
    abc, _ = load_agent(tmp_path / "abc" / "last.pt")
    assert abc.config.pick_ensemble == 3
    assert torch.allclose(abc.pick_logits(x), (a.pick_logits(x) + b.pick_logits(x) + c.pick_logits(x)) / 3, atol=1e-5)
    assert not any(k.startswith("extra_pick_nets") for k in a.state_dict())


def test_one_runs_pick_with_another_runs_transport(tmp_path):
    (a_dir := tmp_path / "a").mkdir()
    (b_dir := tmp_path / "b").mkdir()
    a_path, a = trained_run(a_dir, 1)
    b_path, b = trained_run(b_dir, 2)
    hybrid = assemble([read_source(b_path)], read_source(a_path))
    assert hybrid.config == SMALL
    x = Policy(hybrid, 0).prepare(*scene_inputs()).x
    assert torch.equal(hybrid.pick_logits(x), b.pick_logits(x))
    assert torch.equal(hybrid.place_logits_in_view(x, 0, (10, 10), 2), a.place_logits_in_view(x, 0, (10, 10), 2))


def test_sources_that_cannot_make_one_agent_are_refused_with_a_reason(tmp_path, capsys):
    (a_dir := tmp_path / "a").mkdir()
    (w_dir := tmp_path / "wide").mkdir()
    a_path, _ = trained_run(a_dir, 1)
    wide = dataclasses.replace(SMALL, pick=PickConfig(FCNConfig(out_channels=1, base_width=8, levels=2)))
    wide_path, _ = trained_run(w_dir, 2, wide)
    with pytest.raises(AssemblyRefused, match="pick network or inputs differ"):
        assemble([read_source(wide_path)], read_source(a_path))
    (p_dir := tmp_path / "persp").mkdir()
    persp_path, _ = trained_run(p_dir, 3)
    info = json.loads((p_dir / "run.json").read_text())
    (p_dir / "run.json").write_text(json.dumps({**info, "projection": "perspective"}))
    with pytest.raises(AssemblyRefused, match="perspective"):
        assemble([read_source(persp_path)], read_source(a_path))
    assert assemble([read_source(persp_path)], read_source(persp_path)).config == SMALL
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "last.pt").write_bytes(b"not a checkpoint")
    (tmp_path / "junk" / "run.json").write_text((a_dir / "run.json").read_text())
    for bad, reason in (
        (tmp_path / "missing.pt", "no such checkpoint"),
        (tmp_path / "junk" / "last.pt", "unreadable checkpoint"),
    ):
        assert main(["--pick-from", str(bad), "--transport-from", str(a_path), "--out", str(tmp_path / "out")]) == 2
        assert reason in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_training_refuses_an_assembled_ensemble():
    demos = [synthetic_demonstration(np.random.default_rng(1), SyntheticConfig())]
    agent = MiraAgent(dataclasses.replace(SMALL, pick_ensemble=2))
    with pytest.raises(ValueError, match="ensemble is not trained"):
        train(agent, DemoDataset(demos), TrainConfig(steps=1))
    with pytest.raises(ValueError, match="at least 1"):
        AgentConfig(pick_ensemble=0)
