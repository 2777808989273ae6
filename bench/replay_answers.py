"""Where the part went: a recorded test episode's pick and place answers replayed in its scene.

    python bench/replay_answers.py RESULTS.jsonl [--seeds 61 35 ...] [--all] [--slot-clearance-mm MM]

``bench/evaluate.py`` records the policy's answers (``T_base_tip_pick``, ``T_base_tip_place``) with
each episode. This rebuilds each episode's scene from its seed in an in-process pybullet cell
(the layout a seed names is the same there as in the bridge), runs the same suction primitive and
planner as the graph's executor (stopping where a move is blocked), and traces the part after every
waypoint: whether the cup holds it, how far it has moved in the cup's frame since the grip (slip),
and its offset from the goal (across and along the goal's axis, tilt and twist about it). It tells a
place that was wrong (the rigid transfer, where the answers would put a part held exactly as
gripped, is already far from the goal) from one lost on the way (slip in the cup, a drop, a part
knocked off by the release). By default only the failed episodes are replayed; ``--all`` replays
the successes too, so that the replay's agreement with the graph can be counted.

The replay starts from the cell's initial arm configuration, or with ``--after-capture`` from
where the graph's capture leaves the arm (the default circle's last view, planned from there as
the capture node plans it: the executor's plan, cup turn and refusals then match the graph's);
it runs the physics without the bridge's real-time pacing: its verdict can differ from the
graph's, and the table says where it does. Ends with one JSON line of the counts.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
from bench_common import (
    default_slot_clearance_mm,
    goal_pose,
    machine,
    offset_from_goal,
    rigid_transfer_error,
    sim_cell_config,
)

from mira_common.frames import rotation_angle
from mira_common.suction_primitive import cup_turn_deg


def read_records(path: Path, seeds: list[int] | None, everything: bool) -> list[dict]:
    records = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    chosen = []
    for r in records:
        if "T_base_tip_pick" not in r or "T_base_tip_place" not in r:
            continue  # recorded before the answers were, or stopped before the place was answered
        if seeds is not None and int(r["seed"]) not in seeds:
            continue
        if seeds is None and not everything and r.get("success"):
            continue
        chosen.append(r)
    return sorted(chosen, key=lambda r: int(r["seed"]))


def describe(offset: dict[str, float], prefix: str) -> str:
    return (
        f"{offset[f'{prefix}_across_mm']:.1f} mm across, {offset[f'{prefix}_along_mm']:+.1f} along, "
        f"tilt {offset[f'{prefix}_tilt_deg']:.1f} deg, twist {offset[f'{prefix}_twist_deg']:+.1f} deg"
    )


def lost_at(trace: list[dict]) -> str:
    """The first waypoint after the grip where the part was no longer held where it was gripped:
    dropped (not held before a waypoint switched the suction off) or slipped over 5 mm / 10 deg."""
    gripped = False
    for row in trace:
        if row["held"]:
            gripped = True
            if row["slip_mm"] > 5.0 or row["slip_deg"] > 10.0:
                return f"slipped by {row['name']}"
        elif gripped and not row["released"]:
            return f"dropped by {row['name']}"
    return ""


def arm_after_capture(q_home: np.ndarray) -> np.ndarray:
    """Where the capture node leaves the arm: the last view of the default circle, planned from ``q_home``."""
    from mira_common.cell_geometry import DEFAULT_T_FLANGE_CAMERA
    from mira_common.ur5 import UR5Model
    from mira_perception.capture_path import CirclePath, plan_capture

    return plan_capture(CirclePath(), UR5Model(), DEFAULT_T_FLANGE_CAMERA, q_home).joint_positions[-1]


def replay(executor, record: dict, after_capture: bool = False) -> dict:
    from mira_sim_bridge.layouts import reset_solvable_task
    from mira_sim_bridge.scripted_execution import run_pick_and_place

    cell = executor.cell
    reset_solvable_task(cell, record["task"], int(record["seed"]), record["distribution"])  # the bridge's scene
    if after_capture:
        cell.reset_joints(arm_after_capture(cell.joint_positions()))
    name, T_part_start, T_goal = goal_pose(cell)
    T_pick, T_place = np.array(record["T_base_tip_pick"]), np.array(record["T_base_tip_place"])
    transfer = rigid_transfer_error(T_goal, T_part_start, T_pick, T_place)
    trace: list[dict] = []
    T_tip_part_gripped: np.ndarray | None = None  # the part in the cup's frame when first held
    released = False  # a waypoint has switched the suction off

    def on_waypoint(_: int, waypoint) -> None:
        nonlocal T_tip_part_gripped, released
        released = released or waypoint.suction is False
        T_part, T_tip = cell.object_poses()[name], cell.true_tip_pose()
        T_tip_part = np.linalg.inv(T_tip) @ T_part
        held = cell.grasped_object() == name
        slip_mm = slip_deg = 0.0
        if held:
            if T_tip_part_gripped is None:
                T_tip_part_gripped = T_tip_part
            T0 = T_tip_part_gripped
            slip_mm = float(np.linalg.norm(T_tip_part[:3, 3] - T0[:3, 3]) * 1e3)
            slip_deg = math.degrees(rotation_angle(T0[:3, :3].T @ T_tip_part[:3, :3]))
        trace.append(
            {"name": waypoint.name, "held": held, "released": released, "slip_mm": slip_mm, "slip_deg": slip_deg}
            | offset_from_goal(T_goal, T_part, "part")
        )

    run = run_pick_and_place(cell, T_pick, T_place, executor, on_waypoint=on_waypoint)
    final = offset_from_goal(T_goal, cell.object_poses()[name], "final")
    return {
        "seed": int(record["seed"]),
        "graph_success": bool(record.get("success")),
        "graph_message": record.get("message", ""),
        "replay_success": run.success,
        "replay_message": run.message,
        "cup_turn_deg": cup_turn_deg(run.execution.alternative),
        "lost": lost_at(trace),
        "trace": trace,
        **transfer,
        **final,
    }


def turned(row: dict) -> str:
    return f" (cup turned {row['cup_turn_deg']:+d} deg)" if row["cup_turn_deg"] else ""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, help="bench/evaluate.py's per-episode JSON lines")
    parser.add_argument("--seeds", type=int, nargs="*", default=None, help="only these seeds (failed or not)")
    parser.add_argument("--all", action="store_true", help="replay the successes too")
    parser.add_argument("--slot-clearance-mm", type=float, default=None, help="default: the records' slot")
    parser.add_argument("--trace", action="store_true", help="print the part's offset after every waypoint")
    parser.add_argument(
        "--after-capture", action="store_true", help="start from where the capture leaves the arm, as the graph does"
    )
    args = parser.parse_args()
    if not args.results.is_file():
        print(f"replay_answers: no file {args.results}", file=sys.stderr)
        return 1
    records = read_records(args.results, args.seeds, args.all)
    if not records:
        print(
            f"replay_answers: no episode in {args.results} records its answers (T_base_tip_pick/place): "
            "records from bench/evaluate.py carry them",
            file=sys.stderr,
        )
        return 1
    slots = {r.get("slot_clearance_mm") for r in records}
    slot_mm = args.slot_clearance_mm or (slots.pop() if len(slots) == 1 else None) or default_slot_clearance_mm()

    from mira_sim_bridge.cell import SimCell  # pybullet only past the argument checks
    from mira_sim_bridge.scripted_execution import ExecutionConfig, WaypointExecutor

    executor = WaypointExecutor(SimCell(sim_cell_config(slot_mm)), config=ExecutionConfig(stop_when_blocked=True))
    rows = []
    print("| seed | graph | replay | lost | rigid transfer | settled | replay's verdict |")
    print("|---|---|---|---|---|---|---|")
    try:
        for record in records:
            row = replay(executor, record, args.after_capture)
            rows.append(row)
            print(
                f"| {row['seed']} | {int(row['graph_success'])} | {int(row['replay_success'])} | {row['lost'] or '-'} "
                f"| {describe(row, 'transfer')} | {describe(row, 'final')} | {row['replay_message']}{turned(row)} |",
                flush=True,
            )
            if args.trace:
                for t in row["trace"]:
                    held = "held" if t["held"] else "free"
                    print(f"|   | {t['name']} | {held} | slip {t['slip_mm']:.1f} mm {t['slip_deg']:.1f} deg "
                          f"| {describe(t, 'part')} | | |")  # fmt: skip
    finally:
        executor.cell.close()
    agree = sum(r["graph_success"] == r["replay_success"] for r in rows)
    lost = [r["seed"] for r in rows if r["lost"]]
    # A place the answers got right: held as gripped, it would land within what the 9 mm slot seats.
    transfer_ok = [r["seed"] for r in rows if r["transfer_across_mm"] < 6.0 and abs(r["transfer_twist_deg"]) < 10.0]
    print(
        f"\n{len(rows)} episodes replayed: the replay agrees with the graph on {agree}; "
        f"part lost on the way in {len(lost)}; rigid transfer within 6 mm and 10 deg of twist in {len(transfer_ok)}"
    )
    summary = {
        "bench": "replay_answers",
        "results": str(args.results),
        "episodes": len(rows),
        "graph_successes": sum(r["graph_success"] for r in rows),
        "replay_successes": sum(r["replay_success"] for r in rows),
        "agree": agree,
        "lost_on_the_way": lost,
        "transfer_within_6mm_10deg": transfer_ok,
        "median_transfer_across_mm": round(float(np.median([r["transfer_across_mm"] for r in rows])), 2),
        "median_transfer_tilt_deg": round(float(np.median([r["transfer_tilt_deg"] for r in rows])), 2),
        "median_abs_transfer_twist_deg": round(float(np.median([abs(r["transfer_twist_deg"]) for r in rows])), 2),
        "slot_clearance_mm": slot_mm,
        "after_capture": args.after_capture,
        "seeds": [r["seed"] for r in rows],
        "machine": machine(),
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
