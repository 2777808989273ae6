# One view of a capture as it lands, on /mira/capture/views while /mira/capture runs with a
# stream_id: a fit can start on the first views (/mira/fit_scene with the same stream_id).
# The capture's last message has no image and says how it ended.
string stream_id                    # the Capture goal's stream_id
uint32 index                        # 0-based, in capture order
uint32 views_total                  # views the capture planned
sensor_msgs/Image image             # rgb8, undistorted (pinhole); empty in the ending message
geometry_msgs/Pose camera_pose      # T_base_camera, optical frame (x right, y down, z forward)
sensor_msgs/CameraInfo camera_info  # pinhole intrinsics
sensor_msgs/JointState joint_state  # measured joints when the image was taken
bool ended                          # the capture ended: complete if failure is empty
string failure                      # why the capture failed (ended messages only)
