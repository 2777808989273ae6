"""Kinematics benchmark: what a UR5's own calibration is worth to the NeRF, in the sim cell.

    python bench/kinematics.py [--seed 1] [--fit-iterations 800]

The simulated arm has kinematics of its own (``OFFSET_ARM_KINEMATICS``: a few millimetres and
about a tenth of a degree per joint off the nominal UR5, as a real arm's factory calibration
says). The capture node's 30 views of a block-insertion scene are taken (the arm placed at each
planned joint solution, in-process), and each camera pose is recorded as the capture node
records it, forward kinematics of the joints times the mount, once with the nominal model and
once with the arm's calibration (``mira_common.ur_kinematics``). A NeRF is fitted to each (the
cell's default fit, 800 iterations) and scored on 5 held-out views between the training ones
(PSNR against the simulator's images, rendered at the poses the same model records).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np
from bench_common import machine
from nerf import psnr_db  # the NeRF bench's held-out PSNR, the same figure

from mira_common.capture_set import CaptureSet
from mira_common.fit_budget import DEFAULT_FIT_ITERATIONS
from mira_common.frames import pose_error
from mira_common.ur5 import HOME_JOINT_POSITIONS, UR5Model
from mira_common.ur_kinematics import write_ur_calibration
from mira_perception.capture_path import CirclePath, plan_capture
from mira_perception.nerf import FitConfig, fit_scene
from mira_sim_bridge.cell import SimCell, SimCellConfig
from mira_sim_bridge.layouts import reset_solvable_task
from mira_sim_bridge.robot_description import OFFSET_ARM_KINEMATICS

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "mira_perception" / "test"))
from nerf_cell_scene import ring_targets


def take(cell: SimCell, joints: list[np.ndarray], models: dict[str, UR5Model]) -> dict:
    """Images at each joint solution, the true camera poses and each model's recorded ones."""
    images, truth, recorded = [], [], {name: [] for name in models}
    for q in joints:
        cell.reset_joints(q)
        images.append(cell.render_camera()[0])
        truth.append(cell.true_camera_pose())
        for name, model in models.items():
            recorded[name].append(model.fk(q, cell.config.T_flange_camera))
    cell.reset_joints(cell.config.initial_joints)
    return {"images": images, "truth": np.array(truth), "recorded": {k: np.array(v) for k, v in recorded.items()}}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1, help="block-insertion scene (in distribution)")
    parser.add_argument("--fit-iterations", type=int, default=DEFAULT_FIT_ITERATIONS, help="per fit")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        calibration = write_ur_calibration(Path(tmp) / "ur5_calibration.yaml", OFFSET_ARM_KINEMATICS)
        models = {"nominal model": UR5Model(), "arm's calibration": UR5Model.from_kinematics_file(calibration)}
    rows = {}
    with SimCell(SimCellConfig(kinematics=OFFSET_ARM_KINEMATICS)) as cell:
        reset_solvable_task(cell, "block-insertion", args.seed, "in-distribution")  # the bridge's scene
        calibrated = models["arm's calibration"]
        plan = plan_capture(CirclePath(), calibrated, cell.config.T_flange_camera, HOME_JOINT_POSITIONS)
        train = take(cell, list(plan.joint_positions), models)
        q, held_joints = HOME_JOINT_POSITIONS.copy(), []
        for T in ring_targets(CirclePath(), 5, phase=0.5 * 5 / CirclePath().num_views):
            q = calibrated.solve_ik(T, q, cell.config.T_flange_camera, free_roll=True).q
            held_joints.append(q)
        held = take(cell, held_joints, models)
        intrinsics = cell.config.intrinsics
    for name in models:
        errors = [pose_error(a, b) for a, b in zip(train["recorded"][name], train["truth"])]
        capture = CaptureSet(train["images"], train["recorded"][name], intrinsics)
        config = FitConfig(max_iterations=args.fit_iterations, time_budget_s=1800.0)
        scene, _ = fit_scene(capture, config)
        ks = intrinsics.scaled(0.5)
        rendered = scene.render_perspective(held["recorded"][name], ks).rgb_uint8()
        truth = [cv2.resize(im, (ks.width, ks.height), interpolation=cv2.INTER_AREA) for im in held["images"]]
        rows[name] = {
            "pose_error_mm_max": max(e[0] for e in errors) * 1e3,
            "pose_error_deg_max": float(np.degrees(max(e[1] for e in errors))),
            "heldout_psnr_db": float(np.mean([psnr_db(a, b) for a, b in zip(rendered, truth)])),
        }
        print(f"{name}: {rows[name]}", flush=True)
    print()
    print("| recorded poses from | pose error max (mm) | (deg) | held-out PSNR (dB) |")
    print("|---|---|---|---|")
    for name, r in rows.items():
        print(f"| {name} | {r['pose_error_mm_max']:.3f} | {r['pose_error_deg_max']:.4f} | {r['heldout_psnr_db']:.2f} |")
    nominal, own = rows["nominal model"], rows["arm's calibration"]
    print(
        json.dumps(
            {
                "bench": "kinematics",
                "seed": args.seed,
                "fit_iterations": args.fit_iterations,
                "nominal_pose_error_mm": round(nominal["pose_error_mm_max"], 4),
                "calibrated_pose_error_mm": round(own["pose_error_mm_max"], 4),
                "nominal_heldout_psnr_db": round(nominal["heldout_psnr_db"], 2),
                "calibrated_heldout_psnr_db": round(own["heldout_psnr_db"], 2),
                "machine": machine(),
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
