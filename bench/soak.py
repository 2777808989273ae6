"""Soak: many kit cycles back to back in one running graph, with every node's resources sampled.

    python bench/soak.py [--cycles 30] [--seed-offset 100] [--fit-iterations N] [--cycle-timeout-s 3600]

Brings up the simulated cell (bridge, capture, NeRF, policy, executor; each its own process, the
cell's defaults unless a fit budget is given) and runs ``--cycles`` ``/mira/kit`` cycles through
the executor node, as ``kit_once`` does: before each, the scene is reset to a fresh test layout,
the distributions alternating (in, out, in, ...; test seeds from ``--seed-offset``). Each cycle's
outcome, failure reason (``mira_common.cycle_failure``), stage times and the longest gap in
``/joint_states`` that the graph's own arm clients saw inside a move are written to
``--records`` as they end, with every node's resident memory, open file descriptors and threads
sampled after the cycle. A cycle that does not end within ``--cycle-timeout-s`` is a hang; a
node that exits is started again and counted (no cycle may need that). Ends with a table and one
JSON line: cycles, successes, hangs, node_restarts, failures_by_reason, rss_growth_ratio and
fd_growth_ratio (largest per-node ratio at the last cycle over cycle 5, or over the first cycle in
shorter runs), max_joint_states_gap_s, and the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from bench_common import machine, private_dds_domain
from graph_evaluation import (
    STAGES,
    NodeProcesses,
    append_result,
    evaluator_node,
    exit_on_sigterm,
    failures_by_reason,
    stage_medians,
)

from mira_bringup.stack import stack_with
from mira_common.action_call import ActionServerGone, ActionServerUnavailable
from mira_common.cycle_failure import FailureReason, is_plumbing
from mira_common.fit_budget import add_fit_budget_arguments, fit_budget_from_arguments
from mira_common.service_call import ServiceError
from mira_policy.checkpoints import data_root
from mira_policy.seeds import split_seed

DISTRIBUTIONS = ("in-distribution", "out-of-distribution")
BASELINE_CYCLE = 5  # resources are compared with this cycle's (the first ones warm caches up)


def node_resources(pid: int) -> dict[str, float]:
    """Resident memory (MB), open file descriptors and threads of a process (with its children's
    memory not counted); empty when it is gone."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
        fds = len(os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        return {}
    fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
    return {
        "rss_mb": round(int(fields["VmRSS"].split()[0]) / 1024.0, 1),
        "fds": fds,
        "threads": int(fields["Threads"]),
    }


def growth(cycles: list[dict], key: str) -> tuple[float | None, str]:
    """Largest per-node ratio of ``key`` at the last cycle over the baseline cycle, and that node."""
    if len(cycles) < 2:
        return None, ""
    base = cycles[min(BASELINE_CYCLE, len(cycles)) - 1]["resources"]
    last = cycles[-1]["resources"]
    ratios = {n: last[n][key] / base[n][key] for n in last if n in base and base[n].get(key)}
    if not ratios:
        return None, ""
    node = max(ratios, key=ratios.get)
    return round(ratios[node], 3), node


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=30)
    parser.add_argument("--seed-offset", type=int, default=100, help="first test seed index (seed 2 (offset + i) + 1)")
    parser.add_argument("--cycle-timeout-s", type=float, default=3600.0, help="a cycle still running then is a hang")
    parser.add_argument("--records", type=Path, default=None, help="JSON lines, one per cycle (default under data/)")
    add_fit_budget_arguments(parser, "a short fit soaks the plumbing faster; the score is then not the cell's")
    args = parser.parse_args()
    budget = fit_budget_from_arguments(parser, args)
    if args.cycles < 1:
        parser.error("--cycles must be at least 1")
    exit_on_sigterm()
    private_dds_domain()
    records_path = args.records or data_root() / "results" / f"soak-{time.strftime('%Y%m%d-%H%M%S')}.jsonl"
    processes = NodeProcesses(
        stack_with("sim-full", {"console_node": {"port": 0}}), records_path.with_suffix(".nodes.log")
    )
    if not processes.start():
        return 1
    cycles: list[dict] = []
    restarts = 0
    with evaluator_node(processes) as node:
        for i in range(args.cycles):
            distribution = DISTRIBUTIONS[i % 2]
            seed = split_seed("test", args.seed_offset + i)
            t0 = time.monotonic()
            hang = False
            try:
                record = node.kit_episode("block-insertion", distribution, seed, budget, 0, args.cycle_timeout_s)
            except (ActionServerGone, ActionServerUnavailable) as exc:
                record = {"seed": seed, "distribution": distribution, "success": False, "message": str(exc),
                          "failure_reason": FailureReason.NODE_LEFT}  # fmt: skip
            except TimeoutError as exc:  # the cycle did not end in time (it was cancelled)
                hang = True
                record = {"seed": seed, "distribution": distribution, "success": False, "message": str(exc),
                          "failure_reason": "hang"}  # fmt: skip
            except ServiceError as exc:
                record = {"seed": seed, "distribution": distribution, "success": False, "message": str(exc),
                          "failure_reason": FailureReason.NO_ANSWER}  # fmt: skip
            pids = {name: p.process.pid for name, p in processes.group.nodes.items()}
            dead = processes.group.failed()
            record.update(
                cycle=i + 1,
                hang=hang,
                wall_s=round(time.monotonic() - t0, 1),
                resources={name: node_resources(pid) for name, pid in pids.items()},
                fit_budget={"seconds": budget.seconds, "iterations": budget.iterations},
            )
            if dead:
                restarts += len(dead)
                record["nodes_exited"] = dead
                if not processes.mend(seed, [record]):
                    append_result(records_path, record)
                    return 1
            append_result(records_path, record)
            cycles.append(record)
            res = " ".join(
                f"{n} {r.get('rss_mb', '-')}MB/{r.get('fds', '-')}fd" for n, r in record["resources"].items()
            )
            verdict = "SUCCESS" if record["success"] else f"FAILURE ({record.get('failure_reason')})"
            print(f"[{i + 1}/{args.cycles}] seed {seed} {distribution}: {verdict}, "
                  f"{record.get('times_s', {}).get('total', record['wall_s'])} s; {res}", flush=True)  # fmt: skip

    print("\n| cycle | seed | success | failure reason | total s | max /joint_states gap s |")
    print("|---|---|---|---|---|---|")
    for r in cycles:
        print(f"| {r['cycle']} | {r['seed']} | {int(r['success'])} | {r.get('failure_reason', '')} | "
              f"{r.get('times_s', {}).get('total', '')} | {r.get('max_joint_states_gap_s', '')} |")  # fmt: skip
    rss_ratio, rss_node = growth(cycles, "rss_mb")
    fd_ratio, fd_node = growth(cycles, "fds")
    failures = failures_by_reason(cycles)
    summary = {
        "bench": "soak",
        "cycles": len(cycles),
        "successes": sum(bool(r["success"]) for r in cycles),
        "hangs": sum(bool(r["hang"]) for r in cycles),
        "node_restarts": restarts,
        "failures_by_reason": failures,
        "plumbing_failures": sum(n for reason, n in failures.items() if is_plumbing(reason) or reason == "hang"),
        "rss_growth_ratio": rss_ratio,
        "rss_growth_node": rss_node,
        "fd_growth_ratio": fd_ratio,
        "fd_growth_node": fd_node,
        "max_joint_states_gap_s": max((r.get("max_joint_states_gap_s", 0.0) for r in cycles), default=None),
        **stage_medians(cycles),
        "stages": list(STAGES),
        "seeds": [r["seed"] for r in cycles],
        "fit_budget": {"seconds": budget.seconds, "iterations": budget.iterations},
        "records": str(records_path),
        "machine": machine(),
    }
    print(json.dumps(summary))
    return 0 if not summary["hangs"] and not summary["node_restarts"] else 1


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        print("soak: interrupted; the cycles so far are in the records", file=sys.stderr)
        sys.exit(130)
