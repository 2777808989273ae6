# Overrides of cell.yaml for the real UR5 cell. Measure these on your cell.
capture_node:
  ros__parameters:
    # The camera's optical frame in tool0, [x, y, z, roll, pitch, yaw] (m, rad), as designed: the
    # starting guess of calibrate_camera, whose measured mount (<data dir>/calibration/hand_eye.yaml)
    # stack real loads on top of this file.
    T_flange_camera_xyz_rpy: [0.0, -0.10, 0.0, 0.0, 0.0, 0.0]
    speed_fraction: 0.3          # slower than in simulation near people
executor_node:
  ros__parameters:
    pose_source: policy
    T_flange_tip_xyz_rpy: [0.0, 0.0, 0.10, 0.0, 0.0, 0.0]   # measured cup tip
    primitive:
      cup_turns: false             # until the wrist camera's clearance at turned wrists is checked
ur_io_adapter:
  ros__parameters:
    valve_pin: 0                 # standard digital output wired to the vacuum valve
    sensor_pin: 0                # standard digital input of the vacuum switch
    sensor_active_high: true
    set_io_timeout_s: 2.0
console_node:
  ros__parameters:
    watched_nodes: [capture_node, nerf_node, policy_node, executor_node, ur_io_adapter, teach_node]
