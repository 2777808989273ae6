"""The cached service clients: kept per node, dropped when servers are restarted."""

from __future__ import annotations

from std_srvs.srv import Trigger

from mira_common.service_call import call_service, forget_service_clients, service_client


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
