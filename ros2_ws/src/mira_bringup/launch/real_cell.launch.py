"""Bring up the real MIRA cell: UR driver, wrist camera driver and the MIRA nodes.

    ros2 launch mira_bringup real_cell.launch.py robot_ip:=192.168.56.101 camera_device:=/dev/video0

Needs a ROS 2 Jazzy install with ur_robot_driver (apt: ros-jazzy-ur) and usb_cam
(ros-jazzy-usb-cam). The MIRA node list comes from mira_bringup.stack ("real"), the same
parameters file as in simulation plus real_cell.yaml (IO pins, speeds) and the hand-eye
calibration that ``calibrate_camera`` wrote to the cell's calibration directory, when there is one.
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription, OpaqueFunction
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from mira_bringup.stack import stack_nodes, wrist_camera_info_url


def _mira_nodes(context, *args, **kwargs):
    return [
        Node(
            package=spec.package,
            executable=spec.executable,
            name=spec.name,
            parameters=[str(f) for f in spec.parameter_files],  # cell.yaml, real_cell.yaml, the calibration
            output="screen",
            respawn=True,  # a node that exits comes back, the others run on (as the stack launcher)
            respawn_delay=2.0,
        )
        for spec in stack_nodes("real")
    ]


def generate_launch_description() -> LaunchDescription:
    ur_launch = Path(get_package_share_directory("ur_robot_driver")) / "launch" / "ur_control.launch.py"
    return LaunchDescription(
        [
            DeclareLaunchArgument("robot_ip", description="IP address of the UR5 controller"),
            DeclareLaunchArgument("camera_device", default_value="/dev/video0", description="wrist camera device"),
            IncludeLaunchDescription(
                PythonLaunchDescriptionSource(str(ur_launch)),
                launch_arguments={
                    "ur_type": "ur5",
                    "robot_ip": LaunchConfiguration("robot_ip"),
                    "launch_rviz": "false",
                    "initial_joint_controller": "scaled_joint_trajectory_controller",
                }.items(),
            ),
            Node(
                package="usb_cam",
                executable="usb_cam_node_exe",
                name="wrist_camera",
                parameters=[
                    {
                        "video_device": LaunchConfiguration("camera_device"),
                        "image_width": 640,
                        "image_height": 480,
                        "pixel_format": "yuyv2rgb",
                        "camera_info_url": wrist_camera_info_url(),  # the calibration's, once there is one
                    }
                ],
                remappings=[("image_raw", "/wrist_camera/image_raw"), ("camera_info", "/wrist_camera/camera_info")],
            ),
            OpaqueFunction(function=_mira_nodes),
        ]
    )
