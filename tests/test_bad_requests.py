"""Every public service and action of the running cell, fed malformed requests.

The graph is the whole sim cell (bridge, capture, NeRF, policy, executor, teach), each node its own
process. The names are listed from the running graph, so a name added later without cases here
fails the test. Each case must be refused (``success=false``, or a rejected goal) within
``LIMIT_S`` with a message naming what is wrong; afterwards every node still runs and the arm
never moved. The cases are generated per field type (poses, counts, sizes, lengths, paths, ids).
"""

from __future__ import annotations

import copy
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from geometry_msgs.msg import Point, Pose
from graph_client import TopicRecorder, call, start_graph
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from mira_bringup.executables import config_file
from mira_bringup.processes import NodeSpec
from mira_common.action_call import run_action
from mira_common.frames import make_transform, rotation_x
from mira_common.ros_conversions import pose_to_msg
from mira_common.service_call import call_service, service_client
from mira_interfaces.action import CalibrateCamera, Capture, ExecutePickPlace, FitScene, Kit, TeachScene
from mira_interfaces.srv import (
    AbandonScene,
    DeleteDemonstration,
    EvaluateTask,
    GetCameraPose,
    GetOraclePoses,
    GetSceneInfo,
    GetToolPose,
    InjectFault,
    LoadScene,
    MoveTool,
    PinScene,
    PixelToPose,
    QueryPick,
    QueryPlace,
    RecordDemonstration,
    RenderViews,
    ResetTask,
    SaveScene,
    SetTaskModel,
)

pytestmark = pytest.mark.graph
LIMIT_S = 5.0  # every refusal comes within this
GOOD_POSE = pose_to_msg(make_transform(rotation_x(np.pi), (0.5, 0.1, 0.1)))
LONG = "x" * 20_000
HUGE_U32 = 2**32 - 1


def bad_poses() -> dict[str, Pose]:
    """Malformed poses: each component NaN or infinite, quaternions far from unit length."""
    out = {}
    for attr, subs in (("position", "xyz"), ("orientation", "xyzw")):
        for sub in subs:
            for label, value in {"NaN": math.nan, "inf": math.inf, "-inf": -math.inf}.items():
                pose = copy.deepcopy(GOOD_POSE)
                setattr(getattr(pose, attr), sub, value)
                out[f"{attr}.{sub} {label}"] = pose
    for label, q in {
        "zero quaternion": (0.0, 0.0, 0.0, 0.0),
        "quaternion of norm 2": (0.0, 0.0, 0.0, 2.0),
        "quaternion of norm 0.9": (0.0, 0.9, 0.0, 0.0),
    }.items():
        pose = copy.deepcopy(GOOD_POSE)
        pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = q
        out[label] = pose
    return out


BAD_FLOATS = {"NaN": math.nan, "inf": math.inf, "-inf": -math.inf, "negative": -1.0, "huge": 1e12}


@dataclass
class Case:
    name: str  # the public service or action
    label: str
    request: object
    expect: str | None  # a phrase of the refusal (case-insensitive); None: any answer in time (no input to break)
    limit_s: float = LIMIT_S


def service_cases(scene_id: str, data_dir) -> list[Case]:
    cases: list[Case] = []
    add = cases.append

    # /mira/render_views
    def render(**fields) -> RenderViews.Request:
        request = RenderViews.Request(
            scene_id=scene_id, view_poses=[GOOD_POSE], projection="orthographic", width=16, height=8,
            pixel_size_m=0.01, near_m=0.0, far_m=1.0, fx=20.0, fy=20.0, cx=8.0, cy=4.0,
        )  # fmt: skip
        for key, value in fields.items():
            setattr(request, key, value)
        return request

    for label, sid in {"unknown": "scene-9999", "empty": "", "long": LONG}.items():
        add(Case("/mira/render_views", f"scene_id {label}", render(scene_id=sid), "scene id"))
    for label, projection in {"unknown": "fisheye", "empty": "", "long": LONG}.items():
        add(Case("/mira/render_views", f"projection {label}", render(projection=projection), "projection"))
    add(Case("/mira/render_views", "no view poses", render(view_poses=[]), "no view poses"))
    for label, pose in bad_poses().items():
        add(Case("/mira/render_views", f"view pose {label}", render(view_poses=[GOOD_POSE, pose]), "view pose 1"))
    add(Case("/mira/render_views", "width 0", render(width=0), "image size"))
    add(Case("/mira/render_views", "height 0", render(height=0), "image size"))
    add(Case("/mira/render_views", "huge size", render(width=HUGE_U32, height=HUGE_U32), "exceeds the limit"))
    add(Case("/mira/render_views", "10000 views", render(view_poses=[GOOD_POSE] * 10_000, width=64, height=64),
             "exceeds the limit"))  # fmt: skip
    for label, value in {**BAD_FLOATS, "zero": 0.0}.items():
        if label != "huge":
            add(Case("/mira/render_views", f"pixel_size_m {label}", render(pixel_size_m=value), "pixel_size_m"))
    for label, value in BAD_FLOATS.items():
        if label != "huge":
            add(Case("/mira/render_views", f"near_m {label}", render(near_m=value), "near"))
            add(Case("/mira/render_views", f"far_m {label}", render(far_m=-abs(value) if label != "NaN" else value),
                     "near"))  # fmt: skip
    add(Case("/mira/render_views", "far before near", render(near_m=0.5, far_m=0.1), "near"))
    for field in ("fx", "fy"):
        for label, value in {"NaN": math.nan, "inf": math.inf, "zero": 0.0, "negative": -5.0}.items():
            add(Case("/mira/render_views", f"perspective {field} {label}",
                     render(projection="perspective", **{field: value}), field))  # fmt: skip
    for field in ("cx", "cy"):
        add(Case("/mira/render_views", f"perspective {field} NaN",
                 render(projection="perspective", **{field: math.nan}), field))  # fmt: skip

    # /mira/save_scene and /mira/load_scene: ids, paths (confined to the data directory), JSON
    junk = data_dir / "junk.scene"
    junk.write_text("not a scene")
    (data_dir / "a-directory").mkdir(exist_ok=True)
    paths_out = {
        "parent": "../out.scene", "absolute outside": str(data_dir.parent / "out.scene"), "root": "/",
        "system file": "/etc/hostname", "deep parent": "a/../../../out.scene",
    }  # fmt: skip
    for label, sid in {"unknown": "scene-9999", "empty": "", "long": LONG}.items():
        add(Case("/mira/save_scene", f"scene_id {label}", SaveScene.Request(scene_id=sid, path="s.scene"), "scene id"))
    add(Case("/mira/save_scene", "no path", SaveScene.Request(scene_id=scene_id), "no path"))
    for label, path in paths_out.items():
        add(Case("/mira/save_scene", f"path {label}", SaveScene.Request(scene_id=scene_id, path=path), "outside"))
    add(Case("/mira/save_scene", "path long", SaveScene.Request(scene_id=scene_id, path=LONG), "path"))
    add(Case("/mira/save_scene", "path is a directory", SaveScene.Request(scene_id=scene_id, path="a-directory"),
             "save failed"))  # fmt: skip
    for label, info in {"a list": "[1]", "a number": "3", "broken": "{", "a string": '"x"'}.items():
        add(Case("/mira/save_scene", f"info_json {label}",
                 SaveScene.Request(scene_id=scene_id, path="s.scene", info_json=info), "info_json"))  # fmt: skip
    add(Case("/mira/load_scene", "no path", LoadScene.Request(), "no path"))
    for label, path in paths_out.items():
        add(Case("/mira/load_scene", f"path {label}", LoadScene.Request(path=path), "outside"))
    add(Case("/mira/load_scene", "missing file", LoadScene.Request(path="missing.scene"), "no scene file"))
    add(Case("/mira/load_scene", "a directory", LoadScene.Request(path="a-directory"), "no scene file"))
    add(Case("/mira/load_scene", "junk file", LoadScene.Request(path=str(junk)), "not a readable scene file"))
    add(Case("/mira/load_scene", "path long", LoadScene.Request(path=LONG), "path"))

    # /mira/query_pick and /mira/query_place
    for label, sid in {"empty": "", "unknown": "scene-9999", "long": LONG}.items():
        add(Case("/mira/query_pick", f"scene_id {label}", QueryPick.Request(scene_id=sid), "scene id"))
        add(Case("/mira/query_place", f"scene_id {label}", QueryPlace.Request(scene_id=sid, view_grid_size=2),
                 "scene id"))  # fmt: skip
    for k in (16, 1000, HUGE_U32):
        add(Case("/mira/query_pick", f"view_grid_size {k}", QueryPick.Request(scene_id=scene_id, view_grid_size=k),
                 "view_grid_size"))  # fmt: skip
        add(Case("/mira/query_place", f"view_grid_size {k}",
                 QueryPlace.Request(scene_id=scene_id, view_grid_size=k), "view_grid_size"))  # fmt: skip
    for value in (4, 1000, HUGE_U32):
        add(Case("/mira/query_place", f"pick_view_index {value}",
                 QueryPlace.Request(scene_id=scene_id, view_grid_size=2, pick_view_index=value), "pick_view_index"))  # fmt: skip
    for field in ("pick_u", "pick_v"):
        for value in (10_000, HUGE_U32):
            add(Case("/mira/query_place", f"{field} {value}",
                     QueryPlace.Request(scene_id=scene_id, view_grid_size=2, **{field: value}), "pick_u, pick_v"))  # fmt: skip
    for label, (task, reason) in {"unknown": ("juggling", "has no model"), "long": (LONG, "is not a task name"),
                                  "path-like": ("../block-insertion", "is not a task name")}.items():  # fmt: skip
        add(Case("/mira/query_pick", f"task {label}", QueryPick.Request(scene_id=scene_id, task=task), reason))
        add(Case("/mira/query_place", f"task {label}", QueryPlace.Request(scene_id=scene_id, task=task), reason))
    for label, pose in bad_poses().items():
        add(Case("/mira/query_place", f"pick_pose {label}",
                 QueryPlace.Request(scene_id=scene_id, view_grid_size=2, pick_pose=pose), "pick_pose"))  # fmt: skip

    # /mira/set_task_model: files outside the cell's data, missing or not checkpoints; the model served stays
    for label, path in {"empty": "", "outside": "/etc/passwd", "climbing": "../../etc/passwd", "long": LONG,
                        "NUL": "a\0b"}.items():  # fmt: skip
        add(Case("/mira/set_task_model", f"checkpoint {label}", SetTaskModel.Request(checkpoint=path), "checkpoint"))
    add(Case("/mira/set_task_model", "checkpoint missing", SetTaskModel.Request(checkpoint="none/last.pt"), "no file"))
    add(
        Case(
            "/mira/set_task_model", "checkpoint junk", SetTaskModel.Request(checkpoint=str(junk)), "could not be loaded"
        )
    )
    for label, task in {"long": LONG, "path-like": "../block-insertion", "with =": "a=b"}.items():
        add(Case("/mira/set_task_model", f"task {label}", SetTaskModel.Request(task=task, checkpoint=str(junk)),
                 "is not a task name"))  # fmt: skip
    add(Case("/mira/set_task_model", "a new task, junk file", SetTaskModel.Request(task="juggling",
             checkpoint=str(junk)), "could not be loaded"))  # fmt: skip

    # /mira_sim/reset_task
    for label, task in {"unknown": "juggling", "empty": "", "long": LONG, "path-like": "../block-insertion"}.items():
        add(Case("/mira_sim/reset_task", f"task {label}",
                 ResetTask.Request(task=task, distribution="in-distribution"), "task"))  # fmt: skip
    for label, dist in {"unknown": "sideways", "empty": "", "long": LONG}.items():
        add(Case("/mira_sim/reset_task", f"distribution {label}",
                 ResetTask.Request(task="block-insertion", distribution=dist), "distribution"))  # fmt: skip

    # Teaching: /mira/pixel_to_pose (policy node), /mira/pin_scene and /mira/scene_info (NeRF node),
    # /mira_sim/move_tool (bridge; a malformed or unreachable pose, nothing that would move the arm)
    def pixel(**fields) -> PixelToPose.Request:
        request = PixelToPose.Request(scene_id=scene_id, kind="pick", u=100.0, v=80.0)
        for key, value in fields.items():
            setattr(request, key, value)
        return request

    for label, sid in {"unknown": "scene-9999", "empty": "", "long": LONG}.items():
        add(Case("/mira/pixel_to_pose", f"scene_id {label}", pixel(scene_id=sid), "scene id"))
        add(Case("/mira/scene_info", f"scene_id {label}", GetSceneInfo.Request(scene_id=sid), "unknown scene id"))
        add(
            Case(
                "/mira/pin_scene", f"scene_id {label}", PinScene.Request(scene_id=sid, pinned=True), "unknown scene id"
            )
        )
    for label, kind in {"unknown": "grab", "empty": "", "long": LONG}.items():
        add(Case("/mira/pixel_to_pose", f"kind {label}", pixel(kind=kind), "kind must be"))
    for field in ("u", "v", "view_roll_rad", "view_pitch_rad", "angle_rad"):
        add(Case("/mira/pixel_to_pose", f"{field} NaN", pixel(**{field: math.nan}), "finite"))
    for field in ("view_roll_rad", "view_pitch_rad"):
        add(Case("/mira/pixel_to_pose", f"{field} 2 rad", pixel(**{field: 2.0}), "within"))
    for field, value in (("u", -5.0), ("u", 1e6), ("v", 160.0)):
        add(Case("/mira/pixel_to_pose", f"{field} {value}", pixel(**{field: value}), "outside"))
    add(Case("/mira/pixel_to_pose", "task path-like", pixel(task="../block-insertion"), "is not a task name"))
    for label, pose in bad_poses().items():
        add(Case("/mira_sim/move_tool", f"tip_pose {label}", MoveTool.Request(tip_pose=pose), "pose"))
    far = pose_to_msg(make_transform(rotation_x(np.pi), (5.0, 0.0, 0.1)))
    add(Case("/mira_sim/move_tool", "tip_pose out of reach", MoveTool.Request(tip_pose=far), "no arm configuration"))
    for label, value in {**BAD_FLOATS, "too short": 0.05}.items():
        add(Case("/mira_sim/move_tool", f"duration_s {label}",
                 MoveTool.Request(tip_pose=GOOD_POSE, duration_s=value), "duration_s"))  # fmt: skip
    # the teach node's services: scenes it is not teaching, names that are not names
    good = {"scene_id": scene_id, "dataset": "taught", "task": "block-insertion", "pick_pose": GOOD_POSE,
            "place_pose": GOOD_POSE, "taught_by": "tester", "method": "clicked"}  # fmt: skip
    add(Case("/mira/record_demonstration", "scene not being taught", RecordDemonstration.Request(**good),
             "not a scene being taught"))  # fmt: skip
    for field, value, expect in (
        ("dataset", "../escape", "not a dataset name"), ("dataset", LONG, "not a dataset name"),
        ("dataset", "..", "not a dataset name"), ("task", LONG, "is not a task name"),
        ("method", "guessed", "method must be"), ("taught_by", "", "taught_by"), ("taught_by", LONG, "taught_by"),
    ):  # fmt: skip
        add(Case("/mira/record_demonstration", f"{field} {value[:12]}",
                 RecordDemonstration.Request(**{**good, field: value}), expect))  # fmt: skip
    for label, sid in {"unknown": "scene-9999", "empty": "", "long": LONG}.items():
        add(Case("/mira/abandon_scene", f"scene_id {label}", AbandonScene.Request(scene_id=sid),
                 "not a scene being taught"))  # fmt: skip
    for dataset, episode, expect in (
        ("../escape", "seed_000002", "not a dataset name"), ("taught", "../../etc", "not an episode name"),
        ("taught", "", "not an episode name"), ("taught", "seed_000002", "no episode"),
    ):  # fmt: skip
        add(Case("/mira/delete_demonstration", f"{dataset} / {episode}",
                 DeleteDemonstration.Request(dataset=dataset, episode=episode), expect))  # fmt: skip

    # Names without request fields: nothing to malform; each must still answer in time.
    add(Case("/mira/tool_pose", "plain call", GetToolPose.Request(), None, limit_s=10.0))  # a fresh /joint_states
    add(Case("/mira_sim/oracle", "plain call", GetOraclePoses.Request(), None))
    add(Case("/mira_sim/evaluate", "plain call", EvaluateTask.Request(), None))
    add(Case("/mira_sim/camera_pose", "plain call", GetCameraPose.Request(), None))
    add(Case("/mira/suction", "release with nothing held", SetBool.Request(data=False), None))
    add(Case("/mira/stop", "stop with nothing moving", Trigger.Request(), None))
    add(Case("/mira/recover_robot", "recover with nothing wrong", Trigger.Request(), None))
    # /mira_sim/inject_fault: malformed only (a well-formed one would make the driver misbehave)
    for label, fault in {"unknown": "arm_on_fire", "empty": "", "long": LONG}.items():
        add(Case("/mira_sim/inject_fault", f"fault {label}", InjectFault.Request(fault=fault, duration_s=1.0), "fault"))
    for label, value in {**BAD_FLOATS, "zero": 0.0, "over a minute": 61.0}.items():
        add(Case("/mira_sim/inject_fault", f"duration_s {label}",
                 InjectFault.Request(fault="camera_silent", duration_s=value), "duration_s"))  # fmt: skip
    return cases


def action_cases(capture_set_msg, data_dir) -> list[Case]:
    cases: list[Case] = []
    add = cases.append
    # /mira/execute_pick_place: both poses, every malformation; and out of the workspace
    for field in ("pick_pose", "place_pose"):
        for label, pose in bad_poses().items():
            goal = ExecutePickPlace.Goal(pick_pose=GOOD_POSE, place_pose=GOOD_POSE)
            setattr(goal, field, pose)
            add(Case("/mira/execute_pick_place", f"{field} {label}", goal, field))
        far = pose_to_msg(make_transform(rotation_x(np.pi), (1e9, 0.0, 0.1)))
        goal = ExecutePickPlace.Goal(pick_pose=GOOD_POSE, place_pose=GOOD_POSE)
        setattr(goal, field, far)
        add(Case("/mira/execute_pick_place", f"{field} 1e9 m away", goal, "outside"))
    # /mira/kit: budgets, grid and scene files, refused before the capture moves the arm
    for label, value in BAD_FLOATS.items():
        add(Case("/mira/kit", f"fit_time_budget_s {label}", Kit.Goal(fit_time_budget_s=value), "fit_time_budget_s"))
    for value in (10**6, HUGE_U32):
        add(Case("/mira/kit", f"fit_max_iterations {value}", Kit.Goal(fit_max_iterations=value), "fit_max_iterations"))
    for value in (16, 1000, HUGE_U32):
        add(Case("/mira/kit", f"view_grid_size {value}", Kit.Goal(view_grid_size=value), "view_grid_size"))
    for label, path in {"parent": "../x.scene", "outside": "/etc/hostname", "long": LONG}.items():
        add(Case("/mira/kit", f"scene_file {label}", Kit.Goal(scene_file=path, dry_run=True), "path"))
    for label, (task, reason) in {
        "unknown": ("juggling", "has no model"),
        "long": (LONG, "is not a task name"),
    }.items():
        add(Case("/mira/kit", f"task {label}", Kit.Goal(task=task), reason))
    add(Case("/mira/kit", "scene_file missing", Kit.Goal(scene_file="missing.scene", dry_run=True), "no scene file"))
    # /mira/capture: counts, lengths, centre, save_dir
    for value in (361, 100_000, HUGE_U32):
        add(Case("/mira/capture", f"num_views {value}", Capture.Goal(num_views=value), "num_views"))
    for field in ("radius_m", "height_m"):
        for label, value in BAD_FLOATS.items():
            if field == "height_m" and label == "negative":
                expect = "below the table"
            elif label == "huge":
                expect = "beyond reach"
            else:
                expect = field
            add(Case("/mira/capture", f"{field} {label}", Capture.Goal(**{field: value}), expect))
    for label, value in {"NaN": math.nan, "inf": math.inf}.items():
        add(Case("/mira/capture", f"center {label}",
                 Capture.Goal(override_center=True, center=Point(x=value, y=0.0, z=0.0)), "center"))  # fmt: skip
    for label, path in {"parent": "../escaped", "absolute outside": "/tmp/escaped", "root": "/"}.items():
        add(Case("/mira/capture", f"save_dir {label}", Capture.Goal(save_dir=path), "save_dir"))
    # /mira/teach_scene: a fit budget refused before the capture moves the arm
    for value in (10**6, HUGE_U32):
        add(Case("/mira/teach_scene", f"fit_max_iterations {value}", TeachScene.Goal(fit_max_iterations=value),
                 "fit_max_iterations"))  # fmt: skip
    # /mira/calibrate_camera: counts
    for value in (1, 2, 101, HUGE_U32):
        add(Case("/mira/calibrate_camera", f"num_images {value}", CalibrateCamera.Goal(num_images=value), "num_images"))
    # /mira/fit_scene: capture sets, directories, budgets
    add(Case("/mira/fit_scene", "no capture set, no capture_dir", FitScene.Goal(), "capture_dir"))
    for label, path in {"parent": "../x", "outside": "/tmp", "root": "/"}.items():
        add(Case("/mira/fit_scene", f"capture_dir {label}", FitScene.Goal(capture_dir=path), "outside"))
    add(Case("/mira/fit_scene", "capture_dir missing", FitScene.Goal(capture_dir="missing"), "bad capture set"))
    add(Case("/mira/fit_scene", "capture_dir long", FitScene.Goal(capture_dir=LONG), "capture_dir"))
    for label, value in BAD_FLOATS.items():
        add(Case("/mira/fit_scene", f"time_budget_s {label}",
                 FitScene.Goal(capture_set=capture_set_msg, time_budget_s=value), "time_budget_s"))  # fmt: skip
    for value in (10**6, HUGE_U32):
        add(Case("/mira/fit_scene", f"max_iterations {value}",
                 FitScene.Goal(capture_set=capture_set_msg, max_iterations=value), "max_iterations"))  # fmt: skip

    def broken(change: Callable) -> FitScene.Goal:
        msg = copy.deepcopy(capture_set_msg)
        change(msg)
        return FitScene.Goal(capture_set=msg, max_iterations=5)

    add(Case("/mira/fit_scene", "fewer poses than images", broken(lambda m: m.camera_poses.pop()), "camera poses"))
    add(Case("/mira/fit_scene", "unsupported encoding", broken(lambda m: setattr(m.images[2], "encoding", "mono16")),
             "encoding"))  # fmt: skip
    add(Case("/mira/fit_scene", "image data cut short", broken(lambda m: setattr(m.images[1], "data", m.images[1].data[:100])),
             "has step"))  # fmt: skip
    add(Case("/mira/fit_scene", "empty image", broken(lambda m: (setattr(m.images[0], "width", 0),
                                                                   setattr(m.images[0], "data", b""))), "view 0"))  # fmt: skip
    for label, pose in bad_poses().items():
        add(Case("/mira/fit_scene", f"camera pose {label}", broken(lambda m, p=pose: m.camera_poses.__setitem__(3, p)),
                 "camera pose 3"))  # fmt: skip
    return cases


ACTIONS = {"/mira/kit": Kit, "/mira/execute_pick_place": ExecutePickPlace, "/mira/capture": Capture,
           "/mira/fit_scene": FitScene, "/mira/calibrate_camera": CalibrateCamera,
           "/mira/teach_scene": TeachScene}  # fmt: skip
SERVICES = {
    "/mira/render_views": RenderViews, "/mira/save_scene": SaveScene, "/mira/load_scene": LoadScene,
    "/mira/query_pick": QueryPick, "/mira/query_place": QueryPlace, "/mira_sim/reset_task": ResetTask,
    "/mira_sim/oracle": GetOraclePoses, "/mira_sim/evaluate": EvaluateTask, "/mira_sim/camera_pose": GetCameraPose,
    "/mira/suction": SetBool, "/mira/stop": Trigger, "/mira_sim/inject_fault": InjectFault,
    "/mira/recover_robot": Trigger, "/mira/set_task_model": SetTaskModel, "/mira/pixel_to_pose": PixelToPose,
    "/mira/scene_info": GetSceneInfo, "/mira/pin_scene": PinScene, "/mira/tool_pose": GetToolPose,
    "/mira_sim/move_tool": MoveTool, "/mira/record_demonstration": RecordDemonstration,
    "/mira/abandon_scene": AbandonScene, "/mira/delete_demonstration": DeleteDemonstration,
}  # fmt: skip


def public_names(node) -> tuple[set[str], set[str]]:
    """The cell's services and actions on the running graph (the /mira and /mira_sim names)."""
    services, actions = set(), set()
    for name, _ in node.get_service_names_and_types():
        if not name.startswith(("/mira/", "/mira_sim/")):
            continue
        if "/_action/" in name:
            if name.endswith("/_action/send_goal"):
                actions.add(name.removesuffix("/_action/send_goal"))
        else:
            services.add(name)
    return services, actions


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("cell-data")


@pytest.fixture(scope="module")
def cell(client_node, data_dir):
    params = [config_file("cell.yaml")]
    data = {"data_dir": str(data_dir)}
    specs = [
        NodeSpec("mira_sim_bridge", "sim_bridge", "sim_bridge", parameter_files=params),
        NodeSpec("mira_perception", "capture_node", "capture_node", parameter_files=params, parameters=data),
        NodeSpec("mira_perception", "nerf_node", "nerf_node", parameter_files=params, parameters=data),
        NodeSpec("mira_policy", "policy_node", "policy_node", parameter_files=params, parameters=data),
        NodeSpec("mira_executor", "executor_node", "executor_node", parameter_files=params),
        NodeSpec("mira_policy", "teach_node", "teach_node", parameter_files=params, parameters=data),
    ]
    group = start_graph(specs)
    yield group
    group.stop()


@pytest.fixture(scope="module")
def scene(client_node, cell):
    """A fitted scene (short fit) and the capture set behind it; the arm is still afterwards."""
    request = ResetTask.Request(task="block-insertion", seed=3, distribution="in-distribution")
    assert call(client_node, ResetTask, "/mira_sim/reset_task", request, 30.0).success
    capture = run_action(client_node, Capture, "/mira/capture", Capture.Goal(save_dir="good-capture"), 240.0)
    assert capture.result.success, capture.result.message
    fit = run_action(client_node, FitScene, "/mira/fit_scene", FitScene.Goal(capture_dir="good-capture",
                     max_iterations=20), 240.0).result  # fmt: skip
    assert fit.success, fit.message
    saved = call(client_node, SaveScene, "/mira/save_scene", SaveScene.Request(scene_id=fit.scene_id,
                 path="good.scene"), 60.0)  # fmt: skip
    assert saved.success, saved.message
    return fit.scene_id, capture.result.capture_set


def run_case(node, case: Case) -> tuple[bool, str, float]:
    """(refused, message, seconds) of one case."""
    t0 = time.monotonic()
    if case.name in ACTIONS:
        outcome = run_action(node, ACTIONS[case.name], case.name, case.request, case.limit_s + 5.0)
        elapsed = time.monotonic() - t0
        if not outcome.accepted:
            return True, "goal rejected", elapsed
        return not outcome.result.success, outcome.result.message, elapsed
    client = service_client(node, SERVICES[case.name], case.name)
    response = call_service(client, case.request, case.limit_s + 5.0, 15.0)
    return not response.success, response.message, time.monotonic() - t0


def test_every_public_name_refuses_malformed_requests_and_nothing_moves(client_node, cell, scene, data_dir):
    scene_id, capture_set_msg = scene
    # The pick's grid cached, so place queries that get past their checks answer from it.
    assert call(client_node, QueryPick, "/mira/query_pick", QueryPick.Request(scene_id=scene_id, view_grid_size=2),
                120.0).success  # fmt: skip
    services, actions = public_names(client_node)
    cases = service_cases(scene_id, data_dir) + action_cases(capture_set_msg, data_dir)
    covered = {case.name for case in cases}
    assert services | actions <= covered, f"public names without cases: {sorted((services | actions) - covered)}"
    assert set(SERVICES) <= services and set(ACTIONS) <= actions, (services, actions)

    joints = TopicRecorder(client_node, JointState, "/joint_states", depth=200_000)
    assert joints.wait_for(lambda m: len(m) > 10, 5.0)
    failures = []
    for case in cases:
        refused, message, elapsed = run_case(client_node, case)
        if case.expect is None:
            ok = elapsed < case.limit_s
        else:
            ok = refused and case.expect.lower() in message.lower() and elapsed < case.limit_s
        if not ok:
            failures.append(f"{case.name} [{case.label}]: refused={refused} in {elapsed:.1f} s: {message[:300]}")
    joints.close()
    counts: dict[str, int] = {}
    for case in cases:
        counts[case.name] = counts.get(case.name, 0) + 1
    print(f"\n{len(cases)} bad-request cases over {len(counts)} names:")
    for name, n in sorted(counts.items()):
        print(f"  {name}: {n}")
    assert not failures, f"{len(failures)} of {len(cases)} cases not refused as they should be:\n" + "\n".join(failures)
    positions = np.array([m.position for m in joints.snapshot()])
    assert len(positions) > 100 and np.abs(positions - positions[0]).max() < 1e-4, "the arm moved"
    for name, process in cell.nodes.items():
        assert process.running(), f"{name} died"


def test_a_second_goal_while_one_runs_is_rejected_and_late_cancels_are_harmless(client_node, cell, scene):
    scene_id, _ = scene
    joints = TopicRecorder(client_node, JointState, "/joint_states", depth=200_000)
    assert joints.wait_for(lambda m: len(m) > 10, 5.0)
    # A dry run on the saved scene: the whole cycle but the motion (the default grid: long enough).
    first: dict = {}

    def run_first() -> None:
        first["outcome"] = run_action(
            client_node, Kit, "/mira/kit", Kit.Goal(scene_file="good.scene", dry_run=True), 300.0,
            on_accepted=lambda handle: first.setdefault("handle", handle),
        )  # fmt: skip

    thread = threading.Thread(target=run_first, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30.0
    while "handle" not in first and time.monotonic() < deadline:
        time.sleep(0.05)
    assert "handle" in first, "the first kit goal was not accepted"
    second = run_action(client_node, Kit, "/mira/kit", Kit.Goal(scene_file="good.scene", dry_run=True), 10.0)
    assert not second.accepted, "a second kit goal was accepted while one ran"
    busy = run_action(client_node, ExecutePickPlace, "/mira/execute_pick_place",
                      ExecutePickPlace.Goal(pick_pose=GOOD_POSE, place_pose=GOOD_POSE), 10.0)  # fmt: skip
    assert not busy.accepted, "the executor took a pick-and-place goal in the middle of a cycle"
    thread.join(timeout=300.0)
    assert not thread.is_alive() and first["outcome"].result.success, first["outcome"].result

    # A second fit while one runs.
    fitting: dict = {}
    fit_thread = threading.Thread(
        target=lambda: fitting.setdefault("outcome", run_action(
            client_node, FitScene, "/mira/fit_scene", FitScene.Goal(capture_dir="good-capture", max_iterations=60),
            240.0, on_accepted=lambda handle: fitting.setdefault("handle", handle),
        )), daemon=True,
    )  # fmt: skip
    fit_thread.start()
    deadline = time.monotonic() + 30.0
    while "handle" not in fitting and time.monotonic() < deadline:
        time.sleep(0.05)
    assert "handle" in fitting, "the first fit goal was not accepted"
    again = run_action(client_node, FitScene, "/mira/fit_scene", FitScene.Goal(capture_dir="good-capture"), 10.0)
    assert not again.accepted, "a second fit was accepted while one ran"
    fit_thread.join(timeout=240.0)
    assert fitting["outcome"].result.success, fitting["outcome"].result.message
    # Cancelling a goal that has ended: answered, nothing else happens.
    answer = first["handle"].cancel_goal_async()
    deadline = time.monotonic() + LIMIT_S
    while not answer.done() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert answer.done() and not answer.result().goals_canceling
    joints.close()
    positions = np.array([m.position for m in joints.snapshot()])
    assert len(positions) > 100 and np.abs(positions - positions[0]).max() < 1e-4, "the arm moved"
    for name, process in cell.nodes.items():
        assert process.running(), f"{name} died"
    assert call(client_node, QueryPick, "/mira/query_pick", QueryPick.Request(scene_id=scene_id, view_grid_size=2),
                120.0).success  # fmt: skip
