"""Bring up the cell's node processes from the pip environment (the stand-in for ``ros2 launch``).

    ros2 run mira_bringup stack sim            # the simulated cell: pybullet UR5 bridge
    ros2 run mira_bringup stack sim-capture    # + the capture node
    ros2 run mira_bringup stack sim-perception # + the NeRF node
    ros2 run mira_bringup stack sim-full       # + the policy, executor and teach nodes and the console: the whole cell
    ros2 run mira_bringup stack real           # the MIRA nodes for the real UR5 (start its driver first)

The same node lists feed ``launch/sim_cell.launch.py`` on a real ROS 2 install, so the two
ways of starting the cell cannot drift apart. Ctrl-C (or SIGTERM) stops every process.

A node that exits is started again after ``RespawnPolicy.delay_s`` while the others run on (a
cycle in flight fails with the reason; the next one finds the node back), as ``respawn=True``
does in the launch files and ``restart: unless-stopped`` in the compose files. A node that keeps
dying (``max_restarts`` within ``window_s``) stops the stack. ``--no-respawn`` stops every node
when one exits instead.
"""

from __future__ import annotations

import argparse
import dataclasses
import signal
import sys
import threading
import time
from pathlib import Path

import yaml

from mira_bringup.executables import config_file
from mira_bringup.processes import NodeSpec, ProcessGroup
from mira_common.data_dir import cell_data_dir
from mira_perception.calibration.files import CAMERA_INFO_FILE, HAND_EYE_FILE


def calibration_parameter_files(data_dir: Path | None = None) -> list[Path]:
    """The hand-eye parameter file ``calibrate_camera`` wrote to the cell's calibration directory
    (``<data dir>/calibration``), if there is one."""
    path = (data_dir or cell_data_dir()) / "calibration" / HAND_EYE_FILE
    return [path] if path.is_file() else []


def wrist_camera_info_url(data_dir: Path | None = None) -> str:
    """The real camera driver's camera_info_url: the calibration's intrinsics once ``calibrate_camera``
    wrote them, else the nominal ones shipped in mira_bringup."""
    path = (data_dir or cell_data_dir()) / "calibration" / CAMERA_INFO_FILE
    return f"file://{path.resolve()}" if path.is_file() else "package://mira_bringup/config/wrist_camera.yaml"


def stack_nodes(stack: str, params_file: Path | None = None) -> list[NodeSpec]:
    params = [params_file or config_file("cell.yaml")]
    if stack == "real":  # the real cell's overrides (IO pins, speeds), then its calibration, on top
        params.append(config_file("real_cell.yaml"))
        params += calibration_parameter_files()
    bridge = NodeSpec("mira_sim_bridge", "sim_bridge", "sim_bridge", parameter_files=params)
    capture = NodeSpec("mira_perception", "capture_node", "capture_node", parameter_files=params)
    nerf = NodeSpec("mira_perception", "nerf_node", "nerf_node", parameter_files=params)
    policy = NodeSpec("mira_policy", "policy_node", "policy_node", parameter_files=params)
    executor = NodeSpec("mira_executor", "executor_node", "executor_node", parameter_files=params)
    ur_io = NodeSpec("mira_executor", "ur_io_adapter", "ur_io_adapter", parameter_files=params)
    console = NodeSpec("mira_console", "console_node", "console_node", parameter_files=params)
    teach = NodeSpec("mira_policy", "teach_node", "teach_node", parameter_files=params)
    stacks = {
        "sim": [bridge],
        "sim-capture": [bridge, capture],
        "sim-perception": [bridge, capture, nerf],
        "sim-full": [bridge, capture, nerf, policy, executor, teach, console],
        "real": [capture, nerf, policy, executor, ur_io, teach, console],
    }
    if stack not in stacks:
        raise ValueError(f"unknown stack {stack!r}; choose from {sorted(stacks)}")
    return stacks[stack]


def stack_with(stack: str, overrides: dict[str, dict[str, object]], without: tuple[str, ...] = ()) -> list[NodeSpec]:
    """``stack_nodes(stack)`` with per-node parameters set on top of the YAML (node name -> {name: value}),
    leaving out the nodes named in ``without``."""
    names = {spec.name for spec in stack_nodes(stack)}
    unknown = (set(overrides) | set(without)) - names
    if unknown:
        raise ValueError(f"{sorted(unknown)} not in stack {stack!r} ({sorted(names)})")
    return [
        dataclasses.replace(spec, parameters={**spec.parameters, **overrides.get(spec.name, {})})
        for spec in stack_nodes(stack)
        if spec.name not in without
    ]


def node_instance(spec: NodeSpec, name: str, remappings: dict[str, str]) -> NodeSpec:
    """A further instance of ``spec``'s node, under the ROS node name ``name``, with topic and
    service names remapped (from -> to), e.g. a second policy node serving another checkpoint.

    Parameter files are keyed by node name, so the values they hold for ``spec.name`` are passed to
    the instance explicitly (``spec.parameters`` on top, as for the original)."""
    values: dict[str, object] = {}
    for path in spec.parameter_files:
        section = (yaml.safe_load(Path(path).read_text()) or {}).get(spec.name, {})
        values.update(_flat(section.get("ros__parameters", {})))
    return dataclasses.replace(
        spec,
        name=name,
        parameters={**values, **spec.parameters},
        remappings={**spec.remappings, "__node": name, **remappings},
    )


def _flat(parameters: dict[str, object], prefix: str = "") -> dict[str, object]:
    """Nested YAML parameters as the dotted names ``-p`` takes."""
    out: dict[str, object] = {}
    for key, value in parameters.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


STACK_NAMES = ("sim", "sim-capture", "sim-perception", "sim-full", "real")


@dataclasses.dataclass(frozen=True)
class RespawnPolicy:
    delay_s: float = 2.0  # before a node that exited is started again
    max_restarts: int = 5  # more restarts of one node than this within window_s stop the stack
    window_s: float = 300.0


def supervise(group: ProcessGroup, stop: threading.Event, policy: RespawnPolicy | None) -> bool:
    """Watch the group until ``stop`` is set (True) or a node exits that may not come back (False):
    with ``policy``, a node that exits is started again (reported on stderr); without, none may exit."""
    restarts: dict[str, list[float]] = {}
    while not stop.wait(0.5):
        for name in group.failed():
            code = group[name].process.poll()
            if policy is None:
                print(f"stack: {name} exited (code {code}); stopping the rest", file=sys.stderr, flush=True)
                return False
            now = time.monotonic()
            recent = [t for t in restarts.get(name, []) if now - t < policy.window_s]
            if len(recent) >= policy.max_restarts:
                print(
                    f"stack: {name} exited (code {code}) {len(recent) + 1} times within {policy.window_s:.0f} s; "
                    "stopping the rest",
                    file=sys.stderr,
                    flush=True,
                )
                return False
            print(
                f"stack: {name} exited (code {code}); starting it again in {policy.delay_s:.0f} s",
                file=sys.stderr,
                flush=True,
            )
            if stop.wait(policy.delay_s):
                return True
            group.restart(name)
            restarts[name] = [*recent, now]
    return True


def main(argv: list[str] | None = None) -> int:
    from rclpy.utilities import remove_ros_args

    args_in = remove_ros_args(sys.argv if argv is None else argv)[1:]
    parser = argparse.ArgumentParser(prog="stack", description="Start the MIRA cell's nodes; Ctrl-C stops them all.")
    parser.add_argument("stack", choices=STACK_NAMES, help="which set of nodes to run")
    parser.add_argument(
        "--params-file", type=Path, default=None, help="parameter YAML (default: mira_bringup's cell.yaml)"
    )
    parser.add_argument(
        "--no-respawn", action="store_true", help="stop every node when one exits (default: start it again)"
    )
    args = parser.parse_args(args_in)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    group = ProcessGroup(stack_nodes(args.stack, args.params_file)).start()
    try:
        stopped = supervise(group, stop, None if args.no_respawn else RespawnPolicy())
    finally:
        codes = group.stop()
    print(f"stack: stopped {codes}", file=sys.stderr)
    return 0 if stopped else 1


if __name__ == "__main__":
    sys.exit(main())
