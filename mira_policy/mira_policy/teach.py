"""Teach a demonstration from a terminal, through the same services as the operator console.

    ros2 run mira_policy teach scene                          # capture, fit and pin a scene: its id
    ros2 run mira_policy teach pose --scene ID --kind pick --view ROLL_DEG,PITCH_DEG --pixel U,V
    ros2 run mira_policy teach tool-pose --out pick.json              # the arm's tip pose (moved by hand)
    ros2 run mira_policy teach record --scene ID --dataset NAME --task TASK --by NAME \
        --pick ROLL_DEG,PITCH_DEG,U,V --place ROLL_DEG,PITCH_DEG,U,V[,ANGLE_DEG]   # or --pick pick.json
    ros2 run mira_policy teach abandon --scene ID
    ros2 run mira_policy teach list --dataset NAME
    ros2 run mira_policy teach delete --dataset NAME --episode EPISODE

A pick or place is a pixel of an orthographic grid view (roll and pitch in degrees, the console's
scene browser shows them), turned into a tip pose by the policy node's ``/mira/pixel_to_pose``
as the console does, or a pose file ``tool-pose`` wrote after the arm was moved there by hand
(freedrive, the executor's ``/mira/tool_pose``); ``record`` stores the episode with the teach node's
``/mira/record_demonstration``. The graph must run (``ros2 run mira_bringup stack sim-full``, or
the real cell's stack).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
from rclpy.node import Node
from rclpy.utilities import remove_ros_args

from mira_common.action_call import ActionServerGone, ActionServerUnavailable, run_action
from mira_common.data_dir import cell_data_dir
from mira_common.node_runner import node_in_background
from mira_common.ros_conversions import pose_to_msg, transform_from_msg
from mira_common.service_call import ServiceError, call_service, create_client
from mira_interfaces.action import TeachScene
from mira_interfaces.srv import AbandonScene, DeleteDemonstration, GetToolPose, PixelToPose, RecordDemonstration
from mira_policy.episodes import EPISODE_FILE, complete_episode_dirs

SCENE_TIMEOUT_S = 1800.0


class TeachClient(Node):
    def __init__(self) -> None:
        super().__init__("teach_cli")
        self.pose_client = create_client(self, PixelToPose, "/mira/pixel_to_pose")
        self.record_client = create_client(self, RecordDemonstration, "/mira/record_demonstration")
        self.abandon_client = create_client(self, AbandonScene, "/mira/abandon_scene")
        self.delete_client = create_client(self, DeleteDemonstration, "/mira/delete_demonstration")
        self.tool_client = create_client(self, GetToolPose, "/mira/tool_pose")


def pose_or_pixel(text: str, count: tuple[int, ...], what: str) -> list[float] | np.ndarray:
    """A pixel (comma-separated numbers) or a pose file written by ``teach tool-pose``."""
    if "," in text or not Path(text).is_file():
        return numbers(text, count, what)
    try:
        T = np.array(json.loads(Path(text).read_text())["T_base_tip"], dtype=float)
    except (OSError, ValueError, KeyError) as exc:
        raise argparse.ArgumentTypeError(f"{what}: {text} is not a pose file of teach tool-pose ({exc})") from None
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise argparse.ArgumentTypeError(f"{what}: {text} holds no 4x4 pose")
    return T


def numbers(text: str, count: tuple[int, ...], what: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what}: comma-separated numbers, got {text!r}") from None
    if len(values) not in count or not all(math.isfinite(x) for x in values):
        raise argparse.ArgumentTypeError(f"{what}: {' or '.join(map(str, count))} finite numbers, got {text!r}")
    return values


def pixel_request(scene: str, task: str, kind: str, values: list[float]) -> PixelToPose.Request:
    roll, pitch, u, v, *angle = values
    return PixelToPose.Request(
        scene_id=scene,
        task=task,
        kind=kind,
        view_roll_rad=math.radians(roll),
        view_pitch_rad=math.radians(pitch),
        u=u,
        v=v,
        angle_rad=math.radians(angle[0]) if angle else 0.0,
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="teach", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    scene = sub.add_parser("scene", help="capture, fit and pin a scene to teach on")
    scene.add_argument("--fit-iterations", type=int, default=0, help="0: the NeRF node's default (the cycle's fit)")
    pose = sub.add_parser("pose", help="the tip pose a pixel of a view stands for")
    pose.add_argument("--scene", required=True)
    pose.add_argument("--task", default="", help="whose model's surface offset applies (default: the node's task)")
    pose.add_argument("--kind", choices=("pick", "place"), required=True)
    pose.add_argument("--view", required=True, type=lambda t: numbers(t, (2,), "--view"), help="ROLL_DEG,PITCH_DEG")
    pose.add_argument("--pixel", required=True, type=lambda t: numbers(t, (2,), "--pixel"), help="U,V")
    pose.add_argument("--angle-deg", type=float, default=0.0, help="turn about the view axis (the place rotation)")
    record = sub.add_parser("record", help="store a demonstration of a prepared scene")
    record.add_argument("--scene", required=True)
    record.add_argument("--dataset", required=True, help="directory name under <cell data>/demos")
    record.add_argument("--task", required=True)
    record.add_argument("--by", required=True, help="who teaches it")
    pixel = "ROLL_DEG,PITCH_DEG,U,V or a pose file of tool-pose"
    record.add_argument("--pick", required=True, type=lambda t: pose_or_pixel(t, (4,), "--pick"), help=pixel)
    record.add_argument(
        "--place", required=True, type=lambda t: pose_or_pixel(t, (4, 5), "--place"), help=pixel + " ([,ANGLE_DEG])"
    )
    tool = sub.add_parser("tool-pose", help="the arm's tip pose now (after moving it there by hand)")
    tool.add_argument("--out", type=Path, help="write it here as JSON, for record --pick/--place")
    abandon = sub.add_parser("abandon", help="let a prepared scene go unrecorded")
    abandon.add_argument("--scene", required=True)
    listing = sub.add_parser("list", help="the episodes of a dataset")
    listing.add_argument("--dataset", required=True)
    delete = sub.add_parser("delete", help="delete one episode of a dataset")
    delete.add_argument("--dataset", required=True)
    delete.add_argument("--episode", required=True)
    return parser


def list_dataset(dataset: str) -> int:
    root = cell_data_dir() / "demos" / dataset
    paths = complete_episode_dirs(root) if root.is_dir() else []
    for path in paths:
        meta = json.loads((path / EPISODE_FILE).read_text())
        taught = meta.get("taught") or {}
        source = (
            f"taught by {taught.get('by')} at {taught.get('at')} ({taught.get('method')})" if taught else "sim oracle"
        )
        print(f"{path.name}  {meta['task']}  {source}")
    print(f"{len(paths)} episodes in {root}")
    return 0


def run(node: TeachClient, args: argparse.Namespace) -> tuple[bool, str]:
    if args.command == "scene":
        goal = TeachScene.Goal(fit_max_iterations=args.fit_iterations)

        def progress(fb, _handle) -> None:
            print(f"  {fb.stage} {100 * fb.progress:.0f} % {fb.detail}", flush=True)

        outcome = run_action(node, TeachScene, "/mira/teach_scene", goal, SCENE_TIMEOUT_S, progress)
        if not outcome.accepted:
            return False, "the teach node refused: a scene is being prepared already"
        return outcome.result.success, outcome.result.message
    if args.command == "pose":
        request = pixel_request(args.scene, args.task, args.kind, [*args.view, *args.pixel, args.angle_deg])
        answer = call_service(node.pose_client, request, 120.0, 5.0)
        return answer.success, answer.message
    if args.command == "tool-pose":
        answer = call_service(node.tool_client, GetToolPose.Request(), 10.0, 5.0)
        if answer.success and args.out:
            args.out.write_text(json.dumps({"T_base_tip": transform_from_msg(answer.tip_pose).tolist()}) + "\n")
            return True, f"{answer.message}; written to {args.out}"
        return answer.success, answer.message
    if args.command == "record":
        poses, sources = [], set()
        for kind, values in (("pick", args.pick), ("place", args.place)):
            if isinstance(values, np.ndarray):
                poses.append(pose_to_msg(values))
                sources.add("freedrive")
                continue
            answer = call_service(node.pose_client, pixel_request(args.scene, args.task, kind, values), 120.0, 5.0)
            if not answer.success:
                return False, f"{kind}: {answer.message}"
            print(f"{kind}: {answer.message}", flush=True)
            poses.append(answer.tip_pose)
            sources.add("clicked")
        request = RecordDemonstration.Request(
            scene_id=args.scene,
            dataset=args.dataset,
            task=args.task,
            pick_pose=poses[0],
            place_pose=poses[1],
            taught_by=args.by,
            method=sources.pop() if len(sources) == 1 else "clicked and freedrive",
        )
        answer = call_service(node.record_client, request, 900.0, 5.0)
        return answer.success, answer.message
    if args.command == "abandon":
        answer = call_service(node.abandon_client, AbandonScene.Request(scene_id=args.scene), 30.0, 5.0)
        return answer.success, answer.message
    request = DeleteDemonstration.Request(dataset=args.dataset, episode=args.episode)
    answer = call_service(node.delete_client, request, 30.0, 5.0)
    return answer.success, answer.message


def main(argv: list[str] | None = None) -> int:
    args_in = remove_ros_args(sys.argv if argv is None else argv)[1:]
    args = build_parser().parse_args(args_in)
    if args.command == "list":
        return list_dataset(args.dataset)
    try:
        with node_in_background(TeachClient, argv) as node:
            ok, message = run(node, args)
    except (ServiceError, ActionServerGone, ActionServerUnavailable, TimeoutError) as exc:
        ok, message = False, str(exc)
    except KeyboardInterrupt:
        return 130
    print(message, flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
