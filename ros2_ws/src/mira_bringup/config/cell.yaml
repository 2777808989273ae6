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

capture_node:
  ros__parameters:
    path:
      center_xyz: [0.5, 0.0, 0.0]   # look-at point and circle centre, base_link
      radius_m: 0.25
      height_m: 0.4                 # camera height above the table (base_link z)
      num_views: 30
    T_flange_camera_xyz_rpy: [0.0, -0.10, 0.0, 0.0, 0.0, 0.0]  # hand-eye transform, as the bridge's
    speed_fraction: 0.5             # of each joint's velocity limit
    settle_velocity_rad_s: 0.002    # the arm counts as still below this (and < 1e-5 rad between samples)
    settle_timeout_s: 3.0
    image_timeout_s: 3.0            # a camera that stops publishing fails the capture after this
    table_z_m: 0.0
    table_clearance_m: 0.05         # every arm link stays this far above the table
    image_topic: /wrist_camera/image_raw
    camera_info_topic: /wrist_camera/camera_info

nerf_node:
  ros__parameters:
    time_budget_s: 60.0          # fitting wall time per scene (default of /mira/fit_scene goals)
    max_iterations: 100000
    max_scenes: 3                # most recent fitted scenes kept for /mira/render_views
    max_render_pixels: 20000000  # refuse bigger render requests (121 views of 160x320 are 6.2 M)
    depth_estimator: median      # median (weight crosses 0.5) | expected (termination)
    device: auto                 # auto (CUDA when present) | cpu | cuda
