"""``make_model`` on a dataset that holds its demonstrations: train with the recipe, write the card
from the records, bring it up to date after an evaluation; refuse to go on without the data."""

from __future__ import annotations

import json

import pytest
from test_episodes import tiny_episode

from mira_policy.checkpoints import checkpoint_digest
from mira_policy.episodes import write_episode
from mira_policy.inference import Policy
from mira_policy.make_model import main


def test_make_model_trains_the_recipe_and_writes_the_card_from_the_records(tmp_path, capsys):
    data, out = tmp_path / "taught", tmp_path / "model"
    for seed in (0, 2, 4):
        write_episode(data, tiny_episode(seed, with_capture=False))
    small = ["--steps", "1", "--negatives", "1", "--place-negatives", "1", "--pick-ensemble", "1"]
    args = ["--task", "block-insertion", "--demos", "2", "--data", str(data), "--out", str(out), "--no-collect"]
    assert main([*args, *small]) == 0
    info = json.loads((out / "run.json").read_text())
    assert info["episode_seeds"] == [0, 2] and info["task"] == "block-insertion" and info["recipe_name"] == "mira"
    assert info["demonstration_fits"] == {}  # the tiny episodes record no fit iterations
    card = (out / "MODEL_CARD.md").read_text()
    sha = checkpoint_digest((out / "last.pt").read_bytes())
    assert card.startswith("# block-insertion, 2 demonstrations") and sha in card
    assert "`mira` with `steps=1`" in card and info["command"] in card
    assert "Not scored yet" in card and "--distribution out-of-distribution" in card
    assert Policy.from_checkpoint(out / "last.pt").step == 1

    # an evaluation of these weights beside the checkpoint, as bench/evaluate.py writes it
    summary = {
        "bench": "evaluate", "task": "block-insertion", "distribution": "in-distribution", "episodes": 4,
        "successes": 3, "success_rate": 0.75, "seeds": [201, 203, 205, 207], "checkpoint_sha256": sha,
        "fit_iterations": 800, "fit_seconds": 0.0, "runner": "kit", "failures_by_reason": {"place_missed": 1},
    }  # fmt: skip
    (out / "evaluation-block-insertion-in-distribution.json").write_text(json.dumps(summary))
    stale = {**summary, "distribution": "out-of-distribution", "checkpoint_sha256": "0" * 16}
    (out / "evaluation-block-insertion-out-of-distribution.json").write_text(json.dumps(stale))
    record = (out / "run.json").read_text()
    assert main([*args, *small]) == 0  # trained already: the card is brought up to date
    assert (out / "run.json").read_text() == record  # and the record kept as it was
    card = (out / "MODEL_CARD.md").read_text()
    assert "| in-distribution | 3/4 (75 %) | 201, 203, 205, 207 | 800-iteration fits | kit |" in card
    assert "out-of-distribution |" not in card  # a summary of other weights is not this model's score
    assert "- `place_missed`: 1 episode(s)" in card and "Not scored yet" not in card
    assert capsys.readouterr().out.count("make_model: ") >= 4


def test_make_model_without_enough_demonstrations_and_no_collection_says_so(tmp_path, capsys):
    data = tmp_path / "taught"
    write_episode(data, tiny_episode(0, with_capture=False))
    args = ["--task", "block-insertion", "--demos", "10", "--data", str(data), "--out", str(tmp_path / "m")]
    assert main([*args, "--no-collect"]) == 1
    assert "holds 1 of 10 demonstrations" in capsys.readouterr().err and not (tmp_path / "m").exists()


def test_make_model_checks_its_training_options_before_collecting_anything(tmp_path, capsys):
    args = ["--task", "block-insertion", "--demos", "10", "--data", str(tmp_path / "d"), "--out", str(tmp_path / "m")]
    with pytest.raises(SystemExit):
        main([*args, "--stepz", "5"])
    assert "unrecognized arguments: --stepz" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([*args, "--no-table-relative-depth"])
    assert "mask_table needs table_relative_depth" in capsys.readouterr().err
    assert not (tmp_path / "d").exists() and not (tmp_path / "m").exists()
