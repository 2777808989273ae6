"""The training command on tiny episodes in the on-disk format: checkpoint, run.json, resume."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
import torch
from test_episodes import tiny_episode

from mira_policy.episodes import surface_offset_m, write_episode
from mira_policy.inference import Policy
from mira_policy.train_cli import main


def test_surface_offset_is_the_rendered_depth_beyond_the_tip():
    episode = tiny_episode(0)
    episode.depth_m[0, 4:8, 9:13] = 0.53  # around the pick label (10.4, 5.6) -> pixel (10, 6)
    assert surface_offset_m(episode.depth_m, episode.pick, "pick") == pytest.approx(0.03, abs=1e-6)


def test_place_offset_is_measured_from_the_goals_rim_not_its_cavity():
    episode = tiny_episode(0)
    u, v = episode.place.pixel()
    depth = np.full_like(episode.depth_m[episode.place.view_index], episode.place.depth_m - 0.01)  # rim
    depth[max(v - 2, 0) : v + 3, max(u - 2, 0) : u + 3] = episode.place.depth_m + 0.09  # a badly rendered slot
    episode.depth_m[episode.place.view_index] = depth
    # 1 cm in front of the tip, whatever the render shows in the cavity itself
    assert surface_offset_m(episode.depth_m, episode.place, "place") == pytest.approx(-0.01, abs=1e-6)


def test_train_writes_checkpoint_and_run_info_resumes_and_the_policy_applies_offsets(tmp_path, capsys):
    data, out = tmp_path / "demos", tmp_path / "ckpt"
    for seed in (0, 2):
        episode = tiny_episode(seed, with_capture=False)
        episode.depth_m[1] = episode.place.depth_m + 0.02  # the goal surface 2 cm beyond the place tip
        write_episode(data, episode)
    args = ["--data", str(data), "--out", str(out), "--steps", "2", "--seed", "3", "--checkpoint-every", "1"]
    assert main(args) == 0
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "done" and info["steps_done"] == 2 and info["seed"] == 3
    assert info["episode_seeds"] == [0, 2] and info["command"].startswith("train --data")
    assert info["surface_offsets_m"]["place"] == pytest.approx(0.02, abs=1e-6)
    assert main([*args[:4], "--steps", "3", *args[6:]]) == 0
    assert "resuming" in capsys.readouterr().out
    assert json.loads((out / "run.json").read_text())["steps_done"] == 3
    policy = Policy.from_checkpoint(out / "last.pt")
    assert policy.step == 3 and policy.place_offset_m == pytest.approx(0.02, abs=1e-6)
    assert np.isfinite(policy.pick_offset_m)


def test_train_refuses_a_dataset_holding_held_out_episodes(tmp_path, capsys):
    data = tmp_path / "demos"
    for seed in (0, 1001):
        write_episode(data, tiny_episode(seed, with_capture=False))
    assert main(["--data", str(data), "--out", str(tmp_path / "ckpt"), "--steps", "1"]) == 1
    assert "1001" in capsys.readouterr().err and not (tmp_path / "ckpt" / "last.pt").exists()


def test_train_sizes_the_transport_and_refuses_to_resume_other_sizes(tmp_path, capsys):
    data, out = tmp_path / "demos", tmp_path / "ckpt"
    for seed in (0, 2):
        write_episode(data, tiny_episode(seed, with_capture=False))
    args = ["--data", str(data), "--out", str(out), "--steps", "1", "--negatives", "1", "--place-negatives", "1"]
    assert main([*args, "--transport-width", "4", "--transport-levels", "2"]) == 0
    info = json.loads((out / "run.json").read_text())
    assert info["agent_config"]["transport"]["fcn"]["base_width"] == 4
    assert info["agent_config"]["transport"]["fcn"]["levels"] == 2 and info["place_negatives"] == 1
    policy = Policy.from_checkpoint(out / "last.pt")  # the sizes come back from run.json
    assert policy.agent.transport.config.fcn.base_width == 4
    capsys.readouterr()
    assert main([*args[:5], "2", *args[6:]]) == 1  # default sizes into a run of other sizes
    assert "another configuration" in capsys.readouterr().err


def one_step_on_two_demos(tmp_path) -> list[str]:
    """``train`` arguments for one step on two tiny demonstrations written under ``tmp_path``."""
    data = tmp_path / "demos"
    for seed in (0, 2):
        write_episode(data, tiny_episode(seed, with_capture=False))
    return ["--data", str(data), "--steps", "1", "--negatives", "1"]


def trained_run(base: list[str], out, *extra: str):
    """Train one step at lr 1e-2 (weights unlike a fresh start) into ``out``; its ``last.pt``."""
    assert main([*base, "--out", str(out), "--lr", "1e-2", *extra]) == 0
    return out / "last.pt"


def restarted_at_lr0(base: list[str], source, out, *switches: str):
    """A one-step run at lr 0 into ``out`` from ``source`` with ``switches``: (source agent, new agent)."""
    assert main([*base, "--out", str(out), "--lr", "0", *switches, "--init-from", str(source)]) == 0
    return Policy.from_checkpoint(source).agent, Policy.from_checkpoint(out / "last.pt").agent


def test_init_from_starts_a_new_run_from_another_runs_weights(tmp_path, capsys):
    base = one_step_on_two_demos(tmp_path)
    source = trained_run(base, tmp_path / "a", "--seed", "1")
    # lr 0: the one step changes nothing, so the new run holds exactly the weights it started from
    tuned = [
        "--seed",
        "2",
        "--lr",
        "0",
        "--place-negatives",
        "1",
        "--coarse-place-weight",
        "2",
        "--hard-negatives",
        "1",
    ]
    assert main([*base, "--out", str(tmp_path / "b"), *tuned, "--init-from", str(source)]) == 0
    assert main([*base, "--out", str(tmp_path / "c"), *tuned]) == 0
    a, b, c = (Policy.from_checkpoint(tmp_path / n / "last.pt").agent.state_dict() for n in "abc")
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)
    info = json.loads((tmp_path / "b" / "run.json").read_text())
    assert info["init_from"]["step"] == 1 and info["init_from"]["checkpoint"] == str(source)
    assert info["init_from"]["sha256"] == hashlib.sha256(source.read_bytes()).hexdigest()[:16]
    assert (tmp_path / "b" / "init.pt").read_bytes() == source.read_bytes()  # what training loaded
    assert info["coarse_place_weight"] == 2.0
    # trained weights rank hard views from step 0; a fresh run mines only once it has learnt something
    hard = {n: torch.load(tmp_path / n / "last.pt", weights_only=True)["hard_views"] for n in "bc"}
    assert hard["b"] and not hard["c"]
    # resuming keeps the record; a resume naming another source is refused
    assert (
        main([*base[:2], "--steps", "2", *base[4:], "--out", str(tmp_path / "b"), *tuned, "--init-from", str(source)])
        == 0
    )
    assert json.loads((tmp_path / "b" / "run.json").read_text())["init_from"]["step"] == 1
    capsys.readouterr()
    other_source = ["--init-from", str(tmp_path / "c" / "last.pt")]
    assert main([*base, "--out", str(tmp_path / "b"), *tuned, *other_source]) == 1
    assert "was not started from" in capsys.readouterr().err
    other = ["--transport-width", "4", "--init-from", str(source)]
    assert main([*base, "--out", str(tmp_path / "d"), *other]) == 1
    assert "another configuration" in capsys.readouterr().err
    assert main([*base, "--out", str(tmp_path / "e"), "--init-from", str(tmp_path / "nothing.pt")]) == 1


def test_a_run_may_have_the_transport_read_the_relief_from_weights_trained_without_it(tmp_path):
    base = one_step_on_two_demos(tmp_path)
    plain = trained_run(base, tmp_path / "plain")
    source, relief = restarted_at_lr0(base, plain, tmp_path / "relief", "--transport-relief")
    a = source.state_dict()
    assert all(torch.equal(a[k], w) for k, w in relief.state_dict().items())  # same weights (lr 0)
    config = relief.config  # ... reading other channels, as run.json says
    assert config.inputs.transport_relief and config.transport.fcn.input_channels == (0, 1, 2, 5, 4)
    assert config.pick.fcn.input_channels == (0, 1, 2, 3, 4)


def test_a_run_may_have_the_pick_read_the_relief_and_the_transport_keep_the_depth(tmp_path):
    base = one_step_on_two_demos(tmp_path)
    plain = trained_run(base, tmp_path / "plain")
    source, relief = restarted_at_lr0(base, plain, tmp_path / "relief", "--pick-relief")
    a = source.state_dict()
    assert all(torch.equal(a[k], w) for k, w in relief.state_dict().items())  # same weights (lr 0)
    config = relief.config
    assert config.inputs.pick_relief and not config.inputs.transport_relief
    assert config.pick.fcn.input_channels == (0, 1, 2, 5, 4)
    assert config.transport.fcn.input_channels == (0, 1, 2, 3, 4)
    x = torch.rand(2, 6, 32, 32)
    changed = x.clone()
    changed[:, 3] += 1.0  # the depth: only the Transport reads it now
    assert torch.equal(relief.pick_logits(x), relief.pick_logits(changed))
    changed = x.clone()
    changed[:, 5] += 1.0  # the relief: the pick reads it
    assert not torch.equal(relief.pick_logits(x), relief.pick_logits(changed))


def test_a_run_may_mask_the_table_of_weights_trained_without_it_only_with_table_relative_depth(tmp_path, capsys):
    base = one_step_on_two_demos(tmp_path)
    with pytest.raises(SystemExit):
        main([*base, "--out", str(tmp_path / "m"), "--mask-table"])
    assert "needs --table-relative-depth" in capsys.readouterr().err
    plain = trained_run(base, tmp_path / "plain", "--table-relative-depth")
    source, masked = restarted_at_lr0(base, plain, tmp_path / "masked", "--table-relative-depth", "--mask-table")
    assert masked.config.inputs.mask_table and not source.config.inputs.mask_table
    assert json.loads((tmp_path / "masked" / "run.json").read_text())["agent_config"]["inputs"]["mask_table"]


def test_a_frozen_pick_keeps_its_weights_while_the_transport_learns(tmp_path, capsys):
    base = one_step_on_two_demos(tmp_path)
    source = trained_run(base, tmp_path / "a")
    frozen = ["--out", str(tmp_path / "b"), "--lr", "1e-2", "--freeze-pick", "--init-from", str(source)]
    assert main([*base, *frozen]) == 0
    a = Policy.from_checkpoint(source).agent.state_dict()
    b = Policy.from_checkpoint(tmp_path / "b" / "last.pt").agent.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a if k.startswith("pick_net."))
    assert not all(torch.equal(a[k], b[k]) for k in a if k.startswith("transport."))
    assert json.loads((tmp_path / "b" / "run.json").read_text())["freeze_pick"] is True
    capsys.readouterr()
    assert main([*base, "--out", str(tmp_path / "c"), "--freeze-pick"]) == 1  # nothing trained to keep
    assert "needs --init-from" in capsys.readouterr().err
    resumed = ["--out", str(tmp_path / "b"), "--lr", "1e-2", "--init-from", str(source)]
    assert main([*base, *resumed]) == 1  # resumed without the switch it was trained with
    assert "freeze_pick=True" in capsys.readouterr().err


def test_a_run_may_give_trained_weights_coarse_networks_but_not_take_them_away(tmp_path, capsys):
    base = one_step_on_two_demos(tmp_path)
    plain = trained_run(base, tmp_path / "plain")
    # lr 0: the new run holds the plain weights, its coarse networks copies of the query and key
    source, b = restarted_at_lr0(base, plain, tmp_path / "coarse", "--coarse-networks")
    a = source.state_dict()
    assert b.config.transport.coarse_networks
    assert all(torch.equal(a[k], b.state_dict()[k]) for k in a)
    for name, value in b.transport.coarse_key.state_dict().items():
        assert torch.equal(value, a[f"transport.key.{name}"])
    capsys.readouterr()
    dropped = ["--out", str(tmp_path / "dropped"), "--init-from", str(tmp_path / "coarse" / "last.pt")]
    assert main([*base, *dropped]) == 1
    assert "coarse Transport networks" in capsys.readouterr().err


def test_a_run_may_read_no_surface_pixels_as_grey_starting_from_weights_trained_otherwise(tmp_path):
    base = one_step_on_two_demos(tmp_path)
    source = trained_run(base, tmp_path / "rendered")
    a, b = restarted_at_lr0(base, source, tmp_path / "grey", "--no-surface-grey")
    assert a.config.inputs.no_surface_rgb is None and b.config.inputs.no_surface_rgb == 0.5
    assert all(torch.equal(a.state_dict()[k], v) for k, v in b.state_dict().items())


def test_a_run_may_measure_the_inputs_from_the_table_starting_from_weights_trained_otherwise(tmp_path, capsys):
    base = one_step_on_two_demos(tmp_path)
    centred = trained_run(base, tmp_path / "centred")
    a, b = restarted_at_lr0(base, centred, tmp_path / "table", "--table-relative-depth")
    assert not a.config.inputs.table_relative and b.config.inputs.table_relative  # the checkpoint says which
    assert all(torch.equal(a.state_dict()[k], v) for k, v in b.state_dict().items())
    capsys.readouterr()  # resuming with the other inputs is refused: its weights adapted to these
    assert main([*base, "--out", str(tmp_path / "table")]) == 1
    assert "another configuration" in capsys.readouterr().err
