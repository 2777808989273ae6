"""How far off a place may be and still be seated: the oracle's pick-and-place with its place pose
perturbed by known errors, executed in the sim cell.

Run: ``. ./env.sh && python bench/place_tolerance.py [--task block-insertion] [--layouts 6]``.

The policy's answers miss by a few millimetres and tens of degrees (``bench/policy_fit.py``'s rigid
transfer), and some of those are seated (the slot's walls straighten the part) while others, no
farther off, are not. This measures the forgiveness itself, with no policy and no NeRF: for each
layout (validation seeds, odd from 1001, as ``collect_demos --split validation`` uses) the verified
oracle's place pose is turned or shifted, in the goal's frame, by one error at a time, and the
primitive is run from the same state (pybullet save/restore), executed as a test episode is
(stopping, part held, where a move is blocked). Errors, all about or from the tip point at the
place (where the policy's answer puts it):

- ``across``: the tip shifted across the goal's axis (random heading), mm;
- ``along``: shifted along it (positive: released higher, negative: pushed into the slot), mm;
- ``tilt``: turned about a random horizontal axis of the goal frame, deg;
- ``twist``: turned about the goal's axis (random sign), deg.

Prints the seated count per error and magnitude and ends with one JSON line (``seated`` keyed
``KIND_MAGNITUDE``, and per kind the largest magnitude at which every layout was seated).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np
from bench_common import default_slot_clearance_mm, machine, sim_cell_config

from mira_common.frames import carried_pose, rotated_about_point, rotation_about_axis, translation
from mira_policy.seeds import validation_seed

PERTURBATIONS: dict[str, tuple[float, ...]] = {
    "none": (0.0,),
    "across": (2.0, 4.0, 6.0, 9.0, 12.0),
    "along": (-3.0, 5.0, 10.0),
    "tilt": (5.0, 10.0, 15.0, 20.0, 30.0),
    "twist": (2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 15.0),
}


def perturbed_place(
    T_base_tip_place: np.ndarray, T_base_goal: np.ndarray, kind: str, magnitude: float, rng
) -> np.ndarray:
    """The place tip pose with one error applied in the goal's frame, about the tip point."""
    R_goal = T_base_goal[:3, :3]
    heading = rng.uniform(-math.pi, math.pi)
    horizontal = R_goal @ np.array([math.cos(heading), math.sin(heading), 0.0])
    if kind == "none":
        return T_base_tip_place.copy()
    if kind == "across":
        return translation(horizontal * magnitude * 1e-3) @ T_base_tip_place
    if kind == "along":
        return translation(R_goal[:, 2] * magnitude * 1e-3) @ T_base_tip_place
    if kind == "tilt":
        R = rotation_about_axis(horizontal, math.radians(magnitude))
    elif kind == "twist":
        R = rotation_about_axis(R_goal[:, 2], math.radians(magnitude) * rng.choice([-1.0, 1.0]))
    else:
        raise ValueError(f"unknown perturbation {kind!r}")
    return rotated_about_point(T_base_tip_place, R, T_base_tip_place[:3, 3])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="block-insertion")
    parser.add_argument("--distribution", default="in-distribution")
    parser.add_argument("--layouts", type=int, default=20, help="validation seeds from 1001")
    parser.add_argument(
        "--slot-clearance-mm",
        type=float,
        default=default_slot_clearance_mm(),
        help="block-insertion's slot clearance per side (default: the task's, 9 mm as Ravens' fixture; "
        "3: the slot before 2026-12-19)",
    )
    args = parser.parse_args()

    from mira_sim_bridge.cell import SimCell
    from mira_sim_bridge.scripted_execution import ExecutionConfig, WaypointExecutor, run_pick_and_place

    executor = WaypointExecutor(
        SimCell(sim_cell_config(args.slot_clearance_mm)), config=ExecutionConfig(stop_when_blocked=True)
    )
    cell = executor.cell
    seeds = [validation_seed(i) for i in range(args.layouts)]
    seated: dict[tuple[str, float], list[bool]] = {}
    start = time.monotonic()
    for seed in seeds:
        cell.reset_task(args.task, seed, args.distribution)
        oracle = cell.verified_oracle(executor)
        T_pick, T_place = oracle.poses.T_base_tip_pick, oracle.poses.T_base_tip_place
        T_part = cell.object_poses()[oracle.poses.object_name]
        T_goal = carried_pose(T_pick, T_place, T_part)
        for kind, magnitudes in PERTURBATIONS.items():
            for magnitude in magnitudes:
                rng = np.random.default_rng([seed, len(kind), int(magnitude * 10) % 1000])
                T_try = perturbed_place(T_place, T_goal, kind, magnitude, rng)
                run = cell.trial(lambda T_pick=T_pick, T_try=T_try: run_pick_and_place(cell, T_pick, T_try, executor))
                seated.setdefault((kind, magnitude), []).append(run.success)
                print(
                    f"seed {seed} {kind} {magnitude:g}: {'seated' if run.success else 'missed'} ({run.message})",
                    flush=True,
                )
    wall_s = time.monotonic() - start
    print()
    print(f"| error ({args.task}, {args.distribution}, {len(seeds)} layouts) | magnitude | seated |")
    print("|---|---|---|")
    units = {"none": "", "across": "mm", "along": "mm", "tilt": "deg", "twist": "deg"}
    for (kind, magnitude), results in seated.items():
        print(f"| {kind} | {magnitude:g} {units[kind]} | {sum(results)}/{len(results)} |")
    largest_all_seated = {}  # per kind: the largest magnitude up to which every layout seated
    for kind, magnitudes in PERTURBATIONS.items():
        if kind in ("none", "along"):
            continue
        largest = 0.0
        for magnitude in magnitudes:
            if not all(seated[(kind, magnitude)]):
                break
            largest = magnitude
        largest_all_seated[f"{kind}_{units[kind]}"] = largest
    figures = {
        "bench": "place_tolerance",
        "task": args.task,
        "distribution": args.distribution,
        "slot_clearance_mm": args.slot_clearance_mm,
        "layouts": len(seeds),
        "seeds": seeds,
        "seated": {f"{kind}_{magnitude:g}": sum(r) for (kind, magnitude), r in seated.items()},
        "largest_all_seated": largest_all_seated,
        "wall_s": round(wall_s, 1),
        "machine": machine(),
    }
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
