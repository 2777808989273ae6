"""The cell's Fast DDS profile: every node process loads it, Fast DDS parses it, it gives the
services' response writers a longer wait for their client and every participant a 4 s liveliness
lease, so a killed process leaves the graph within seconds (mira_common.dds_profiles)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET

from std_srvs.srv import Trigger

from mira_common.dds_profiles import PROFILES_ENV, PROFILES_FILE, use_cell_dds_profiles
from mira_common.service_call import call_service, service_client

NS = {"dds": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}

# A node run as every MIRA node is (run_node), serving a Trigger that reports the profiles file
# the process was given.
NODE = """
    import os
    import rclpy
    from mira_common.node_runner import run_node

    def make_node():
        node = rclpy.create_node("profile_check")
        def answer(_request, response):
            response.success, response.message = True, os.environ.get("{env}", "")
            return response
        node.create_service(Trigger, "/mira_test/profile_check", answer)
        node.get_logger().info("profile check ready")
        return node

    from std_srvs.srv import Trigger
    run_node(make_node)
"""


def seconds(element) -> float:
    return int(element.find("dds:sec", NS).text) + int(element.find("dds:nanosec", NS).text) * 1e-9


def test_the_profile_sets_the_service_response_wait_and_a_short_lease():
    profiles = ET.parse(PROFILES_FILE).getroot().find("dds:profiles", NS)
    assert [(p.tag.split("}")[1], p.get("profile_name")) for p in profiles] == [
        ("participant", "cell_participant"),
        ("publisher", "service"),
    ]
    wait = profiles.find("dds:publisher/dds:qos/dds:reliability/dds:max_blocking_time", NS)
    assert seconds(wait) >= 1.0  # Fast DDS's default, 100 ms, lost answers here
    participant = profiles.find("dds:participant", NS)
    assert participant.get("is_default_profile") == "true"
    discovery = participant.find("dds:rtps/dds:builtin/dds:discovery_config", NS)
    lease, announcement = (
        seconds(discovery.find("dds:leaseDuration", NS)),
        seconds(discovery.find("dds:leaseAnnouncement", NS)),
    )
    assert lease <= 5.0 and announcement * 3 <= lease  # three announcements may be lost before a live node is dropped


def test_a_users_own_profiles_are_kept():
    assert use_cell_dds_profiles({}) == str(PROFILES_FILE)
    theirs = {PROFILES_ENV: "/etc/their_profiles.xml"}
    assert (
        use_cell_dds_profiles(theirs) == "/etc/their_profiles.xml" and theirs[PROFILES_ENV] == "/etc/their_profiles.xml"
    )


def test_a_node_process_loads_the_profile_and_fast_dds_parses_it(client_node, tmp_path):
    env = {k: v for k, v in os.environ.items() if k != PROFILES_ENV}  # as a plain `ros2 run` would start
    process = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(NODE.format(env=PROFILES_ENV))],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        client = service_client(client_node, Trigger, "/mira_test/profile_check")
        answer = call_service(client, Trigger.Request(), timeout_s=20.0, wait_for_service_s=15.0)
        assert answer.success and answer.message == str(PROFILES_FILE)
    finally:
        process.send_signal(signal.SIGINT)  # as ProcessGroup stops nodes
        try:
            output, _ = process.communicate(timeout=20)
        except subprocess.TimeoutExpired:  # its shutdown is not what this test is about
            process.kill()
            output, _ = process.communicate()
    assert "profile check ready" in output
    assert "XMLPARSER" not in output, output  # Fast DDS says so when it cannot parse a profiles file
    # ... as it does for a broken one (what the assertion above would catch)
    broken = tmp_path / "broken.xml"
    broken.write_text(PROFILES_FILE.read_text().replace("<sec>5</sec>", "<sec>five</sec>"))
    bad = subprocess.run(
        [sys.executable, "-c", "import rclpy; rclpy.init(); rclpy.create_node('broken_profile'); rclpy.shutdown()"],
        env={**env, PROFILES_ENV: str(broken)},
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert "XMLPARSER" in bad.stdout + bad.stderr
