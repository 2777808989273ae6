"""The cell's Fast DDS profiles: a service's response waits for its client to be matched.

A client can see a server, and send its request, before the server has matched the client's
response reader (discovery is two one-way exchanges; under load the second can lag by a
periodic announcement). rmw_fastrtps then waits the response writer's ``max_blocking_time``,
100 ms by default, and drops the answer ("failed to send response (timeout): client will not
receive response"); the client waits out its whole deadline. Seen here as a refusal that a
just-started policy node sends at once and the test never got, in 2 of 2 full test runs one day.
rmw_fastrtps reads that time from the XML publisher profile named "service" (ros2/rmw_fastrtps#704),
which ``fastdds_profiles.xml`` sets to 5 s, for response writers only.

The same file shortens every participant's liveliness lease from Fast DDS's 20 s to 4 s (an
announcement every second): a process killed without a goodbye leaves the graph in about 4 s,
so a caller whose server was killed gives up that soon.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping
from pathlib import Path

PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"  # Fast DDS 2.x, as in ROS 2 Jazzy
PROFILES_FILE = Path(__file__).with_name("fastdds_profiles.xml")


def use_cell_dds_profiles(environ: MutableMapping[str, str] = os.environ) -> str:
    """Point Fast DDS at the cell's profiles unless profiles of the user's own are named; returns
    the file in use. Fast DDS reads it once per process, when the first participant is made:
    call this before ``rclpy.init``."""
    return environ.setdefault(PROFILES_ENV, str(PROFILES_FILE))
