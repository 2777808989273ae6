"""Capture of posed wrist-camera images and the NeRF scene representation."""
