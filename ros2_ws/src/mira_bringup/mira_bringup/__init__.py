"""Parameters, launch files and a process launcher for the MIRA cell."""
