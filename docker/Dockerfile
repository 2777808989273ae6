# MIRA cell against a system ROS 2 Jazzy (the real cell, or the sim stack in compose.yaml).
#   docker build -f docker/Dockerfile -t mira-cell .
FROM ros:jazzy

SHELL ["/bin/bash", "-o", "pipefail", "-c"]

# Python packages that Debian/ROS do not ship at the versions the method needs.
# torch: pick the CPU or CUDA build that matches the host; 2.13.0 is what the project is tested with.
# The base image's apt snapshot fixes these versions; pinning them here would break on every rebuild of ros:jazzy.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3-pip python3-opencv python3-yaml \
        ros-jazzy-ur ros-jazzy-usb-cam \
    && rm -rf /var/lib/apt/lists/*
RUN pip3 install --no-cache-dir --break-system-packages \
        torch==2.13.0 numpy==1.26.4 pin==4.1.0 example-robot-data==6.0.0 pybullet==3.2.7 websockets==17.4

WORKDIR /mira
COPY ros2_ws/src /mira/ros2_ws/src
COPY mira_perception /mira/mira_perception
COPY mira_policy /mira/mira_policy
COPY mira_executor /mira/mira_executor
COPY mira_sim_bridge /mira/mira_sim_bridge
# The shipped policy checkpoint; cell.yaml names it relative to MIRA_ROOT.
COPY checkpoints /mira/checkpoints

WORKDIR /mira/ros2_ws
RUN source /opt/ros/jazzy/setup.bash \
    && colcon build --event-handlers console_direct- \
    && rm -rf build log

ENV ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
    OMP_WAIT_POLICY=PASSIVE \
    MIRA_ROOT=/mira
COPY docker/entrypoint.sh /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["ros2", "launch", "mira_bringup", "sim_cell.launch.py"]
