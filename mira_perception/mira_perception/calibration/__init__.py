"""Camera and hand-eye calibration from a ChArUco board (mira_common.charuco_board): the poses to
view it from, the solve, and the files a calibrated cell reads. No ROS here."""
