# The real cell: UR driver, wrist camera driver and the MIRA nodes in one container.
#   ROBOT_IP=192.168.56.101 docker compose -f docker/compose.real.yaml up
# The robot runs the External Control URCap pointing at this machine; the camera is /dev/video0.
services:
  cell:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: mira-cell
    network_mode: host
    ipc: host
    devices:
      - /dev/video0:/dev/video0
    environment:
      ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST
      ROS_DOMAIN_ID: "${ROS_DOMAIN_ID:-42}"
    command: ["ros2", "launch", "mira_bringup", "real_cell.launch.py", "robot_ip:=${ROBOT_IP:?set ROBOT_IP}"]
