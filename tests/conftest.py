"""Graph-in-the-loop fixtures: node processes on the run's private DDS domain (the root conftest)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from graph_client import start_graph

from mira_bringup.executables import config_file
from mira_bringup.processes import NodeSpec, ProcessGroup


def bridge_spec(**parameters: object) -> NodeSpec:
    return NodeSpec(
        "mira_sim_bridge", "sim_bridge", "sim_bridge", parameter_files=[config_file("cell.yaml")], parameters=parameters
    )


@pytest.fixture(scope="module")
def sim_bridge(request) -> Iterator[ProcessGroup]:
    """The pybullet bridge as its own process; parameters from the module's BRIDGE_PARAMETERS."""
    parameters = getattr(request.module, "BRIDGE_PARAMETERS", {})
    group = start_graph([bridge_spec(**parameters)])
    yield group
    group.stop()
