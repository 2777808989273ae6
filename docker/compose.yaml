# The simulated cell as containers (one process per service, as in the pip environment).
#   docker compose -f docker/compose.yaml up -d
#   docker compose -f docker/compose.yaml run --rm kit_once
# Host networking and IPC keep Fast DDS on this machine (shared memory + localhost discovery).
x-mira: &mira
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: mira-cell
  network_mode: host
  ipc: host
  restart: unless-stopped  # a node that exits comes back, the others run on
  environment:
    ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST
    ROS_DOMAIN_ID: "${ROS_DOMAIN_ID:-42}"
    MIRA_DATA_DIR: /mira-data  # one cell data directory for every node: taught datasets, models, history
  volumes:
    - mira-data:/mira-data

services:
  sim_bridge:
    <<: *mira
    command: ["ros2", "run", "mira_sim_bridge", "sim_bridge", "--ros-args", "--params-file", "/mira/ros2_ws/install/mira_bringup/share/mira_bringup/config/cell.yaml"]
  capture_node:
    <<: *mira
    depends_on: [sim_bridge]
    command: ["ros2", "run", "mira_perception", "capture_node", "--ros-args", "--params-file", "/mira/ros2_ws/install/mira_bringup/share/mira_bringup/config/cell.yaml"]
  nerf_node:
    <<: *mira
    command: ["ros2", "run", "mira_perception", "nerf_node", "--ros-args", "--params-file", "/mira/ros2_ws/install/mira_bringup/share/mira_bringup/config/cell.yaml"]
  policy_node:
    <<: *mira
    command: ["ros2", "run", "mira_policy", "policy_node", "--ros-args", "--params-file", "/mira/ros2_ws/install/mira_bringup/share/mira_bringup/config/cell.yaml"]
  executor_node:
    <<: *mira
    command: ["ros2", "run", "mira_executor", "executor_node", "--ros-args", "--params-file", "/mira/ros2_ws/install/mira_bringup/share/mira_bringup/config/cell.yaml"]
  teach_node:  # teaching demonstrations (the console's Teach panel)
    <<: *mira
    command: ["ros2", "run", "mira_policy", "teach_node", "--ros-args", "--params-file", "/mira/ros2_ws/install/mira_bringup/share/mira_bringup/config/cell.yaml"]
  console_node:  # the operator console on http://127.0.0.1:8080/ of the host
    <<: *mira
    command: ["ros2", "run", "mira_console", "console_node", "--ros-args", "--params-file", "/mira/ros2_ws/install/mira_bringup/share/mira_bringup/config/cell.yaml"]
  kit_once:  # one cycle against the services above
    <<: *mira
    profiles: [cycle]
    restart: "no"
    command: ["ros2", "run", "mira_executor", "kit_once"]

volumes:
  mira-data:
