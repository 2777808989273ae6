"""End to end, as the README's main command runs it: every node of the simulated cell in its own
process, the shipped checkpoint, and ``kit_once`` as a separate process against the graph.

The learned policy may miss; what is checked is that the cycle runs through every stage, that the
stage times are measured, and that kit_once's verdict is the simulator's own."""

from __future__ import annotations

import json
import os
import subprocess

import pytest
from graph_client import call, start_graph

from mira_bringup.demo import demo_nodes
from mira_bringup.executables import resolve_executable
from mira_interfaces.srv import EvaluateTask
from mira_policy.checkpoints import shipped_checkpoint

pytestmark = pytest.mark.graph
SEED = 1  # a test seed (odd): never a demonstration


def test_kit_once_runs_a_whole_cycle_and_reports_the_simulators_verdict(client_node):
    assert shipped_checkpoint("block-insertion", 10).is_file(), "the shipped checkpoint is missing"
    group = start_graph(demo_nodes("block-insertion", "in-distribution", SEED, fit_seconds=0.0))
    try:
        # a task the policy node has no model for: refused before the arm moves, naming what it serves
        refused = subprocess.run(
            [str(resolve_executable("mira_executor", "kit_once")), "--task", "juggling"],
            capture_output=True, text=True, timeout=120, env=os.environ.copy(),
        )  # fmt: skip
        assert refused.returncode == 1 and "bad_request" in refused.stdout, refused.stdout + refused.stderr
        assert "task 'juggling' has no model on the policy node (it serves ['block-insertion'])" in refused.stdout
        run = subprocess.run(
            [str(resolve_executable("mira_executor", "kit_once")), "--json"],
            capture_output=True,
            text=True,
            timeout=900,
            env=os.environ.copy(),
        )
        print(run.stdout[-3000:], run.stderr[-2000:])
        records = [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]
        assert records, f"kit_once printed no result (exit {run.returncode})"
        r = records[-1]
        assert run.returncode == (0 if r["success"] else 1)
        for stage in ("capture_s", "fit_s", "render_s", "policy_s"):
            assert r[stage] > 0.0, (stage, r)
        assert r["total_s"] >= r["capture_s"] + r["fit_s"]
        assert "kit cycle:" in run.stdout and "stages: capture" in run.stdout
        if r["cycle_success"]:
            assert r["motion_s"] > 0.0
            truth = call(client_node, EvaluateTask, "/mira_sim/evaluate", EvaluateTask.Request(), 10.0)
            assert truth.success
            assert r["task_solved"] == truth.task_succeeded  # kit_once reports what the simulator says
            assert r["success"] == truth.task_succeeded
        else:
            assert not r["success"] and r["message"]
        for name in ("sim_bridge", "capture_node", "nerf_node", "policy_node", "executor_node"):
            assert group[name].running(), f"{name} died during the cycle"
    finally:
        group.stop()
