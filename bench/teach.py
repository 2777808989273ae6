"""Teaching through the graph's services: N block-insertion demonstrations given by clicks, not oracle poses.

    python bench/teach.py [--episodes 10] [--dataset block-insertion-taught-10] [--task block-insertion]

Brings up the simulated cell with the teach node (the ``sim-full`` stack at its defaults) and, per
training seed (``mira_policy.seeds``), does what a person at the console does: prepare the scene
(``/mira/teach_scene``: capture and the cycle's 800-iteration fit), choose the grid view nearest
each tool approach, click the pick and then the place (with its rotation) in it
(``/mira/pixel_to_pose``), and save (``/mira/record_demonstration``) into
``<cell data>/demos/--dataset``. The clicks stand in for a person's eye: the oracle's tip poses
projected into the chosen views (the oracle never gives the stored poses). Each seed's record
(JSON lines, ``--records``) keeps how far the stored poses are from the oracle's: the tip's
distance and the tool axis's angle, against the bounds of 3 mm and half the grid's diagonal
spacing. A stopped run resumes with the seeds it has not done. Then train on the dataset:
``ros2 run mira_policy make_model --task block-insertion --demos 10 --data <dataset> --no-collect``.
Ends with a table and one JSON line: episodes, within_bounds, max_pick_error_mm,
max_place_error_mm, max_axis_error_deg, median_teach_s and the machine.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
from bench_common import machine, private_dds_domain
from graph_evaluation import NodeProcesses, append_result, evaluator_node, exit_on_sigterm

from mira_bringup.stack import stack_with
from mira_common.action_call import run_action
from mira_common.data_dir import cell_data_dir
from mira_common.ros_conversions import pose_to_msg, transform_from_msg
from mira_common.service_call import call_service, create_client
from mira_common.views import orthographic_view
from mira_interfaces.action import TeachScene
from mira_interfaces.srv import AbandonScene, GetOraclePoses, PixelToPose, RecordDemonstration, ResetTask
from mira_policy.agent import pose_to_pixel
from mira_policy.labels import demonstration_labels
from mira_policy.seeds import split_seed
from mira_policy.teach import pixel_request

GRID_STEP_DEG = 9.0  # the 11 x 11 grid over +-45 deg: the console's view sliders
POSITION_BOUND_MM = 3.0
AXIS_BOUND_DEG = GRID_STEP_DEG / 2 * math.sqrt(2)  # a click carries its grid view's tilt


def nearest_grid_view_deg(view) -> tuple[float, float]:
    return tuple(
        float(np.clip(GRID_STEP_DEG * round(math.degrees(a) / GRID_STEP_DEG), -45.0, 45.0)) + 0.0  # no -0
        for a in (view.roll_rad, view.pitch_rad)
    )


def click(T_base_tip: np.ndarray, kind: str, task: str, scene_id: str, view_deg: tuple[float, float]):
    """The PixelToPose request of a click where ``T_base_tip`` projects into the grid view ``view_deg``."""
    view = orthographic_view(*(math.radians(a) for a in view_deg))
    u, v, _depth, angle = pose_to_pixel(view, T_base_tip)
    angle_deg = math.degrees(angle) if kind == "place" else 0.0
    return pixel_request(scene_id, task, kind, [*view_deg, u, v, angle_deg])  # as `teach record` sends it


def axis_error_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(float(np.clip(a[:3, 2] @ b[:3, 2], -1.0, 1.0))))


def teach_one(node, task: str, seed: int, dataset: str) -> dict:
    record: dict = {"task": task, "seed": seed, "dataset": dataset, "success": False}
    t0 = time.monotonic()
    reset = call_service(node.reset, ResetTask.Request(task=task, seed=seed, distribution="in-distribution"), 60.0)
    if not reset.success:
        return {**record, "message": f"reset refused: {reset.message}"}
    oracle = call_service(node.oracle, GetOraclePoses.Request(), 10.0)
    labels = demonstration_labels(transform_from_msg(oracle.pick_pose), transform_from_msg(oracle.place_pose))
    if not labels.in_view():
        return {**record, "skipped": True, "message": "the oracle's poses fall outside their aligned views"}
    outcome = run_action(node, TeachScene, "/mira/teach_scene", TeachScene.Goal(), 1800.0)
    if not outcome.accepted or not outcome.result.success:
        return {**record, "message": f"teach_scene: {getattr(outcome.result, 'message', 'refused')}"}
    scene_id = outcome.result.scene_id
    record.update(
        scene_id=scene_id, fit_iterations=outcome.result.fit_iterations, fit_psnr_db=outcome.result.fit_psnr_db
    )
    try:
        record = teach_on_scene(node, record, labels, task, scene_id, dataset)
    finally:
        if not record["success"]:  # the scene is let go, or the teach node would soon refuse new ones
            call_service(node.abandon_scene, AbandonScene.Request(scene_id=scene_id), 30.0)
    record["teach_s"] = round(time.monotonic() - t0, 1)
    return record


def teach_on_scene(node, record: dict, labels, task: str, scene_id: str, dataset: str) -> dict:
    """Click the pick and the place on a prepared scene, and save the demonstration."""
    taught = {}
    for kind, T_oracle, view in (
        ("pick", labels.T_base_tip_pick, labels.pick_view),
        ("place", labels.T_base_tip_place, labels.place_view),
    ):
        view_deg = nearest_grid_view_deg(view)
        answer = call_service(node.pixel_to_pose, click(T_oracle, kind, task, scene_id, view_deg), 120.0)
        if not answer.success:
            return {**record, "message": f"{kind}: {answer.message}"}
        T = transform_from_msg(answer.tip_pose)
        taught[kind] = T
        record[f"{kind}_view_deg"] = list(view_deg)
        error = T[:3, 3] - T_oracle[:3, 3]
        along = float(error @ T_oracle[:3, 2])
        record[f"{kind}_error_mm"] = round(1e3 * float(np.linalg.norm(error)), 2)
        record[f"{kind}_error_along_tool_mm"] = round(1e3 * along, 2)  # the NeRF's depth less the offset
        record[f"{kind}_error_across_tool_mm"] = round(1e3 * float(np.linalg.norm(error - along * T_oracle[:3, 2])), 2)
        record[f"{kind}_axis_error_deg"] = round(axis_error_deg(T, T_oracle), 2)
    request = RecordDemonstration.Request(
        scene_id=scene_id,
        dataset=dataset,
        task=task,
        pick_pose=pose_to_msg(taught["pick"]),
        place_pose=pose_to_msg(taught["place"]),
        taught_by="bench/teach.py (oracle's poses projected into the views)",
        method="clicked",
    )
    saved = call_service(node.record_demonstration, request, 900.0)
    record.update(success=saved.success, message=saved.message, episode=saved.episode)
    record["within_bounds"] = all(
        record[f"{k}_error_mm"] < POSITION_BOUND_MM and record[f"{k}_axis_error_deg"] <= AXIS_BOUND_DEG
        for k in ("pick", "place")
    )
    return record


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--task", default="block-insertion")
    parser.add_argument("--dataset", default="block-insertion-taught-10", help="under <cell data>/demos")
    parser.add_argument(
        "--records", type=Path, default=None, help="JSON lines, one per seed (default beside the dataset)"
    )
    args = parser.parse_args()
    exit_on_sigterm()
    private_dds_domain()
    records_path = args.records or cell_data_dir() / "demos" / f"{args.dataset}.teach.jsonl"
    done = [json.loads(line) for line in records_path.read_text().splitlines()] if records_path.is_file() else []
    tried = {r["seed"] for r in done if r["success"] or r.get("skipped")}
    processes = NodeProcesses(
        stack_with("sim-full", {"console_node": {"port": 0}}), records_path.with_suffix(".nodes.log")
    )
    if not processes.start():
        return 1
    with evaluator_node(processes) as node:
        node.pixel_to_pose = create_client(node, PixelToPose, "/mira/pixel_to_pose")
        node.record_demonstration = create_client(node, RecordDemonstration, "/mira/record_demonstration")
        node.abandon_scene = create_client(node, AbandonScene, "/mira/abandon_scene")
        index = 0
        while sum(r["success"] for r in done) < args.episodes and index < 3 * args.episodes + 10:
            seed = split_seed("train", index)
            index += 1
            if seed in tried:
                continue
            record = teach_one(node, args.task, seed, args.dataset)
            append_result(records_path, record)
            done.append(record)
            print(json.dumps(record), flush=True)
    taught = [r for r in done if r["success"]]
    print(f"\n{'seed':>6} {'pick mm':>8} {'place mm':>9} {'pick axis':>10} {'place axis':>11}  episode")
    for r in taught:
        print(f"{r['seed']:>6} {r['pick_error_mm']:>8.1f} {r['place_error_mm']:>9.1f} "
              f"{r['pick_axis_error_deg']:>9.1f}° {r['place_axis_error_deg']:>10.1f}°  {r['episode']}")  # fmt: skip
    figures = {
        "episodes": len(taught),
        "within_bounds": sum(r["within_bounds"] for r in taught),
        "max_pick_error_mm": max((r["pick_error_mm"] for r in taught), default=None),
        "max_place_error_mm": max((r["place_error_mm"] for r in taught), default=None),
        "max_axis_error_deg": max(
            (max(r["pick_axis_error_deg"], r["place_axis_error_deg"]) for r in taught), default=None
        ),
        "median_teach_s": float(np.median([r["teach_s"] for r in taught])) if taught else None,
        "dataset": args.dataset,
        "seeds": [r["seed"] for r in taught],
        "machine": machine(),
    }
    print(json.dumps(figures))
    return 0 if len(taught) >= args.episodes else 1


if __name__ == "__main__":
    raise SystemExit(main())
