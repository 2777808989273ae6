"""Blocking service calls with a deadline, for code running outside the executor's threads."""

from __future__ import annotations

import time

from rclpy.client import Client


class ServiceError(RuntimeError):
    """The service is missing or did not answer in time; the message says which."""


def call_service(client: Client, request: object, timeout_s: float = 5.0, wait_for_service_s: float | None = None):
    """Call and wait for the response; the node must be spun by another thread."""
    if not client.wait_for_service(timeout_sec=timeout_s if wait_for_service_s is None else wait_for_service_s):
        raise ServiceError(f"{client.srv_name} is not available")
    future = client.call_async(request)
    deadline = time.monotonic() + timeout_s
    while not future.done():
        if time.monotonic() > deadline:
            future.cancel()
            raise ServiceError(f"{client.srv_name} did not answer within {timeout_s:.1f} s")
        time.sleep(0.002)
    if future.exception() is not None:
        raise ServiceError(f"{client.srv_name} failed: {future.exception()}")
    return future.result()
