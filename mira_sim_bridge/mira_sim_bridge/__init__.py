"""pybullet UR5 kitting cell that presents the UR driver and wrist camera interfaces."""
