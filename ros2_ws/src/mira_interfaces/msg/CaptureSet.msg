# Posed wrist-camera images of one scene, the input of the NeRF fit.
# header.frame_id is the robot base frame all poses are expressed in (base_link).
std_msgs/Header header
sensor_msgs/Image[] images                 # rgb8, one per view
geometry_msgs/Pose[] camera_poses          # T_base_camera per view; optical frame (x right, y down, z forward)
sensor_msgs/CameraInfo camera_info         # intrinsics shared by all views
sensor_msgs/JointState[] joint_states      # measured joints when each image was taken
