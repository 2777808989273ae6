"""Fixtures of every test suite (``tests/`` and the packages' ``test/``): each run on a DDS domain
of its own, on localhost, and one client node in the test process."""

from __future__ import annotations

import os
import random
from collections.abc import Iterator

import pytest

from mira_common.dds_profiles import PROFILES_ENV, PROFILES_FILE

# Before rclpy is imported anywhere: stay on localhost, on a domain of this run's own.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# (env.sh's per-checkout domain is for interactive use; a test run never shares it.)
os.environ["ROS_DOMAIN_ID"] = os.environ.get("MIRA_TEST_DOMAIN_ID", str(random.SystemRandom().randint(101, 160)))
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
# the cell's Fast DDS profiles (mira_common.dds_profiles), as node processes set them, for the tests' own servers
os.environ.setdefault(PROFILES_ENV, str(PROFILES_FILE))

import rclpy
from rclpy.node import Node

from mira_common.node_runner import BackgroundSpinner


@pytest.fixture(scope="session")
def client_node() -> Iterator[Node]:
    """An rclpy node in the test process, spun by a background executor (the 'operator GUI')."""
    rclpy.init()
    node = rclpy.create_node("mira_test_client")
    spinner = BackgroundSpinner.for_node(node, num_threads=4)
    yield node
    spinner.stop()
    node.destroy_node()
    rclpy.shutdown()
