"""The training command on tiny episodes in the on-disk format: checkpoint, run.json, resume."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil

import numpy as np
import pytest
import torch
from test_episodes import tiny_episode

from mira_policy.episodes import surface_offset_m, write_episode
from mira_policy.inference import Policy
from mira_policy.recipe import MIRA, RECIPES, Recipe
from mira_policy.train_cli import main

ONE_NETWORK = ["--pick-ensemble", "1"]
# The agent before the recipe's input and Transport switches: runs start from it to show a switch
# can be added to trained weights.
PLAIN = [
    *ONE_NETWORK,
    "--no-table-relative-depth",
    "--no-mask-table",
    "--no-pick-relief",
    "--no-grey-background",
    "--no-coarse-networks",
]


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
    assert main([*args, *ONE_NETWORK]) == 0
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "done" and info["steps_done"] == 2 and info["seed"] == 3
    assert info["episode_seeds"] == [0, 2] and info["command"].startswith("train --data")
    assert info["surface_offsets_m"]["place"] == pytest.approx(0.02, abs=1e-6)
    assert info["recipe_name"] == "mira" and info["recipe_overrides"] == {"steps": 2, "pick_ensemble": 1}
    assert main([*args[:4], "--steps", "3", *args[6:], *ONE_NETWORK]) == 0
    assert "resuming" in capsys.readouterr().out
    info = json.loads((out / "run.json").read_text())
    assert info["steps_done"] == 3 and info["earlier_runs"][0]["recipe"]["steps"] == 2
    policy = Policy.from_checkpoint(out / "last.pt")
    assert policy.step == 3 and policy.place_offset_m == pytest.approx(0.02, abs=1e-6)
    assert np.isfinite(policy.pick_offset_m)


def test_the_whole_recipe_round_trips_through_run_json(tmp_path):
    base = one_step_on_two_demos(tmp_path)
    overrides = ["--learning-rate", "0.002", "--no-rotation-augmentation", "--rotation-fill", "zeros"]
    assert main([*base, "--out", str(tmp_path / "a"), *ONE_NETWORK, *overrides]) == 0
    info = json.loads((tmp_path / "a" / "run.json").read_text())
    recipe = Recipe.from_dict(info["recipe"])
    expected = dataclasses.replace(
        MIRA,
        steps=1,
        negatives=1,
        pick_ensemble=1,
        learning_rate=0.002,
        rotation_augmentation=False,
        rotation_fill="zeros",
    )
    assert (
        recipe == expected and recipe.agent_config() == Policy.from_checkpoint(tmp_path / "a" / "last.pt").agent.config
    )
    with pytest.raises(ValueError, match="unknown recipe fields"):
        Recipe.from_dict({**info["recipe"], "turn_negatives": True})


def test_the_ablation_recipes_differ_from_mira_in_their_one_setting(tmp_path, capsys):
    differing = {
        name: {k for k, v in recipe.to_dict().items() if MIRA.to_dict()[k] != v} for name, recipe in RECIPES.items()
    }
    assert differing["mira"] == set() and differing["perspective"] == {"projection"}
    # without multi-view negatives there are none to batch or mine
    assert differing["no-multiview-negatives"] == {
        "multiview_negatives", "negatives", "place_negatives", "hard_negatives", "place_hard_negatives",
    }  # fmt: skip
    base = one_step_on_two_demos(tmp_path)
    assert main([*base[:-2], "--recipe", "no-multiview-negatives", "--out", str(tmp_path / "a"), *ONE_NETWORK]) == 0
    assert json.loads((tmp_path / "a" / "run.json").read_text())["recipe"]["multiview_negatives"] is False
    capsys.readouterr()
    assert main([*base, "--recipe", "perspective", "--out", str(tmp_path / "b"), *ONE_NETWORK]) == 1
    err = capsys.readouterr().err
    assert "trains on perspective views" in err and "orthographic" in err and not (tmp_path / "b" / "last.pt").exists()


def test_an_invalid_recipe_is_refused_before_any_step(tmp_path, capsys):
    base = one_step_on_two_demos(tmp_path)
    for bad, reason in (
        (["--no-table-relative-depth"], "mask_table needs table_relative_depth"),
        (["--pick-ensemble", "0"], "pick_ensemble must be >= 1"),
        (["--learning-rate", "nan"], "learning_rate must be finite"),
    ):
        with pytest.raises(SystemExit):
            main([*base, "--out", str(tmp_path / "x"), *bad])
        assert reason in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_an_ensemble_recipe_trains_each_network_resumes_mid_way_and_assembles(tmp_path, capsys):
    base = one_step_on_two_demos(tmp_path)
    out = tmp_path / "ensemble"
    args = [*base[:2], "--negatives", "1", "--place-negatives", "1", "--fine-place-rotations", "2", "--steps", "6",
            "--checkpoint-every", "3", "--keep-every", "3", "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    uninterrupted = torch.load(out / "member-2" / "last.pt", weights_only=True)["agent"]
    first_record = (out / "member-1" / "run.json").read_text()
    # What a kill during the second network's steps 4-6 leaves: its checkpoint of step 3, its
    # run.json still "training", nothing assembled.
    second = out / "member-2"
    shutil.copy(second / "step-000003.pt", second / "last.pt")
    record = json.loads((second / "run.json").read_text())
    record = {k: v for k, v in record.items() if k not in ("steps_done", "last_loss")} | {"status": "training"}
    (second / "run.json").write_text(json.dumps(record))
    (out / "last.pt").unlink()
    (out / "run.json").unlink()
    capsys.readouterr()
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert f"{out / 'member-1'} holds this network trained (6 steps); kept" in printed
    assert f"resuming from {second / 'last.pt'}" in printed
    assert (out / "member-1" / "run.json").read_text() == first_record  # the finished network untouched
    resumed = torch.load(second / "last.pt", weights_only=True)["agent"]
    assert all(torch.equal(resumed[k], uninterrupted[k]) for k in uninterrupted)  # as if never stopped
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "done" and info["recipe"]["pick_ensemble"] == 2 and info["train_wall_s"] > 0
    assert [s["checkpoint"] for s in info["assembled_from"]["pick"]] == [
        str(out / f"member-{i}" / "last.pt") for i in (1, 2)
    ]
    members = [json.loads((out / f"member-{i}" / "run.json").read_text()) for i in (1, 2)]
    assert [m["seed"] for m in members] == [0, 1] and all(m["steps_done"] == 6 for m in members)
    policy = Policy.from_checkpoint(out / "last.pt")
    assert policy.agent.config.pick_ensemble == 2
    assembled = policy.agent.state_dict()
    assert all(torch.equal(v, assembled[f"extra_pick_nets.0.{k[len('pick_net.') :]}"])
               for k, v in uninterrupted.items() if k.startswith("pick_net."))  # fmt: skip
    # run again when all is done: nothing is trained or rewritten
    files = {path: path.read_bytes() for path in out.rglob("*") if path.is_file()}
    assert main(args) == 0
    assert all(path.read_bytes() == data for path, data in files.items())
    # resumed with another recipe than steps: refused, the members' records keep theirs
    assert main([*args, "--learning-rate", "0.01"]) == 1
    assert "another recipe (learning_rate differ" in capsys.readouterr().err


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
    assert main([*args, *ONE_NETWORK, "--transport-width", "4", "--transport-levels", "2"]) == 0
    info = json.loads((out / "run.json").read_text())
    assert info["agent_config"]["transport"]["fcn"]["base_width"] == 4
    assert info["agent_config"]["transport"]["fcn"]["levels"] == 2 and info["recipe"]["place_negatives"] == 1
    policy = Policy.from_checkpoint(out / "last.pt")  # the sizes come back from run.json
    assert policy.agent.transport.config.fcn.base_width == 4
    capsys.readouterr()
    assert main([*args[:5], "2", *args[6:], *ONE_NETWORK]) == 1  # default sizes into a run of other sizes
    err = capsys.readouterr().err
    assert "another recipe (" in err and "transport_width, transport_levels differ" in err
    assert main([*args[:5], "2", *args[6:]]) == 1  # an ensemble into a run of one network
    assert "holds a run of 1 network" in capsys.readouterr().err


def one_step_on_two_demos(tmp_path) -> list[str]:
    """``train`` arguments for one step on two tiny demonstrations written under ``tmp_path``."""
    data = tmp_path / "demos"
    for seed in (0, 2):
        write_episode(data, tiny_episode(seed, with_capture=False))
    return ["--data", str(data), "--steps", "1", "--negatives", "1"]


def trained_run(base: list[str], out, *extra: str):
    """Train one step at lr 1e-2 (weights unlike a fresh start) into ``out``; its ``last.pt``."""
    assert main([*base, "--out", str(out), "--learning-rate", "1e-2", *extra]) == 0
    return out / "last.pt"


def restarted_at_lr0(base: list[str], source, out, *switches: str):
    """A one-step run at lr 0 into ``out`` from ``source`` with ``switches``: (source agent, new agent)."""
    lr0 = ["--learning-rate", "0", "--final-learning-rate", "0"]
    assert main([*base, "--out", str(out), *lr0, *switches, "--init-from", str(source)]) == 0
    return Policy.from_checkpoint(source).agent, Policy.from_checkpoint(out / "last.pt").agent


def test_init_from_starts_a_new_run_from_another_runs_weights(tmp_path, capsys):
    base = [*one_step_on_two_demos(tmp_path), *ONE_NETWORK]
    source = trained_run(base, tmp_path / "a", "--seed", "1")
    # lr 0: the one step changes nothing, so the new run holds exactly the weights it started from
    tuned = [
        "--seed",
        "2",
        "--learning-rate",
        "0",
        "--final-learning-rate",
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
    assert info["recipe"]["coarse_place_weight"] == 2.0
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


def test_a_run_may_have_the_pick_read_the_relief_and_the_transport_keep_the_depth(tmp_path):
    base = [*one_step_on_two_demos(tmp_path), *PLAIN]
    plain = trained_run(base, tmp_path / "plain")
    source, relief = restarted_at_lr0(base, plain, tmp_path / "relief", "--pick-relief")
    a = source.state_dict()
    assert all(torch.equal(a[k], w) for k, w in relief.state_dict().items())  # same weights (lr 0)
    config = relief.config
    assert config.inputs.pick_relief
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
    base = [*one_step_on_two_demos(tmp_path), *PLAIN]
    with pytest.raises(SystemExit):
        main([*base, "--out", str(tmp_path / "m"), "--mask-table"])
    assert "mask_table needs table_relative_depth" in capsys.readouterr().err
    plain = trained_run(base, tmp_path / "plain", "--table-relative-depth")
    source, masked = restarted_at_lr0(base, plain, tmp_path / "masked", "--table-relative-depth", "--mask-table")
    assert masked.config.inputs.mask_table and not source.config.inputs.mask_table
    assert json.loads((tmp_path / "masked" / "run.json").read_text())["agent_config"]["inputs"]["mask_table"]


def test_a_frozen_pick_keeps_its_weights_while_the_transport_learns(tmp_path, capsys):
    base = [*one_step_on_two_demos(tmp_path), *ONE_NETWORK]
    source = trained_run(base, tmp_path / "a")
    frozen = ["--out", str(tmp_path / "b"), "--learning-rate", "1e-2", "--freeze-pick", "--init-from", str(source)]
    assert main([*base, *frozen]) == 0
    a = Policy.from_checkpoint(source).agent.state_dict()
    b = Policy.from_checkpoint(tmp_path / "b" / "last.pt").agent.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a if k.startswith("pick_net."))
    assert not all(torch.equal(a[k], b[k]) for k in a if k.startswith("transport."))
    assert json.loads((tmp_path / "b" / "run.json").read_text())["freeze_pick"] is True
    capsys.readouterr()
    assert main([*base, "--out", str(tmp_path / "c"), "--freeze-pick"]) == 1  # nothing trained to keep
    assert "needs --init-from" in capsys.readouterr().err
    resumed = ["--out", str(tmp_path / "b"), "--learning-rate", "1e-2", "--init-from", str(source)]
    assert main([*base, *resumed]) == 1  # resumed without the switch it was trained with
    assert "freeze_pick=True" in capsys.readouterr().err


def test_a_run_may_give_trained_weights_coarse_networks_but_not_take_them_away(tmp_path, capsys):
    base = [*one_step_on_two_demos(tmp_path), *PLAIN]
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
    base = [*one_step_on_two_demos(tmp_path), *PLAIN]
    source = trained_run(base, tmp_path / "rendered")
    a, b = restarted_at_lr0(base, source, tmp_path / "grey", "--grey-background")
    assert a.config.inputs.no_surface_rgb is None and b.config.inputs.no_surface_rgb == 0.5
    assert all(torch.equal(a.state_dict()[k], v) for k, v in b.state_dict().items())


def test_a_run_may_measure_the_inputs_from_the_table_starting_from_weights_trained_otherwise(tmp_path, capsys):
    base = [*one_step_on_two_demos(tmp_path), *PLAIN]
    centred = trained_run(base, tmp_path / "centred")
    a, b = restarted_at_lr0(base, centred, tmp_path / "table", "--table-relative-depth")
    assert not a.config.inputs.table_relative and b.config.inputs.table_relative  # the checkpoint says which
    assert all(torch.equal(a.state_dict()[k], v) for k, v in b.state_dict().items())
    capsys.readouterr()  # resuming with the other inputs is refused: its weights adapted to these
    assert main([*base, "--out", str(tmp_path / "table")]) == 1
    err = capsys.readouterr().err
    assert "another recipe (" in err and "table_relative_depth" in err


def test_a_run_recorded_by_seed_only_is_not_resumed_on_a_dataset_that_gained_taught_episodes(tmp_path):
    from test_episodes import taught, tiny_episode

    from mira_policy.episodes import EpisodeDirectory, write_episode
    from mira_policy.train_cli import trained_on_other_episodes

    write_episode(tmp_path, tiny_episode(2, with_capture=False))
    before = {"episode_seeds": [2]}  # a run.json from before taught episodes
    assert not trained_on_other_episodes(before, EpisodeDirectory(tmp_path, 36))
    write_episode(tmp_path, taught(tiny_episode(5, with_capture=False)))
    source = EpisodeDirectory(tmp_path, 36)
    assert trained_on_other_episodes(before, source)
    assert not trained_on_other_episodes({"episode_names": source.names()}, source)
