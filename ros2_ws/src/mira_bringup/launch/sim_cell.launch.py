"""Launch the simulated MIRA cell on a real ROS 2 install.

    ros2 launch mira_bringup sim_cell.launch.py stack:=sim-capture

The node lists come from mira_bringup.stack, the same ones the pip environment's
``ros2 run mira_bringup stack <name>`` starts, so the two cannot drift apart.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from mira_bringup.stack import STACK_NAMES, stack_nodes


def _nodes(context, *args, **kwargs):
    stack = LaunchConfiguration("stack").perform(context)
    return [
        Node(
            package=spec.package,
            executable=spec.executable,
            name=spec.name,
            parameters=[str(f) for f in spec.parameter_files],
            output="screen",
            respawn=True,  # a node that exits comes back, the others run on (as the stack launcher)
            respawn_delay=2.0,
        )
        for spec in stack_nodes(stack)
    ]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription(
        [
            DeclareLaunchArgument("stack", default_value="sim-capture", description=" | ".join(STACK_NAMES)),
            OpaqueFunction(function=_nodes),
        ]
    )
