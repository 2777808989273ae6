"""Blocking service calls with a deadline, for code running outside the executor's threads."""

from __future__ import annotations

import threading
import time
import weakref

from rclpy.client import Client
from rclpy.node import Node

# A fresh client can see its server before the server sees the client's response reader
# (Fast DDS): the first answer is then lost. Clients are kept per node and given a moment.
DISCOVERY_SETTLE_S = 0.5
_clients: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_clients_lock = threading.Lock()
# The same race when a server restarts while a client lives: the client sees the new server as
# ready at once. Clients made by create_client remember their node, so call_service can look at
# the servers' request readers (GIDs) and give a new server the same moment.
_client_nodes: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # Client -> weakref to its Node
_seen_servers: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # Client -> frozenset of GIDs
_servers_lock = threading.Lock()  # for these two (service_client creates under _clients_lock)


def create_client(node: Node, srv_type: type, name: str, **kwargs) -> Client:
    """``node.create_client``, remembered with its node: call_service then notices a restarted server."""
    client = node.create_client(srv_type, name, **kwargs)
    with _servers_lock:
        _client_nodes[client] = weakref.ref(node)
    return client


def server_instances(node: Node, service_name: str) -> frozenset[bytes]:
    """GIDs of the request readers of the servers of ``service_name`` (fully qualified) as ``node``
    sees them; a restarted server has new ones. Empty where the middleware names its request topic
    otherwise than rmw_fastrtps and rmw_cyclonedds (``rq/<service>Request``)."""
    try:
        infos = node.get_subscriptions_info_by_topic(f"rq{service_name}Request", no_mangle=True)
    except Exception:  # a node being destroyed, or a middleware without that topic
        return frozenset()
    return frozenset(bytes(info.endpoint_gid) for info in infos)


def _servers_changed(client: Client) -> bool:
    """Whether the client's servers are not those it saw at its last call (False the first time)."""
    with _servers_lock:
        ref = _client_nodes.get(client)
    node = ref() if ref is not None else None
    if node is None:
        return False
    servers = server_instances(node, client.srv_name)
    with _servers_lock:
        seen = _seen_servers.get(client)
        _seen_servers[client] = servers
    return seen is not None and bool(servers) and servers != seen


def service_client(node: Node, srv_type: type, name: str, wait_for_service_s: float = 15.0) -> Client:
    """The node's client for this service, made (and its server awaited) on first use."""
    with _clients_lock:
        per_node = _clients.setdefault(node, {})
        client = per_node.get((srv_type, name))
        fresh = client is None
        if fresh:
            client = per_node[(srv_type, name)] = create_client(node, srv_type, name)
    if fresh:
        if not client.wait_for_service(timeout_sec=wait_for_service_s):
            with _clients_lock:
                per_node.pop((srv_type, name), None)
            node.destroy_client(client)
            raise ServiceUnavailable(f"{name} is not available")
        time.sleep(DISCOVERY_SETTLE_S)
    return client


def forget_service_clients() -> None:
    """Destroy every cached client. Call it when servers were restarted: a cached client can
    see a new server as ready before that server has matched the client's response reader.
    call_service notices that by the servers' GIDs where the middleware shows them (Fast DDS,
    Cyclone DDS); elsewhere the settle would be skipped and the first answer lost."""
    with _clients_lock:
        cached = [(node, list(per_node.values())) for node, per_node in _clients.items()]
        _clients.clear()
    for node, clients in cached:
        for client in clients:
            node.destroy_client(client)


class ServiceError(RuntimeError):
    """The service is missing or did not answer in time; the message says which."""


class ServiceUnavailable(ServiceError):
    """No server of the service is on the graph (never started, stopped or died)."""


def call_service(client: Client, request: object, timeout_s: float = 5.0, wait_for_service_s: float | None = None):
    """Call and wait for the response; the node must be spun by another thread."""
    just_discovered = not client.service_is_ready()
    if not client.wait_for_service(timeout_sec=timeout_s if wait_for_service_s is None else wait_for_service_s):
        raise ServiceUnavailable(f"{client.srv_name} is not available")
    # (evaluated even when just discovered: it records the servers for the next call)
    if _servers_changed(client) or just_discovered:
        time.sleep(DISCOVERY_SETTLE_S)  # let the server discover our response reader too
    future = client.call_async(request)
    deadline = time.monotonic() + timeout_s
    while not future.done():
        if time.monotonic() > deadline:
            future.cancel()
            raise ServiceError(f"{client.srv_name} did not answer within {timeout_s:.1f} s")
        if not client.context.ok():  # shut down under us: no answer can arrive any more
            future.cancel()
            raise ServiceError(f"{client.srv_name}: the node is shutting down")
        time.sleep(0.002)
    if future.exception() is not None:
        raise ServiceError(f"{client.srv_name} failed: {future.exception()}")
    return future.result()
