"""Shared pure-Python pieces of the MIRA cell: UR5 model and IK, frames, camera and capture-set types, message conversion."""
