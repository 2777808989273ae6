"""The named recipes: what they build, and what they refuse."""

from __future__ import annotations

import dataclasses

import pytest

from mira_policy.checkpoints import shipped_checkpoint
from mira_policy.inference import Policy
from mira_policy.recipe import MIRA, Recipe


def test_the_mira_recipe_builds_the_shipped_models_networks():
    shipped = Policy.from_checkpoint(shipped_checkpoint("block-insertion", 10)).agent.config
    assert shipped == dataclasses.replace(MIRA.agent_config(), pick_ensemble=MIRA.pick_ensemble)


def test_the_training_loop_gets_the_recipes_settings_and_the_runs_own():
    config = MIRA.train_config(7, checkpoint_dir="/tmp/x", device="cpu")
    assert (config.seed, config.steps, config.learning_rate, config.final_learning_rate) == (7, 2000, 1e-3, 3e-5)
    assert config.hard_mining_every == 100 and not config.fine_place_negatives and config.checkpoint_dir == "/tmp/x"
    # nothing to mine without negatives, or without hard ones
    assert dataclasses.replace(MIRA, multiview_negatives=False).train_config(0).hard_mining_every == 0
    unmined = dataclasses.replace(MIRA, hard_negatives=0, place_hard_negatives=0)
    assert unmined.train_config(0).hard_mining_every == 0


@pytest.mark.parametrize(
    ("fields", "reason"),
    [
        ({"steps": 0}, "steps must be >= 1"),
        ({"negatives": -1}, "negatives must be >= 0"),
        ({"table_relative_depth": False}, "mask_table needs table_relative_depth"),
        ({"rotation_fill": "mirror"}, "rotation_fill must be one of"),
        ({"projection": "fisheye"}, "projection must be one of"),
        ({"learning_rate": float("inf")}, "learning_rate must be finite"),
        ({"final_learning_rate": float("nan")}, "final_learning_rate must be finite"),
        ({"pick_offset_px": -1.0}, "pick_offset_px must be finite and >= 0"),
    ],
)
def test_an_impossible_recipe_names_the_field(fields, reason):
    with pytest.raises(ValueError, match=reason):
        Recipe(**fields)
