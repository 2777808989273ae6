"""Policy node in the graph: bridge, capture and NeRF node (short fit) and the policy node as processes.

The model is a small randomly initialised checkpoint written here (what it answers is not judged,
only that the node answers, refuses clearly and keeps serving); views are a 2 x 2 grid of 64 x 32.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch
from graph_client import call, start_graph
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from mira_bringup.executables import config_file
from mira_bringup.processes import NodeSpec
from mira_bringup.stack import node_instance
from mira_common.action_call import run_action
from mira_common.ros_conversions import image_from_msg, transform_from_msg
from mira_common.served_models import ServedModelsListener
from mira_interfaces.action import Capture, FitScene
from mira_interfaces.srv import QueryPick, QueryPlace, ResetTask, SetTaskModel
from mira_policy.agent import AgentConfig, MiraAgent
from mira_policy.checkpoints import checkpoint_digest, write_run_info
from mira_policy.models import FCNConfig, PickConfig, TransportConfig
from mira_policy.training import save_checkpoint

pytestmark = pytest.mark.graph
PARAMS = [config_file("cell.yaml")]
VIEWS = {"grid_k": 2, "view_width": 64, "view_height": 32, "pixel_size_m": 0.0156}
SMALL = AgentConfig(
    pick=PickConfig(FCNConfig(out_channels=1, base_width=4, levels=2)),
    transport=TransportConfig(FCNConfig(out_channels=4, base_width=4, levels=2), crop_radius_px=4, n_rotations=8),
    fine_pairs=4,
    view_batch=4,
)


def policy_spec(**parameters) -> NodeSpec:
    return NodeSpec("mira_policy", "policy_node", "policy_node", parameter_files=PARAMS, parameters=parameters)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> str:
    torch.manual_seed(0)
    agent = MiraAgent(SMALL)
    out = tmp_path_factory.mktemp("policy")
    save_checkpoint(out / "last.pt", agent, torch.optim.Adam(agent.parameters()), 0, np.random.default_rng(0))
    write_run_info(out, {"command": "random init (test)"}, SMALL)
    return str(out / "last.pt")


@pytest.fixture(scope="module")
def scene_id(client_node) -> str:
    specs = [
        NodeSpec("mira_sim_bridge", "sim_bridge", "sim_bridge", parameter_files=PARAMS),
        NodeSpec("mira_perception", "capture_node", "capture_node", parameter_files=PARAMS),
        NodeSpec("mira_perception", "nerf_node", "nerf_node", parameter_files=PARAMS),
    ]
    group = start_graph(specs)
    request = ResetTask.Request(task="block-insertion", seed=1, distribution="in-distribution")
    assert call(client_node, ResetTask, "/mira_sim/reset_task", request, 30.0).success
    capture = run_action(client_node, Capture, "/mira/capture", Capture.Goal(), 180.0).result
    assert capture.success, capture.message
    goal = FitScene.Goal(capture_set=capture.capture_set, time_budget_s=10.0)
    fit = run_action(client_node, FitScene, "/mira/fit_scene", goal, 120.0).result
    assert fit.success, fit.message
    yield fit.scene_id
    group.stop()


def set_floor(client_node, value: float) -> None:
    value_msg = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    request = SetParameters.Request(parameters=[Parameter(name="confidence_floor", value=value_msg)])
    response = call(client_node, SetParameters, "/policy_node/set_parameters", request, 10.0)
    assert response.results[0].successful


def test_without_a_model_queries_are_refused_with_the_reason(client_node, scene_id):
    group = start_graph([policy_spec(checkpoint="", **VIEWS)])
    try:
        for _ in range(2):  # and it keeps answering
            pick = call(client_node, QueryPick, "/mira/query_pick", QueryPick.Request(scene_id=scene_id), 30.0)
            assert not pick.success and "no model loaded" in pick.message
        place = call(client_node, QueryPlace, "/mira/query_place", QueryPlace.Request(scene_id=scene_id), 30.0)
        assert not place.success and "no model loaded" in place.message
        assert group["policy_node"].running()
    finally:
        group.stop()


def test_the_default_tasks_model_is_set_at_run_time_by_its_parameter(client_node, scene_id, checkpoint):
    group = start_graph([policy_spec(checkpoint="", **VIEWS)])  # no task_checkpoints at all
    try:
        value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=checkpoint)
        request = SetParameters.Request(parameters=[Parameter(name="checkpoint", value=value)])
        assert call(client_node, SetParameters, "/policy_node/set_parameters", request, 30.0).results[0].successful
        pick = call(client_node, QueryPick, "/mira/query_pick", QueryPick.Request(scene_id=scene_id), 120.0)
        assert pick.success, pick.message
        assert group["policy_node"].running()
    finally:
        group.stop()


def test_queries_answer_refuse_bad_requests_and_keep_serving(client_node, scene_id, checkpoint):
    group = start_graph([policy_spec(checkpoint=checkpoint, **VIEWS)])
    try:
        refused = {
            "unknown scene id": QueryPick.Request(scene_id="scene-9999"),
            "empty scene id": QueryPick.Request(scene_id=""),
            "view_grid_size 40": QueryPick.Request(scene_id=scene_id, view_grid_size=40),
        }
        for reason, request in refused.items():
            response = call(client_node, QueryPick, "/mira/query_pick", request, 60.0)
            assert not response.success and reason in response.message, (reason, response.message)

        pick = call(client_node, QueryPick, "/mira/query_pick", QueryPick.Request(scene_id=scene_id), 120.0)
        assert pick.success, pick.message
        T_pick = transform_from_msg(pick.pick_pose)
        assert np.isfinite(T_pick).all() and 0.0 < pick.score <= 1.0 and pick.view_index < 4
        assert -0.03 < T_pick[2, 3] < 0.3  # on a rendered surface: the table or above (NeRF depth noise allowed)
        heat = image_from_msg(pick.value_map)
        assert heat.shape == (32, 64, 3) and pick.value_map.encoding == "rgb8"
        assert image_from_msg(pick.view_rgb).shape == (32, 64, 3)

        place_request = QueryPlace.Request(
            scene_id=scene_id, pick_view_index=pick.view_index, pick_u=pick.u, pick_v=pick.v, pick_pose=pick.pick_pose
        )
        place = call(client_node, QueryPlace, "/mira/query_place", place_request, 120.0)
        assert place.success, place.message
        assert "cached views" in place.message  # the pick's grid, not a second render
        assert np.isfinite(transform_from_msg(place.place_pose)).all() and 0.0 < place.score <= 1.0

        bad_pick = QueryPlace.Request(scene_id=scene_id, pick_view_index=9, pick_u=0, pick_v=0)
        response = call(client_node, QueryPlace, "/mira/query_place", bad_pick, 60.0)
        assert not response.success and "outside" in response.message

        set_floor(client_node, 1.5)  # no probability reaches it
        response = call(client_node, QueryPick, "/mira/query_pick", QueryPick.Request(scene_id=scene_id), 120.0)
        assert not response.success and "confidence floor" in response.message
        set_floor(client_node, 0.0)

        again = call(client_node, QueryPick, "/mira/query_pick", QueryPick.Request(scene_id=scene_id), 120.0)
        assert again.success and (again.view_index, again.u, again.v) == (pick.view_index, pick.u, pick.v)
        assert group["policy_node"].running()
    finally:
        group.stop()


def test_a_checkpoint_trained_on_perspective_views_is_served_with_perspective_renders(client_node, scene_id, tmp_path):
    # The paper's ablation: run.json records the demonstrations' projection and the node renders
    # its grid the same way (parameter projection: auto), through the NeRF's pinhole renderer.
    torch.manual_seed(0)
    agent = MiraAgent(SMALL)
    save_checkpoint(tmp_path / "last.pt", agent, torch.optim.Adam(agent.parameters()), 0, np.random.default_rng(0))
    write_run_info(tmp_path, {"command": "random init (test)", "projection": "perspective"}, SMALL)
    group = start_graph([policy_spec(checkpoint=str(tmp_path / "last.pt"), **VIEWS)])
    try:
        pick = call(client_node, QueryPick, "/mira/query_pick", QueryPick.Request(scene_id=scene_id), 120.0)
        assert pick.success, pick.message
        assert "perspective" in group["policy_node"].output
        T_pick = transform_from_msg(pick.pick_pose)
        assert np.isfinite(T_pick).all() and -0.03 < T_pick[2, 3] < 0.3  # on a rendered surface
        bad = policy_spec(checkpoint=str(tmp_path / "last.pt"), projection="fisheye", **VIEWS)
    finally:
        group.stop()
    group = start_graph([bad])
    try:
        refused = call(client_node, QueryPick, "/mira/query_pick", QueryPick.Request(scene_id=scene_id), 30.0)
        assert not refused.success and "fisheye" in refused.message
    finally:
        group.stop()


def test_a_second_policy_node_serves_its_own_checkpoint_on_remapped_services(client_node, scene_id, checkpoint):
    # bench/ablation_graph.py: one policy node per arm on the same fitted scene
    arm = node_instance(
        policy_spec(checkpoint=checkpoint, **VIEWS),
        "policy_node_arm0",
        {"/mira/query_pick": "/mira/arm0/query_pick", "/mira/query_place": "/mira/arm0/query_place"},
    )
    group = start_graph([policy_spec(checkpoint="", **VIEWS), arm])
    try:
        refused = call(client_node, QueryPick, "/mira/query_pick", QueryPick.Request(scene_id=scene_id), 30.0)
        assert not refused.success and "no model loaded" in refused.message
        pick = call(client_node, QueryPick, "/mira/arm0/query_pick", QueryPick.Request(scene_id=scene_id), 120.0)
        assert pick.success, pick.message
        place_request = QueryPlace.Request(
            scene_id=scene_id, pick_view_index=pick.view_index, pick_u=pick.u, pick_v=pick.v, pick_pose=pick.pick_pose
        )
        place = call(client_node, QueryPlace, "/mira/arm0/query_place", place_request, 120.0)
        assert place.success, place.message
        assert group["policy_node"].running() and group["policy_node_arm0"].running()
    finally:
        group.stop()


def test_one_node_serves_a_checkpoint_per_task_and_refuses_a_task_it_has_none_for(client_node, scene_id, tmp_path):
    # the second task's model renders its grid in perspective, so which model answered shows
    torch.manual_seed(1)
    agent = MiraAgent(SMALL)
    save_checkpoint(tmp_path / "last.pt", agent, torch.optim.Adam(agent.parameters()), 0, np.random.default_rng(1))
    write_run_info(tmp_path, {"command": "random init (test)", "projection": "perspective"}, SMALL)
    second = f"place-red-in-green={tmp_path / 'last.pt'}"
    group = start_graph([policy_spec(checkpoint="", task_checkpoints=[second, "not-an-entry"], **VIEWS)])
    try:
        assert "task_checkpoints entry 'not-an-entry' is not TASK=PATH" in group["policy_node"].output
    finally:
        group.stop()
    group = start_graph([
        policy_spec(checkpoint=checkpoint_of(tmp_path / "default"), task_checkpoints=[second], data_dir=str(tmp_path),
                    **VIEWS)
    ])  # fmt: skip
    try:
        answers = {}
        for task in ("", "block-insertion", "place-red-in-green"):
            pick = call(
                client_node, QueryPick, "/mira/query_pick", QueryPick.Request(scene_id=scene_id, task=task), 120.0
            )
            assert pick.success, pick.message
            place_request = QueryPlace.Request(
                scene_id=scene_id, pick_view_index=pick.view_index, pick_u=pick.u, pick_v=pick.v, pick_pose=pick.pick_pose,
                task=task,
            )  # fmt: skip
            place = call(client_node, QueryPlace, "/mira/query_place", place_request, 120.0)
            assert place.success and "cached views" in place.message, place.message  # that task's own grid
            answers[task] = (pick.message, place.message)
        assert all(m.startswith("block-insertion ") for m in answers[""] + answers["block-insertion"])
        assert all(m.startswith("place-red-in-green ") for m in answers["place-red-in-green"])
        output = group["policy_node"].output
        assert "place-red-in-green: model step 0" in output and "(perspective)" in output
        served = ServedModelsListener(client_node)  # latched: what the executor and the console read
        assert wait_until(lambda: served.latest is not None, 10.0)
        assert served.latest.default_task == "block-insertion"
        assert served.latest.models["place-red-in-green"]["projection"] == "perspective"
        assert served.latest.models["block-insertion"]["sha256"] == checkpoint_digest(
            (tmp_path / "default" / "last.pt").read_bytes()
        )
        t0 = time.monotonic()
        refused = call(client_node, QueryPick, "/mira/query_pick", QueryPick.Request(scene_id=scene_id, task="hanging-disks"), 30.0)  # fmt: skip
        assert not refused.success and time.monotonic() - t0 < 5.0
        assert "'hanging-disks' has no model" in refused.message and "place-red-in-green" in refused.message
        place = call(
            client_node, QueryPlace, "/mira/query_place", QueryPlace.Request(scene_id=scene_id, task="x"), 30.0
        )
        assert not place.success and "'x' has no model" in place.message
        # switched at run time, as the console's model switch does; bad entries refused with the reason
        for entries, reason in (
            (["nonsense"], "is not TASK=PATH"),
            ([f"hanging-disks={tmp_path / 'none.pt'}"], "no file"),
            ([f"block-insertion={tmp_path / 'last.pt'}"], "names the default task"),
        ):
            result = set_task_checkpoints(client_node, entries)
            assert not result.successful and reason in result.reason, result.reason
        assert set_task_checkpoints(client_node, [f"hanging-disks={tmp_path / 'last.pt'}"]).successful
        pick = call(client_node, QueryPick, "/mira/query_pick", QueryPick.Request(scene_id=scene_id, task="hanging-disks"), 120.0)  # fmt: skip
        assert pick.success and pick.message.startswith("hanging-disks "), pick.message
        gone = call(client_node, QueryPick, "/mira/query_pick", QueryPick.Request(scene_id=scene_id, task="place-red-in-green"), 30.0)  # fmt: skip
        assert not gone.success and "has no model" in gone.message
        assert wait_until(lambda: set(served.latest.models) == {"block-insertion", "hanging-disks"}, 10.0)
        # the console's model switch: one task's checkpoint set by a service, files confined to the cell's data
        switch = call(client_node, SetTaskModel, "/mira/set_task_model",
                      SetTaskModel.Request(task="stacking-objects", checkpoint="last.pt"), 30.0)  # fmt: skip
        assert switch.success and "stacking-objects: model step 0" in switch.message, switch.message
        pick = call(client_node, QueryPick, "/mira/query_pick", QueryPick.Request(scene_id=scene_id, task="stacking-objects"), 120.0)  # fmt: skip
        assert pick.success and pick.message.startswith("stacking-objects "), pick.message
        outside = call(client_node, SetTaskModel, "/mira/set_task_model",
                       SetTaskModel.Request(task="", checkpoint="/etc/hostname"), 30.0)  # fmt: skip
        assert not outside.success and "outside the cell's data directory" in outside.message
        assert wait_until(lambda: "stacking-objects" in served.latest.models, 10.0)
        assert served.latest.models["block-insertion"]["checkpoint"] == str(tmp_path / "default" / "last.pt")
        served.close()
        assert group["policy_node"].running()
    finally:
        group.stop()


def wait_until(predicate, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not predicate():
        time.sleep(0.05)
    return predicate()


def set_task_checkpoints(client_node, entries: list[str]):
    value = ParameterValue(type=ParameterType.PARAMETER_STRING_ARRAY, string_array_value=entries)
    request = SetParameters.Request(parameters=[Parameter(name="task_checkpoints", value=value)])
    return call(client_node, SetParameters, "/policy_node/set_parameters", request, 30.0).results[0]


def checkpoint_of(out) -> str:
    """A small randomly initialised orthographic checkpoint written to ``out``."""
    torch.manual_seed(0)
    agent = MiraAgent(SMALL)
    out.mkdir(parents=True, exist_ok=True)
    save_checkpoint(out / "last.pt", agent, torch.optim.Adam(agent.parameters()), 0, np.random.default_rng(0))
    write_run_info(out, {"command": "random init (test)"}, SMALL)
    return str(out / "last.pt")
