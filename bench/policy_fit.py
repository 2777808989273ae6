"""How well a checkpoint fits its own demonstrations (or held-out ones), searched the way a test episode is.

Run: ``. ./env.sh && python bench/policy_fit.py [--checkpoint PATH] [--data DIR]``. With ``--data`` a
validation set (``collect_demos --split validation``: odd seeds from 1001, never trained on and not
test seeds) it measures unseen layouts without running the graph. For each stored
episode the agent searches only the episode's grid views (role ``negative``: at test time there is
no view aligned with the demonstration), and the answer is compared with the demonstrated labels:
the angle between the chosen view's axis and the demonstrated tool axis, the distance of the
chosen 3D point from the demonstrated one, and (place) the in-plane rotation error. The view grid
spacing (9 deg for 11 x 11 over +-45) bounds how small the axis errors can be. No ROS, no rendering.

The pick is also searched in the grid view nearest the demonstrated one alone (``nearest_pick_mm``):
a pick right there but wrong over all views is a view-ranking failure, wrong there too a pixel one.

The place is also searched for the demonstrated pick (the aligned pick view at the label pixel),
over all grid views and in the grid view nearest the demonstrated place view alone: this separates
the place's own errors from the pick's, and the choice of the place view from the pixel and
rotation found in a view. Place pixel errors there are lateral: the demonstrated place point
projected into the chosen view.

With ``--replay`` (the default) the answer the policy node would give (``mira_policy.inference.Policy``
on the grid views: surface depth and offsets as deployed) is executed in the episode's scene, rebuilt
from its seed in an in-process pybullet cell, by the same suction primitive and planner as a test
episode: ``replay_picked`` (the cup gripped the part) and ``replay_success`` (the task judged solved).
This counts picks elsewhere on the part, which the label distance calls misses, and places that
suit the pick made rather than the demonstrated one; it is a test episode without the capture and
fit (the stored renders stand in for them), seconds instead of minutes. Each replay also reports
the rigid transfer: where the pick and place answers would put the part if it were held exactly at
the pick pose, against the goal (offset across and along the goal's axis, angle, and the angle
split into tilt and twist about the goal's axis): what the answers' geometry gets wrong, before the
descent, release and settling add or forgive anything; the settled part is split the same way.
Ends with one JSON line of the medians and counts (and the machine).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np
import torch
from bench_common import (
    default_slot_clearance_mm,
    goal_pose,
    machine,
    offset_from_goal,
    rigid_transfer_error,
    sim_cell_config,
)

from mira_policy.agent import PickChoice
from mira_policy.checkpoints import load_agent, read_run_info, shipped_checkpoint
from mira_policy.episodes import EpisodeDirectory, StoredEpisode, load_episode
from mira_policy.inference import Policy, PreparedViews
from mira_policy.inputs import view_inputs
from mira_policy.seeds import seed_split


def axis_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))))


def yaw_error_deg(a_rad: float, b_rad: float) -> float:
    return abs(math.degrees((a_rad - b_rad + math.pi) % (2 * math.pi) - math.pi))


def place_for_demonstrated_pick(agent, ep, x: torch.Tensor, order: list[int]) -> dict[str, float]:
    """Place errors given the demonstrated pick (``order[0]`` its view, the grid after it, ``x`` their
    inputs): over the grid views, and in the nearest one alone."""
    views = [ep.views[i] for i in order]
    pick = PickChoice(0, round(ep.pick.u), round(ep.pick.v), 0.0)
    place_view = ep.views[ep.place.view_index]
    target = place_view.pixel_to_point(ep.place.u, ep.place.v, ep.place.depth_m)
    nearest = 1 + int(np.argmax([v.direction @ place_view.direction for v in views[1:]]))
    out = {}
    for name, candidates in (("grid", list(range(1, len(order)))), ("nearest", [nearest])):
        choice, _ = agent.choose_place(x, pick, place_views=candidates)
        view = views[candidates[choice.view_index]]
        u, v, _ = view.point_to_pixel(target)
        out[f"{name}_axis_deg"] = axis_angle_deg(view.direction, place_view.direction)
        out[f"{name}_px"] = float(math.hypot(choice.u - u, choice.v - v))
        out[f"{name}_yaw_deg"] = yaw_error_deg(choice.angle_rad, ep.place.angle_rad)
    return out


def replay(policy: Policy, ep: StoredEpisode, grid: list[int], x_grid: torch.Tensor, executor) -> dict:
    """The node's answer on the episode's grid views (``x_grid`` their inputs), executed in the
    episode's scene rebuilt from its seed; the settled part against the goal (``final_*``)."""
    from mira_sim_bridge.layouts import reset_solvable_task
    from mira_sim_bridge.scripted_execution import run_pick_and_place

    views = [ep.views[i] for i in grid]
    prepared = PreparedViews(ep.rgb[grid], ep.depth_m[grid].astype(np.float32), views, x_grid)
    pick = policy.pick(prepared)
    place = policy.place(prepared, pick.view_index, pick.u, pick.v)
    reset_solvable_task(executor.cell, ep.task, ep.seed, ep.distribution)  # the scene the bridge recorded
    name, T_part, T_goal = goal_pose(executor.cell)
    transfer = rigid_transfer_error(T_goal, T_part, pick.T_base_tip, place.T_base_tip)
    run = run_pick_and_place(executor.cell, pick.T_base_tip, place.T_base_tip, executor)
    final = offset_from_goal(T_goal, executor.cell.object_poses()[name], "final")
    return {
        **transfer,
        **final,
        "replay_picked": run.picked,
        "replay_success": run.success,
        "replay_message": run.message,
    }


def replay_cell(row: dict) -> str:
    if "replay_message" not in row:
        return "-"
    transfer = (
        f"rigid transfer {row['transfer_across_mm']:.1f} mm across, {row['transfer_along_mm']:+.1f} along, "
        f"tilt {row['transfer_tilt_deg']:.1f} deg, twist {row['transfer_twist_deg']:+.1f} deg"
    )
    final = f"settled tilt {row['final_tilt_deg']:.1f} deg, twist {row['final_twist_deg']:+.1f} deg"
    return f"{transfer}; {final}: {row['replay_message']}"


def finite_median(values: list[float]) -> float | None:
    """Median of the finite values (an answer at a pixel without depth has no distance); None if none."""
    finite = [v for v in values if math.isfinite(v)]
    return round(float(np.median(finite)), 2) if finite else None


ROW_KEYS = (
    "pick_axis_deg",
    "pick_mm",
    "nearest_pick_mm",
    "place_axis_deg",
    "place_mm",
    "place_yaw_deg",
    *(f"given_pick_place_{k}" for k in ("grid_axis_deg", "grid_px", "grid_yaw_deg", "nearest_px", "nearest_yaw_deg")),
)


def with_place_rotations(agent, n_rotations: int) -> None:
    """Search ``n_rotations`` place rotations instead of the trained number: the kernels are the
    query crop turned by any angle, so a finer set needs no retraining (only its cost grows)."""
    transport = dataclasses.replace(agent.config.transport, n_rotations=n_rotations)
    agent.config = dataclasses.replace(agent.config, transport=transport)
    agent.transport.config = transport


def measure(
    checkpoint: Path,
    data: Path | None,
    replay_episodes: bool,
    place_rotations: int | None = None,
    refine_place: bool = False,
    slot_clearance_mm: float = default_slot_clearance_mm(),
) -> dict | None:
    """Prints the per-episode table of one checkpoint on ``data`` (default: its run.json's) and
    returns the summary; None when there are no episodes."""
    agent, step = load_agent(checkpoint)
    if place_rotations:
        with_place_rotations(agent, place_rotations)
    info = read_run_info(checkpoint) or {}
    data = data or Path(info.get("data", ""))
    source = EpisodeDirectory(data, agent.config.transport.n_rotations)
    if len(source) == 0:
        print(f"policy_fit: no episodes in {data}", file=sys.stderr)
        return None
    agent.eval()
    policy, executor = None, None
    if replay_episodes:
        from mira_sim_bridge.cell import SimCell  # pybullet only when replaying
        from mira_sim_bridge.scripted_execution import ExecutionConfig, WaypointExecutor

        policy = Policy(agent, step, str(checkpoint), info.get("surface_offsets_m"), refine_place)
        # stopping where the graph's executor stops: a blocked place leaves the part held
        executor = WaypointExecutor(
            SimCell(sim_cell_config(slot_clearance_mm)), config=ExecutionConfig(stop_when_blocked=True)
        )
    rows = []
    print("| seed | grid views | pick axis deg | pick mm | nearest view: pick mm | place axis deg | place mm | place yaw deg "
          "| demonstrated pick: place axis deg / px / yaw deg | in the nearest view: px / yaw deg | replay |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for path in source.paths:
        ep = load_episode(path)
        if ep.seed is None:  # a taught episode: its scene exists on no simulator to replay or score it in
            print(f"| {path.name} | skipped: taught, no simulated scene |")
            continue
        grid = [i for i, role in enumerate(ep.roles) if role == "negative"]
        views = [ep.views[i] for i in grid]
        # inputs computed once: the demonstrated pick view first, then the grid the agent searches
        order = [ep.pick.view_index, *grid]
        x = view_inputs(
            ep.rgb[order].astype(np.float32) / 255.0,
            ep.depth_m[order],
            [ep.views[i] for i in order],
            agent.config.inputs,
        )
        action = agent.act_on_inputs(x[1:], ep.depth_m[grid], views)
        pick_view, place_view = ep.views[ep.pick.view_index], ep.views[ep.place.view_index]
        pick_point = pick_view.pixel_to_point(ep.pick.u, ep.pick.v, ep.pick.depth_m)
        place_point = place_view.pixel_to_point(ep.place.u, ep.place.v, ep.place.depth_m)
        row = {
            "seed": ep.seed,
            "pick_axis_deg": axis_angle_deg(views[action.pick.view_index].direction, pick_view.direction),
            "pick_mm": float(np.linalg.norm(action.T_base_pick[:3, 3] - pick_point) * 1e3),
            "place_axis_deg": axis_angle_deg(views[action.place.view_index].direction, place_view.direction),
            "place_mm": float(np.linalg.norm(action.T_base_place[:3, 3] - place_point) * 1e3),
            "place_yaw_deg": yaw_error_deg(action.place.angle_rad, ep.place.angle_rad),
        }
        nearest = int(np.argmax([view.direction @ pick_view.direction for view in views]))
        logits = agent.pick_logits(x[1 + nearest : 2 + nearest])[0]
        # pixels without rendered depth have no 3D point: out of the search, as in the node
        logits = logits.masked_fill(~torch.from_numpy(np.isfinite(ep.depth_m[grid[nearest]])), -torch.inf)
        nv, nu = divmod(int(logits.flatten().argmax()), logits.shape[1])
        nearest_point = views[nearest].pixel_to_point(nu, nv, float(ep.depth_m[grid[nearest], nv, nu]))
        row["nearest_pick_mm"] = float(np.linalg.norm(nearest_point - pick_point) * 1e3)
        given = place_for_demonstrated_pick(agent, ep, x, order)
        row.update({f"given_pick_place_{k}": val for k, val in given.items()})
        if executor is not None:
            row.update(replay(policy, ep, grid, x[1:], executor))
        rows.append(row)
        print(f"| {row['seed']} | {len(grid)} | {row['pick_axis_deg']:.1f} | {row['pick_mm']:.1f} | "
              f"{row['nearest_pick_mm']:.1f} | {row['place_axis_deg']:.1f} | {row['place_mm']:.1f} | {row['place_yaw_deg']:.0f} | "
              f"{given['grid_axis_deg']:.1f} / {given['grid_px']:.1f} / {given['grid_yaw_deg']:.0f} | "
              f"{given['nearest_px']:.1f} / {given['nearest_yaw_deg']:.0f} | {replay_cell(row)} |",
              flush=True)  # fmt: skip
    return {
        "bench": "policy_fit",
        "checkpoint": str(checkpoint),
        "step": step,
        "place_rotations": agent.config.transport.n_rotations,
        "refine_place": refine_place,
        "slot_clearance_mm": slot_clearance_mm,
        "episodes": len(rows),
        "splits": sorted({seed_split(r["seed"]) for r in rows}),  # train: its own demonstrations
        **{f"median_{k}": finite_median([r[k] for r in rows]) for k in ROW_KEYS},
        # within the task's tolerances (15 deg, 10 mm) for the pick axis and place position
        "pick_axis_within_15deg": sum(r["pick_axis_deg"] <= 15.0 for r in rows),
        "pick_within_10mm": sum(r["pick_mm"] <= 10.0 for r in rows),
        "place_within_10mm": sum(r["place_mm"] <= 10.0 for r in rows),
        # for the demonstrated pick: the place view within 10 deg, and the rotation within 15 deg
        "given_pick_place_view_within_10deg": sum(r["given_pick_place_grid_axis_deg"] <= 10.0 for r in rows),
        "given_pick_nearest_view_yaw_within_15deg": sum(r["given_pick_place_nearest_yaw_deg"] <= 15.0 for r in rows),
        **(
            {
                "median_transfer_across_mm": finite_median([r["transfer_across_mm"] for r in rows]),
                "median_transfer_deg": finite_median([r["transfer_deg"] for r in rows]),
                "median_transfer_tilt_deg": finite_median([r["transfer_tilt_deg"] for r in rows]),
                "median_abs_transfer_twist_deg": finite_median([abs(r["transfer_twist_deg"]) for r in rows]),
                "replay_picked": sum(r["replay_picked"] for r in rows),
                "replay_successes": sum(r["replay_success"] for r in rows),
            }
            if replay_episodes
            else {}
        ),
        "seeds": [r["seed"] for r in rows],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, default=shipped_checkpoint("block-insertion", 10))
    parser.add_argument("--data", type=Path, default=None, help="episodes (default: the checkpoint's run.json data)")
    parser.add_argument(
        "--replay",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="execute the node's answer in each episode's scene rebuilt in pybullet (default: on)",
    )
    parser.add_argument(
        "--place-rotations",
        type=int,
        default=None,
        help="place rotations searched (default: the checkpoint's); a finer set needs no retraining",
    )
    parser.add_argument(
        "--refine-place",
        action="store_true",
        help="the replayed place between rotation bins and pixels (mira_policy.inference.refined_place_peak)",
    )
    parser.add_argument(
        "--slot-clearance-mm",
        type=float,
        default=default_slot_clearance_mm(),
        help="replay block-insertion with this slot clearance per side (default: the task's, 9 mm as Ravens' "
        "fixture; 3: the tighter slot of the oldest records; the renders keep theirs)",
    )
    args = parser.parse_args()
    torch.set_num_threads(min(2, torch.get_num_threads()))
    summary = measure(
        args.checkpoint, args.data, args.replay, args.place_rotations, args.refine_place, args.slot_clearance_mm
    )
    if summary is None:
        return 1
    print(json.dumps({**summary, "machine": machine()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
