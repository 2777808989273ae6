"""What a running sim bridge builds its scenes with, read from its parameters (for records)."""

from __future__ import annotations

from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters
from rclpy.client import Client
from rclpy.node import Node

from mira_common.service_call import ServiceError, call_service, create_client

SIM_BRIDGE_NODE = "sim_bridge"
SLOT_CLEARANCE_PARAMETER = "block_insertion.slot_clearance_m"


def sim_bridge_parameters_client(node: Node) -> Client:
    return create_client(node, GetParameters, f"/{SIM_BRIDGE_NODE}/get_parameters")


def slot_clearance_mm(client: Client, timeout_s: float = 10.0) -> float:
    """block-insertion's slot clearance per side in the running bridge, mm: scores and
    demonstrations from different slots must not be mixed."""
    response = call_service(client, GetParameters.Request(names=[SLOT_CLEARANCE_PARAMETER]), timeout_s, 30.0)
    value = response.values[0]
    if value.type != ParameterType.PARAMETER_DOUBLE:
        raise ServiceError(f"{SIM_BRIDGE_NODE} has no double parameter {SLOT_CLEARANCE_PARAMETER}")
    return round(value.double_value * 1e3, 3)
