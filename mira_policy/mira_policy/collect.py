"""Collect demonstrations in the running sim cell (bridge + capture node + NeRF node).

    ros2 run mira_policy collect_demos --task block-insertion --distribution in-distribution \
        --episodes 10 --out data/demos/block-insertion-in-distribution [--fit-seconds 30 | --fit-iterations 100]

Per episode (training seeds, or validation seeds with ``--split validation``; see
``mira_policy.seeds``): reset the task, capture, fit the NeRF, ask the oracle for the tip poses, render the views aligned with the pick and the place
(``mira_policy.labels``) and ``--negatives`` random grid views, and write the episode atomically
(``mira_policy.episodes``). Complete episodes already in ``--out`` are kept and skipped, so an
interrupted run resumes; seeds whose labels fall outside the views are logged in ``skipped.jsonl``
and not tried again (delete the file to retry them). Start the graph first: ``ros2 run mira_bringup stack sim-perception``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.utilities import remove_ros_args

from mira_common.action_call import run_action
from mira_common.fit_budget import FitBudget, add_fit_budget_arguments, fit_budget_from_arguments
from mira_common.node_runner import node_in_background
from mira_common.ros_conversions import capture_set_from_msg, transform_from_msg
from mira_common.ros_views import render_arrays, render_request
from mira_common.service_call import ServiceError, call_service, create_client
from mira_interfaces.action import Capture, FitScene
from mira_interfaces.srv import GetOraclePoses, RenderViews, ResetTask
from mira_policy.episodes import (
    StoredEpisode,
    complete_episode_dirs,
    complete_seeds,
    record_skipped,
    remove_stale_temporaries,
    seeds_to_collect,
    write_episode,
)
from mira_policy.recording import LabelsOutsideViews, demonstration_episode, demonstration_views
from mira_policy.sim_bridge_parameters import sim_bridge_parameters_client, slot_clearance_mm


class EpisodeError(RuntimeError):
    """One episode could not be collected (the message says at which stage); a later run retries it."""


class UnusableSeed(EpisodeError):
    """The scene gives no usable demonstration (labels outside the views): recorded, never retried."""


class DemoCollector(Node):
    def __init__(self) -> None:
        super().__init__("collect_demos")
        self.reset_client = create_client(self, ResetTask, "/mira_sim/reset_task")
        self.oracle_client = create_client(self, GetOraclePoses, "/mira_sim/oracle")
        self.render_client = create_client(self, RenderViews, "/mira/render_views")
        self.bridge_parameters = sim_bridge_parameters_client(self)

    def collect(
        self,
        task: str,
        distribution: str,
        seed: int,
        budget: FitBudget,
        n_negatives: int,
        grid_k: int,
        projection: str = "orthographic",
    ) -> StoredEpisode:
        times: dict[str, float] = {}
        t = time.monotonic()
        reset = call_service(
            self.reset_client, ResetTask.Request(task=task, seed=seed, distribution=distribution), 30.0, 15.0
        )
        if not reset.success:
            raise EpisodeError(f"reset refused: {reset.message}")
        times["reset_s"], t = time.monotonic() - t, time.monotonic()
        capture = run_action(self, Capture, "/mira/capture", Capture.Goal(), 300.0).result
        if capture is None or not capture.success:
            raise EpisodeError(f"capture failed: {getattr(capture, 'message', 'rejected')}")
        times["capture_s"], t = time.monotonic() - t, time.monotonic()
        goal = FitScene.Goal(capture_set=capture.capture_set, **budget.goal_fields())
        fit = run_action(self, FitScene, "/mira/fit_scene", goal, budget.wait_s(300.0)).result
        if fit is None or not fit.success:
            raise EpisodeError(f"fit failed: {getattr(fit, 'message', 'rejected (another fit running?)')}")
        times["fit_s"], t = time.monotonic() - t, time.monotonic()
        oracle = call_service(self.oracle_client, GetOraclePoses.Request(), 10.0)
        if not oracle.success:
            raise EpisodeError(f"oracle refused: {oracle.message}")
        T_pick, T_place = transform_from_msg(oracle.pick_pose), transform_from_msg(oracle.place_pose)
        try:
            planned = demonstration_views(T_pick, T_place, np.random.default_rng(seed), n_negatives, grid_k, projection)
        except LabelsOutsideViews as exc:
            raise UnusableSeed(str(exc)) from None
        response = call_service(self.render_client, render_request(fit.scene_id, planned.views), 600.0)
        if not response.success:
            raise EpisodeError(f"render refused: {response.message}")
        rgb, depth = render_arrays(response, len(planned.views))
        times["render_s"] = time.monotonic() - t
        info = {
            "scene_id": fit.scene_id,
            "fit_message": fit.message,
            "fit_psnr_db": fit.final_psnr_db,
            "fit_iterations": fit.iterations,
            "capture_views": len(capture.capture_set.images),
            "times_s": {k: round(v, 2) for k, v in times.items()},
        }
        if task == "block-insertion":  # the slot is part of the scene: datasets of two slots must not mix
            info["slot_clearance_mm"] = slot_clearance_mm(self.bridge_parameters)
        oracle_poses = {
            "T_base_tip_pick": T_pick.tolist(),
            "T_base_tip_place": T_place.tolist(),
            "object_name": oracle.object_name,
        }
        return demonstration_episode(
            task,
            planned,
            rgb,
            depth,
            info,
            capture_set_from_msg(capture.capture_set),
            seed=seed,
            distribution=distribution,
            oracle=oracle_poses,
        )


def main(argv: list[str] | None = None) -> int:
    args_in = remove_ros_args(sys.argv if argv is None else argv)[1:]
    parser = argparse.ArgumentParser(prog="collect_demos", description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="block-insertion")
    parser.add_argument("--distribution", default="in-distribution", help="in-distribution | out-of-distribution")
    parser.add_argument("--episodes", type=int, required=True, help="complete episodes wanted in --out")
    parser.add_argument("--out", type=Path, required=True, help="dataset directory (one sub-directory per episode)")
    add_fit_budget_arguments(parser, "the dataset then does not depend on the machine's speed")
    parser.add_argument("--negatives", type=int, default=8, help="random grid views rendered for negatives")
    parser.add_argument("--grid-k", type=int, default=11, help="grid the negative views are drawn from")
    parser.add_argument(
        "--projection",
        default="orthographic",
        choices=("orthographic", "perspective"),
        help="views to render (perspective: the paper's ablation)",
    )
    parser.add_argument(
        "--split",
        default="train",
        choices=("train", "validation"),
        help="seeds to collect (mira_policy.seeds): train (even) or validation (odd from 1001, never trained on)",
    )
    parser.add_argument("--max-tries", type=int, default=0, help="seeds to try at most (0: 2 x episodes + 5)")
    args = parser.parse_args(args_in)
    budget = fit_budget_from_arguments(parser, args)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    for stale in remove_stale_temporaries(out):
        print(f"removed half-written {stale.name}", flush=True)
    max_tries = args.max_tries or 2 * args.episodes + 5
    already = complete_seeds(out)
    if already:
        print(f"{len(already)} episodes already complete in {out} (seeds {already}); resuming", flush=True)

    try:
        seeds = seeds_to_collect(out, args.episodes, args.split)
    except ValueError as exc:  # the directory holds another split's episodes
        print(f"collect_demos: {exc}", file=sys.stderr)
        return 2
    tried = 0
    t_start = time.monotonic()
    try:
        with node_in_background(DemoCollector, argv) as node:
            for seed in seeds:
                if tried >= max_tries:
                    print(f"collect_demos: stopping after {tried} tries", flush=True)
                    break
                tried += 1
                t0 = time.monotonic()
                try:
                    episode = node.collect(
                        args.task,
                        args.distribution,
                        seed,
                        budget,
                        args.negatives,
                        args.grid_k,
                        args.projection,
                    )
                except UnusableSeed as exc:
                    print(f"seed {seed}: unusable, recorded in skipped.jsonl - {exc}", flush=True)
                    record_skipped(out, seed, str(exc))
                    continue
                except (EpisodeError, ServiceError, TimeoutError) as exc:
                    print(f"seed {seed}: failed (a later run retries it) - {exc}", flush=True)
                    continue
                write_episode(out, episode)
                err = episode.info["label_depth_error_mm"]
                print(
                    f"[{len(complete_episode_dirs(out))}/{args.episodes}] seed {seed}: written in {time.monotonic() - t0:.0f} s "
                    f"({episode.info['times_s']}); NeRF depth at labels - tip depth: pick {err['pick']:.1f} mm, "
                    f"place {err['place']:.1f} mm; total {time.monotonic() - t_start:.0f} s",
                    flush=True,
                )
    except (KeyboardInterrupt, ExternalShutdownException):
        return 130
    done = len(complete_episode_dirs(out))  # taught episodes count too
    print(f"collect_demos: {done}/{args.episodes} episodes in {out}", flush=True)
    return 0 if done >= args.episodes else 1


if __name__ == "__main__":
    sys.exit(main())
