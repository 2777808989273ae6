"""The cached service clients: kept per node, dropped when servers are restarted; a live client
notices a restarted server."""

from __future__ import annotations

import time

from std_srvs.srv import Trigger

from mira_common import service_call
from mira_common.service_call import call_service, create_client, forget_service_clients, service_client
from mira_common.testing import spun_node


def test_forgotten_clients_are_made_afresh_and_still_answer(client_node):
    def answer(_request, response):
        response.success, response.message = True, "served"
        return response

    service = client_node.create_service(Trigger, "/mira_test/trigger", answer)
    try:
        first = service_client(client_node, Trigger, "/mira_test/trigger")
        assert service_client(client_node, Trigger, "/mira_test/trigger") is first  # cached
        forget_service_clients()
        second = service_client(client_node, Trigger, "/mira_test/trigger")
        assert second is not first
        assert first not in list(client_node.clients)  # the old one is destroyed
        response = call_service(second, Trigger.Request(), 10.0)
        assert response.success and response.message == "served"
    finally:
        forget_service_clients()
        client_node.destroy_service(service)


def _serve(node, reply: str):
    def answer(_request, response):
        response.success, response.message = True, reply
        return response

    return node.create_service(Trigger, "/mira_test/restarted", answer)


def test_a_restarted_server_gets_the_discovery_settle_again(client_node, monkeypatch):
    """A live client whose server restarted sees it ready at once; call_service notices the new
    server (its request reader's GID) and waits the settle, as for a fresh client."""
    client = create_client(client_node, Trigger, "/mira_test/restarted")
    settles: list[float] = []
    real_sleep = time.sleep

    def sleep(seconds: float) -> None:
        if seconds == service_call.DISCOVERY_SETTLE_S:
            settles.append(seconds)
        real_sleep(seconds)

    monkeypatch.setattr(service_call.time, "sleep", sleep)
    try:
        with spun_node("mira_test_server_a") as (server, _):
            _serve(server, "first server")
            assert call_service(client, Trigger.Request(), 10.0, 10.0).message == "first server"
            first = service_call.server_instances(client_node, client.srv_name)
            assert len(first) == 1
            assert call_service(client, Trigger.Request(), 10.0).message == "first server"
        settles_before_restart = len(settles)  # a just-discovered server: one settle
        with spun_node("mira_test_server_b") as (server, _):
            _serve(server, "second server")
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline:  # the client sees the new server, and only it
                now = service_call.server_instances(client_node, client.srv_name)
                if now and not (now & first) and client.service_is_ready():
                    break
                real_sleep(0.05)
            assert client.service_is_ready()
            assert call_service(client, Trigger.Request(), 10.0).message == "second server"
            assert len(settles) == settles_before_restart + 1  # the restart was noticed
            assert call_service(client, Trigger.Request(), 10.0).message == "second server"
            assert len(settles) == settles_before_restart + 1  # and only once
    finally:
        client_node.destroy_client(client)
