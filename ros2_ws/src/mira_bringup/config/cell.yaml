# Parameters of every MIRA cell node (the defaults; copy and edit for another cell).
# Frames: base_link is the robot base (table top at z = 0); lengths in metres, angles in radians.
sim_bridge:
  ros__parameters:
    physics_hz: 240.0
    speed: 1.0                  # simulated seconds per wall second; != 1 needs use_sim_time on clients
    joint_state_rate_hz: 100.0
    camera_rate_hz: 5.0         # frames are rendered only while someone subscribes
    camera:
      width: 640
      height: 480
      fx: 450.0
      fy: 450.0
      cx: 320.0
      cy: 240.0
      # Mount of the camera's optical frame on the flange (tool0): [x, y, z, roll, pitch, yaw].
      T_flange_camera_xyz_rpy: [0.0, -0.10, 0.0, 0.0, 0.0, 0.0]
    task:
      name: "block-insertion"   # scene built at start-up ("" for an empty table)
      seed: 0
      distribution: "in-distribution"
