# Parameters of every MIRA cell node (the defaults; copy and edit for another cell).
# Frames: base_link is the robot base (table top at z = 0); lengths in metres, angles in radians.
sim_bridge:
  ros__parameters:
    physics_hz: 240.0
    speed: 1.0                  # simulated seconds per wall second; != 1 needs use_sim_time on clients
    max_lag_s: 0.25             # simulated time the world may trail the wall clock before it pauses (a render catches up)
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
      distortion: [0.0, 0.0, 0.0, 0.0, 0.0]   # the simulated lens, plumb_bob k1 k2 p1 p2 k3
      noise_std: 0.0              # image noise per pixel and channel (0-255 scale)
      camera_info_url: ""         # as a camera driver's: "" publishes the simulated lens itself
    speed_scaling_percent: 100.0  # the pendant's speed slider (settable while running)
    joint_state_noise_rad: 0.0    # on each reported joint position
    robot:
      kinematics_file: ""         # the simulated arm's own kinematics (a ur_calibration file; "": nominal)
    noise_seed: 0
    task:
      name: "block-insertion"   # scene built at start-up ("" for an empty table)
      seed: 0
      distribution: "in-distribution"
    block_insertion:
      slot_clearance_m: 0.009   # per side, as Ravens' fixture; 0.003 is the tighter slot of the oldest records

capture_node:
  ros__parameters:
    path:
      center_xyz: [0.5, 0.0, 0.0]   # look-at point and circle centre, base_link
      radius_m: 0.25
      height_m: 0.4                 # camera height above the table (base_link z)
      num_views: 30
    T_flange_camera_xyz_rpy: [0.0, -0.10, 0.0, 0.0, 0.0, 0.0]  # hand-eye transform, as the bridge's
    kinematics_file: ""             # the arm's own kinematics (ur_calibration's YAML; "": the nominal UR5)
    speed_fraction: 0.5             # of each joint's velocity limit
    settle_velocity_rad_s: 0.002    # the arm counts as still below this (and < 1e-5 rad between samples)
    settle_timeout_s: 3.0
    image_timeout_s: 3.0            # a camera that stops publishing fails the capture after this
    table_z_m: 0.0
    table_clearance_m: 0.05         # every arm link stays this far above the table
    image_topic: /wrist_camera/image_raw
    camera_info_topic: /wrist_camera/camera_info
    data_dir: ""                    # a goal's save_dir must lie here ("": $MIRA_DATA_DIR, else $MIRA_ROOT/data)
    settle_position_rad: 0.00001    # still: moving less than this between two joint readings
    calibration:                    # /mira/calibrate_camera (calibrate_camera): the ChArUco board
      board:
        squares_x: 7
        squares_y: 5
        square_m: 0.04
        marker_m: 0.03
        dictionary: DICT_5X5_100
      board_center_xyz: [0.5, 0.0, 0.003]   # roughly (a few cm): the centre of its printed face, base_link
      board_yaw_rad: 0.0                    # its x axis (along squares_x) from base x
      num_images: 20
      directory: ""                 # "": <data_dir>/calibration (stack real loads its hand_eye.yaml)

nerf_node:
  ros__parameters:
    # The fit's budget (default of /mira/fit_scene goals) is a number of iterations, so that a fit
    # and the score it gives do not depend on how fast the machine is; the shipped checkpoint is
    # scored with these fits. The time budget only guards against a fit that never ends.
    max_iterations: 800
    time_budget_s: 1800.0
    max_scenes: 3                # most recent fitted scenes kept for /mira/render_views
    max_pinned_scenes: 2         # scenes being taught, kept besides those (/mira/pin_scene)
    max_render_pixels: 20000000  # refuse bigger render requests (121 views of 160x320 are 6.2 M)
    depth_estimator: median      # median (weight crosses 0.5) | expected (termination)
    # Renders skip occupancy cells no step of which is more opaque than this (faint haze the fit
    # left; 0: off). bench/nerf.py --haze-opacity measures what it costs and gains.
    render_haze_opacity: 0.0
    # Threads marching ray chunks at once (CPU; a GPU renders on one): bench/render_workers.py.
    render_workers: 2
    device: auto                 # auto (CUDA when present) | cpu | cuda
    data_dir: ""                 # scene files and capture dirs in requests must lie here ("": as capture_node)

executor_node:
  ros__parameters:
    pose_source: policy            # policy | oracle (sim only: ground-truth poses, to test execution alone)
    fit_time_budget_s: 0.0         # 0: the NeRF node's default
    fit_while_capturing: true      # the fit starts on the first captured views (false: after the capture)
    view_grid_size: 0              # 0: the policy node's default (11 x 11)
    T_flange_tip_xyz_rpy: [0.0, 0.0, 0.10, 0.0, 0.0, 0.0]   # suction cup tip on the flange
    kinematics_file: ""            # as capture_node's: the same file on both
    safety:
      box_min_m: [0.15, -0.55, 0.0]   # every tip waypoint inside this base_link box
      box_max_m: [0.85, 0.55, 0.6]
      table_z_m: 0.0
      tip_table_margin_m: 0.003
      link_table_margin_m: 0.03
    primitive:
      approach_distance_m: 0.10
      lift_height_m: 0.15
      # A primitive refused as asked is tried with pick and place turned together about the cup
      # axis (30 deg steps; the part lands the same). The wrist camera's housing then sits
      # elsewhere: check its clearance on a real cell before relying on it.
      cup_turns: true
    speeds:                        # fractions of each joint's velocity limit
      transfer_fraction: 0.5
      linear_fraction: 0.15
      contact_fraction: 0.05       # the descent until the cup seals

policy_node:
  ros__parameters:
    # last.pt written by `ros2 run mira_policy train` (relative: to the repository root); "" = no model
    # (queries refused). The default is the shipped one: 10 block-insertion demonstrations.
    checkpoint: checkpoints/block-insertion-10demos/last.pt
    task: block-insertion        # the task of `checkpoint`, answered when a query or kit goal names no task
    # More tasks' models, one TASK=PATH entry each (a query's or kit goal's `task` field picks one):
    # task_checkpoints: [place-red-in-green=checkpoints/place-red-in-green-10demos/last.pt]
    data_dir: ""                 # /mira/set_task_model reads checkpoints here or the shipped ones ("": as capture_node)
    device: cpu                  # cpu | cuda | auto (CUDA when present)
    grid_k: 11                   # default k x k roll/pitch grid of orthographic views (121 views)
    projection: auto             # auto (the checkpoint's demonstrations') | orthographic | perspective (ablation)
    max_tilt_rad: 0.7853981634   # grid spans roll and pitch in [-max, max] around top-down
    view_width: 320              # rendered view size and resolution (the training views')
    view_height: 160
    pixel_size_m: 0.003125
    render_timeout_s: 600.0      # for /mira/render_views of the whole grid
    cache_size: 2                # rendered grids kept (per scene id and k) for /mira/query_place
    confidence_floor: 0.0        # refuse when the chosen action's softmax probability is below this
    refine_place: true           # place between the 36 rotation bins and the pixels (parabola through the peak's neighbours)
    # Render the grid with this many times the pixel size, rank the views on those renders and
    # render at full size only those that can still win (1: every view at full size). 2 is scored
    # paired against 1 on the same fits (results/coarse-render-search-validation.md).
    coarse_render_factor: 2
    pick_fine_views: 12          # views rendered at full size for the pick when the grid is coarse
console_node:
  ros__parameters:
    host: 127.0.0.1              # another address needs `token`; reach it by an SSH tunnel instead (docs/console.md)
    port: 8080                   # 0: any free port (tests)
    token: ""                    # access token asked of every request when host is not loopback
    state_rate_hz: 5.0           # state updates sent to each page
    camera_rate_hz: 2.0          # wrist-camera frames shown per second at most
    data_dir: ""                 # the cycle history is kept here ("": as capture_node)
    watched_nodes: [sim_bridge, capture_node, nerf_node, policy_node, executor_node, teach_node]
teach_node:
  ros__parameters:
    data_dir: ""                 # datasets are written to <data_dir>/demos/<dataset> ("": as capture_node)
    grid_k: 11                   # the grid the negative views are drawn from (the policy's)
    negatives: 120               # random grid views rendered per episode, as make_model collects
    projection: orthographic     # views rendered (perspective: the paper's ablation)
    max_scenes: 2                # scenes being taught at once (each pinned in the NeRF node)
    fit_while_capturing: true    # the fit starts while the views land, as the kit cycle's
