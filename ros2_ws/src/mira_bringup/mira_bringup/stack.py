"""Bring up the cell's node processes from the pip environment (the stand-in for ``ros2 launch``).

    ros2 run mira_bringup stack sim            # the simulated cell: pybullet UR5 bridge
    ros2 run mira_bringup stack sim-capture    # + the capture node
    ros2 run mira_bringup stack sim-perception # + the NeRF node
    ros2 run mira_bringup stack sim-full       # + the policy and executor nodes: the whole cell
    ros2 run mira_bringup stack real           # the MIRA nodes for the real UR5 (start its driver first)

The same node lists feed ``launch/sim_cell.launch.py`` on a real ROS 2 install, so the two
ways of starting the cell cannot drift apart. Ctrl-C (or SIGTERM) stops every process.
"""

from __future__ import annotations

import argparse
import dataclasses
import signal
import sys
import threading
from pathlib import Path

import yaml

from mira_bringup.executables import config_file
from mira_bringup.processes import NodeSpec, ProcessGroup


def stack_nodes(stack: str, params_file: Path | None = None) -> list[NodeSpec]:
    params = [params_file or config_file("cell.yaml")]
    if stack == "real":  # the real cell's overrides (hand-eye calibration, IO pins) on top
        params.append(config_file("real_cell.yaml"))
    bridge = NodeSpec("mira_sim_bridge", "sim_bridge", "sim_bridge", parameter_files=params)
    capture = NodeSpec("mira_perception", "capture_node", "capture_node", parameter_files=params)
    nerf = NodeSpec("mira_perception", "nerf_node", "nerf_node", parameter_files=params)
    policy = NodeSpec("mira_policy", "policy_node", "policy_node", parameter_files=params)
    executor = NodeSpec("mira_executor", "executor_node", "executor_node", parameter_files=params)
    ur_io = NodeSpec("mira_executor", "ur_io_adapter", "ur_io_adapter", parameter_files=params)
    stacks = {
        "sim": [bridge],
        "sim-capture": [bridge, capture],
        "sim-perception": [bridge, capture, nerf],
        "sim-full": [bridge, capture, nerf, policy, executor],
        "real": [capture, nerf, policy, executor, ur_io],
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


def main(argv: list[str] | None = None) -> int:
    from rclpy.utilities import remove_ros_args

    args_in = remove_ros_args(sys.argv if argv is None else argv)[1:]
    parser = argparse.ArgumentParser(prog="stack", description="Start the MIRA cell's nodes; Ctrl-C stops them all.")
    parser.add_argument("stack", choices=STACK_NAMES, help="which set of nodes to run")
    parser.add_argument(
        "--params-file", type=Path, default=None, help="parameter YAML (default: mira_bringup's cell.yaml)"
    )
    args = parser.parse_args(args_in)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    group = ProcessGroup(stack_nodes(args.stack, args.params_file)).start()
    try:
        while not stop.wait(0.5):
            if group.failed():
                print(f"stack: {group.failed()} exited; stopping the rest", file=sys.stderr)
                break
    finally:
        codes = group.stop()
    print(f"stack: stopped {codes}", file=sys.stderr)
    return 0 if stop.is_set() else 1


if __name__ == "__main__":
    sys.exit(main())
