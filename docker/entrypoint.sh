#!/usr/bin/env bash
# Source the system ROS and the MIRA workspace, then run the given command.
set -e
set +u
# shellcheck disable=SC1091
source /opt/ros/jazzy/setup.bash
# shellcheck disable=SC1091
source /mira/ros2_ws/install/setup.bash
exec "$@"
