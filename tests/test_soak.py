"""A short soak in CI: kit cycles back to back in one graph end on their own, each with a reason
from the fixed list and none on plumbing, no node restarts, and the graph's own arm clients see
no gap in /joint_states of 250 ms or more (the stall rclpy's MultiThreadedExecutor caused)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mira_common.cycle_failure import FailureReason, is_plumbing

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[1]


def test_a_short_soak_ends_every_cycle_with_a_reason_and_no_stall(tmp_path):
    records = tmp_path / "soak.jsonl"
    env = {**os.environ, "MIRA_BENCH_DOMAIN_ID": os.environ["ROS_DOMAIN_ID"]}
    run = subprocess.run(
        [
            sys.executable,
            str(ROOT / "bench/soak.py"),
            "--cycles",
            "2",
            "--fit-iterations",
            "30",
            "--records",
            str(records),
        ],
        capture_output=True,
        text=True,
        timeout=1500,
        env=env,
    )
    print(run.stdout[-4000:], run.stderr[-3000:])
    lines = [line for line in run.stdout.splitlines() if line.startswith("{")]
    assert lines, f"soak printed no summary (exit {run.returncode})"
    summary = json.loads(lines[-1])
    assert run.returncode == 0, summary
    assert summary["cycles"] == 2 and summary["hangs"] == 0 and summary["node_restarts"] == 0
    known = {reason.value for reason in FailureReason}
    assert set(summary["failures_by_reason"]) <= known, summary["failures_by_reason"]
    assert not any(is_plumbing(reason) for reason in summary["failures_by_reason"]), summary["failures_by_reason"]
    assert summary["max_joint_states_gap_s"] < 0.25, summary["max_joint_states_gap_s"]
    cycles = [json.loads(line) for line in records.read_text().splitlines()]
    assert [c["cycle"] for c in cycles] == [1, 2]
    for c in cycles:
        assert set(c["resources"]) == {
            "sim_bridge",
            "capture_node",
            "nerf_node",
            "policy_node",
            "executor_node",
            "teach_node",
            "console_node",
        }
        assert all(r["rss_mb"] > 0 and r["fds"] > 0 and r["threads"] > 0 for r in c["resources"].values())
        assert c["fit_iterations"] == 30 and c["times_s"]["capture"] > 0 and c["times_s"]["fit"] > 0
