import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

import mira_policy.training as training
from mira_policy.agent import AgentConfig, MiraAgent
from mira_policy.dataset import DemoDataset, InMemoryEpisodes
from mira_policy.models import FCNConfig, PickConfig, TransportConfig
from mira_policy.synthetic import SyntheticConfig, synthetic_demonstration
from mira_policy.training import TrainConfig, load_checkpoint, save_checkpoint, train

SYN = SyntheticConfig()


def small_agent(seed: int) -> MiraAgent:
    torch.manual_seed(seed)
    cfg = AgentConfig(
        pick=PickConfig(FCNConfig(out_channels=1, base_width=8, levels=3)),
        transport=TransportConfig(
            FCNConfig(out_channels=8, base_width=8, levels=3),
            crop_radius_px=8,
            n_rotations=SYN.n_rotations,
            coarse_factor=2,
        ),
        fine_pairs=4,  # of 4 views x 8 rotations: the coarse pass must rank the right pair high
        view_batch=4,
    )
    return MiraAgent(cfg)


def demos(n: int = 4):
    rng = np.random.default_rng(1)
    return [
        synthetic_demonstration(rng, SYN, pick_view=i % 4, place_view=(i + 1) % 4, rotation_bin=(2 * i + 1) % 8)
        for i in range(n)
    ]


def test_overfits_pick_and_place_pixel_view_and_rotation():
    episodes = demos()
    agent = small_agent(0)
    ds = DemoDataset(InMemoryEpisodes(episodes), n_negatives=2)
    losses = []
    train(agent, ds, TrainConfig(steps=120, learning_rate=3e-3, seed=0), progress=lambda p: losses.append(p.loss))
    assert np.mean(losses[-10:]) < 0.1 * np.mean(losses[:10])
    for demo in episodes:
        a = agent.act(demo.rgb, demo.depth_m, demo.views)
        assert (a.pick.view_index, a.pick.u, a.pick.v) == (demo.pick.view_index, demo.pick.u, demo.pick.v)
        q = demo.place
        assert (a.place.view_index, a.place.u, a.place.v, a.place.rotation_bin) == (
            q.view_index,
            q.u,
            q.v,
            q.rotation_bin,
        )


def test_without_multiview_negatives_only_the_positive_view_is_scored():
    agent = small_agent(0)
    ds = DemoDataset(InMemoryEpisodes(demos(1)), n_negatives=2)
    ex = ds.example(0, np.random.default_rng(0))
    dev = torch.device("cpu")
    with torch.no_grad():
        base = training.example_losses(agent, ex, False, 0.0, dev)
        ex.pick_inputs[1:] = torch.randn_like(ex.pick_inputs[1:])  # negatives must not matter
        ex.place_inputs[1:] = torch.randn_like(ex.place_inputs[1:])
        same = training.example_losses(agent, ex, False, 0.0, dev)
        with_neg = training.example_losses(agent, ex, True, 0.0, dev)
    assert torch.equal(base[0], same[0]) and torch.equal(base[1], same[1])
    assert not torch.equal(base[0], with_neg[0])


def _state(agent: MiraAgent) -> dict:
    return {k: v.clone() for k, v in agent.state_dict().items()}


def test_resume_from_checkpoint_reaches_the_uninterrupted_state(tmp_path: Path):
    ds = DemoDataset(InMemoryEpisodes(demos(2)), n_negatives=1)
    full = small_agent(0)
    r_full = train(
        full, ds, TrainConfig(steps=6, learning_rate=1e-3, checkpoint_dir=str(tmp_path / "a"), checkpoint_every=3)
    )
    assert r_full.resumed_from_step is None and r_full.steps_done == 6

    first = small_agent(0)
    train(first, ds, TrainConfig(steps=3, learning_rate=1e-3, checkpoint_dir=str(tmp_path / "b"), checkpoint_every=3))
    resumed = small_agent(99)  # different init: everything must come from the checkpoint
    cfg = TrainConfig(steps=6, learning_rate=1e-3, checkpoint_dir=str(tmp_path / "b"), checkpoint_every=3)
    r = train(resumed, ds, cfg)
    assert r.resumed_from_step == 3 and r.steps_done == 6
    a, b = _state(full), _state(resumed)
    assert all(torch.allclose(a[k], b[k], rtol=0, atol=1e-6) for k in a)
    assert any(not torch.equal(a[k], _state(small_agent(0))[k]) for k in a)  # training did move the weights


def test_keep_every_keeps_each_steps_checkpoint_beside_the_last(tmp_path: Path):
    ds = DemoDataset(InMemoryEpisodes(demos(2)), n_negatives=1)
    agent = small_agent(0)
    cfg = TrainConfig(steps=4, learning_rate=1e-3, checkpoint_dir=str(tmp_path), checkpoint_every=4, keep_every=2)
    train(agent, ds, cfg)
    assert sorted(p.name for p in tmp_path.glob("*.pt")) == ["last.pt", "step-000002.pt", "step-000004.pt"]
    states = {}
    for name, step in (("step-000002.pt", 2), ("step-000004.pt", 4), ("last.pt", 4)):
        loaded = small_agent(99)
        assert load_checkpoint(tmp_path / name, loaded) == step
        states[name] = _state(loaded)
    assert all(torch.equal(states["last.pt"][k], states["step-000004.pt"][k]) for k in states["last.pt"])
    assert any(not torch.equal(states["step-000002.pt"][k], states["last.pt"][k]) for k in states["last.pt"])


def test_checkpoint_write_is_atomic(tmp_path: Path, monkeypatch):
    agent = small_agent(0)
    opt = torch.optim.Adam(agent.parameters())
    rng = np.random.default_rng(5)
    path = tmp_path / "last.pt"
    save_checkpoint(path, agent, opt, 7, rng)

    def torn_save(obj, f):
        f.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(training.torch, "save", torn_save)
    with pytest.raises(OSError):
        save_checkpoint(path, agent, opt, 8, rng)
    monkeypatch.undo()
    assert [p.name for p in tmp_path.iterdir()] == ["last.pt"]  # no temporary file left behind
    other_rng = np.random.default_rng(0)
    assert load_checkpoint(path, small_agent(1), torch.optim.Adam(small_agent(1).parameters()), other_rng) == 7
    assert other_rng.integers(1 << 30) == np.random.default_rng(5).integers(1 << 30)


def test_mined_hard_views_are_the_candidates_the_model_scores_highest():
    agent = small_agent(0)
    ds = DemoDataset(InMemoryEpisodes(demos(1)), n_negatives=2, n_hard_negatives=1)
    cfg = TrainConfig(hard_mining_views=100, hard_pool=2)  # every candidate is scanned
    pick, place = training.mine_hard_views(agent, ds, 0, np.random.default_rng(0), cfg)
    demo, x = ds.source[0], ds.inputs(0)
    with torch.no_grad():
        pick_best = agent.pick_net(x).flatten(1).amax(1)
        tr = agent.transport
        query = tr.query(x[demo.pick.view_index : demo.pick.view_index + 1])
        place_best = (
            training.fft_correlate(
                tr.coarse_keys(tr.key(x)), tr.kernels(query, (demo.pick.u, demo.pick.v), coarse=True)
            )
            .flatten(1)
            .amax(1)
        )
    for mined, best, positive in ((pick, pick_best, demo.pick.view_index), (place, place_best, demo.place.view_index)):
        best[positive] = -float("inf")
        assert mined == [int(i) for i in torch.argsort(best, descending=True)[:2]]

    # a frozen pick keeps its hard views (none yet here, then the ones set) and scores no pick view
    frozen = TrainConfig(hard_mining_views=100, hard_pool=2, train_pick=False)
    calls = []
    agent.pick_net.register_forward_hook(lambda *_: calls.append(1))
    assert training.mine_hard_views(agent, ds, 0, np.random.default_rng(0), frozen) == ([], place)
    ds.set_hard_views(0, pick, place)
    assert training.mine_hard_views(agent, ds, 0, np.random.default_rng(0), frozen) == (pick, place)
    assert calls == []


def test_sampled_fine_rotations_keep_the_label_in_the_softmax():
    agent = small_agent(0)
    ds = DemoDataset(InMemoryEpisodes(demos(1)), n_negatives=2)
    ex = ds.example(0, np.random.default_rng(0))
    dev = torch.device("cpu")
    with torch.no_grad():
        full = training.example_losses(agent, ex, True, 0.0, dev, fine_place_negatives=False)[1]
        sampled = training.example_losses(
            agent, ex, True, 0.0, dev, fine_place_negatives=False, fine_place_rotations=3, rng=np.random.default_rng(1)
        )[1]
        # the same rotations by hand: the label's bin first, then the three drawn
        q = ex.place_label
        others = np.random.default_rng(1).choice([r for r in range(8) if r != q.rotation_bin], size=3, replace=False)
        tr = agent.transport
        logits = training.fft_correlate(
            tr.key(ex.place_inputs[:1]), tr.kernels(tr.query(ex.pick_view_input), ex.pick_uv)
        )[:, [q.rotation_bin, *others]]
        expected = training.place_loss(logits, 0, q.u, q.v, 0, False)
    assert torch.allclose(sampled, expected, atol=1e-5)
    assert sampled < full  # fewer candidates share the softmax


def test_resume_with_hard_mining_reaches_the_uninterrupted_state(tmp_path: Path):
    def run(agent: MiraAgent, steps: int, name: str) -> DemoDataset:
        ds = DemoDataset(InMemoryEpisodes(demos(2)), n_negatives=2, n_hard_negatives=1)
        cfg = TrainConfig(
            steps=steps, learning_rate=1e-3, checkpoint_dir=str(tmp_path / name), checkpoint_every=2,
            hard_mining_every=2, hard_mining_views=2, hard_pool=1, fine_place_rotations=3,
        )  # fmt: skip
        train(agent, ds, cfg)
        return ds

    full_agent = small_agent(0)
    full = run(full_agent, 5, "a")
    run(small_agent(0), 3, "b")
    resumed_agent = small_agent(99)
    resumed = run(resumed_agent, 5, "b")
    assert full.hard_views and resumed.hard_views == full.hard_views
    a, b = _state(full_agent), _state(resumed_agent)
    assert all(torch.allclose(a[k], b[k], rtol=0, atol=1e-6) for k in a)


def test_learning_rate_decays_linearly_to_the_final_rate():
    rates = []
    ds = DemoDataset(InMemoryEpisodes(demos(1)), n_negatives=1)
    cfg = TrainConfig(steps=5, learning_rate=1e-3, final_learning_rate=2e-4)
    train(small_agent(0), ds, cfg, progress=lambda p: rates.append(p.learning_rate))
    assert np.allclose(rates, [1e-3, 8e-4, 6e-4, 4e-4, 2e-4])
    assert training.learning_rate_at(TrainConfig(steps=5, learning_rate=1e-3), 3) == 1e-3


def test_with_coarse_networks_each_place_loss_trains_only_its_own_networks():
    torch.manual_seed(0)
    base = small_agent(0).config
    agent = MiraAgent(AgentConfig(base.pick, dataclasses.replace(base.transport, coarse_networks=True), base.inputs))
    ds = DemoDataset(InMemoryEpisodes(demos(1)), n_negatives=2)
    ex = ds.example(0, np.random.default_rng(0))
    tr = agent.transport
    for weight, trained, untouched in ((0.0, (tr.query, tr.key), (tr.coarse_query, tr.coarse_key)), (1.0, (), ())):
        agent.zero_grad(set_to_none=True)
        training.example_losses(agent, ex, True, weight, torch.device("cpu"))[1].backward()
        for net in (tr.query, tr.key, *((tr.coarse_query, tr.coarse_key) if weight else ())):
            assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in net.parameters())
        for net in untouched:
            assert all(p.grad is None for p in net.parameters())
    # the coarse term alone reaches the coarse networks and nothing of the full-resolution pass
    agent.zero_grad(set_to_none=True)
    full = training.example_losses(agent, ex, True, 1.0, torch.device("cpu"))[1]
    fine = training.example_losses(agent, ex, True, 0.0, torch.device("cpu"))[1]
    (full - fine).backward()
    assert all(p.grad is None or not p.grad.any() for p in (*tr.query.parameters(), *tr.key.parameters()))
    assert any(p.grad is not None and p.grad.any() for p in tr.coarse_key.parameters())
    # negatives in the coarse term only: the full-resolution one is over the positive view
    with torch.no_grad():
        q = ex.place_label
        positive_only = training.example_losses(agent, ex, True, 0.0, torch.device("cpu"), fine_place_negatives=False)
        kernels = tr.kernels(tr.query(ex.pick_view_input), ex.pick_uv)
        logits = training.fft_correlate(tr.key(ex.place_inputs[:1]), kernels)
        expected = training.place_loss(logits, 0, q.u, q.v, q.rotation_bin, False)
    assert torch.allclose(positive_only[1], expected, atol=1e-5)


def test_sampled_place_rotations_are_distinct_and_never_the_label():
    rng = np.random.default_rng(0)
    for label in (0, 7, 35):
        for _ in range(20):
            drawn = training.sampled_rotations(label, 36, 11, rng)
            assert len(set(drawn)) == 11 and label not in drawn and all(0 <= r < 36 for r in drawn)
    assert sorted(training.sampled_rotations(3, 8, 7, rng)) == [0, 1, 2, 4, 5, 6, 7]  # all the others
