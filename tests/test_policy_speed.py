"""bench/policy_speed.py --checkpoint times the checkpoint's own networks, not the default sizes."""

from __future__ import annotations

import numpy as np
import torch
from bench_modules import bench_module

from mira_policy.agent import AgentConfig, MiraAgent
from mira_policy.checkpoints import checkpoint_digest, write_run_info
from mira_policy.models import FCNConfig, PickConfig, TransportConfig
from mira_policy.training import save_checkpoint

SMALL_ENSEMBLE = AgentConfig(
    pick=PickConfig(FCNConfig(out_channels=1, base_width=4, levels=2)),
    transport=TransportConfig(FCNConfig(out_channels=4, base_width=4, levels=2), crop_radius_px=4, n_rotations=8),
    fine_pairs=4,
    view_batch=4,
    pick_ensemble=2,
)


def test_a_checkpoint_is_timed_with_its_sizes_and_ensemble(tmp_path):
    torch.manual_seed(0)
    agent = MiraAgent(SMALL_ENSEMBLE)
    path = tmp_path / "last.pt"
    save_checkpoint(path, agent, torch.optim.Adam(agent.parameters()), 1, np.random.default_rng(0))
    write_run_info(tmp_path, {"command": "assemble"}, SMALL_ENSEMBLE)
    with bench_module("policy_speed") as policy_speed:
        result = policy_speed.main(["--grid-k", "2", "--repeats", "1", "--checkpoint", str(path)])
        default = policy_speed.main(["--grid-k", "2", "--repeats", "1"])
    assert result["views"] == 4
    assert result["pick_ensemble"] == 2 and result["n_rotations"] == 8
    assert result["parameters"] == agent.parameter_counts()
    assert result["checkpoint_sha256"] == checkpoint_digest(path.read_bytes())
    assert result["pick_s"] > 0 and result["place_s"] > 0
    # without --checkpoint the default sizes are timed: other networks altogether
    assert default["parameters"] != result["parameters"] and default["checkpoint"] is None
