"""The console's server configuration: loopback by default, any other address only with a token."""

from __future__ import annotations

import pytest

from mira_console.web_server import ServerConfig, is_loopback


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost", "::1", "127.0.0.2"])
def test_loopback_needs_no_token(host):
    assert is_loopback(host)
    ServerConfig(host=host).validate()


@pytest.mark.parametrize("host", ["0.0.0.0", "192.168.1.10", "cell-pc", "::"])
def test_any_other_address_needs_a_token(host):
    assert not is_loopback(host)
    with pytest.raises(ValueError, match="token"):
        ServerConfig(host=host).validate()
    ServerConfig(host=host, token="long-random-string").validate()


@pytest.mark.parametrize(
    "field,value", [("port", -1), ("port", 70000), ("state_rate_hz", 0.0), ("state_rate_hz", 100.0)]
)
def test_out_of_range_settings_are_refused_with_their_name(field, value):
    with pytest.raises(ValueError, match=field):
        ServerConfig(**{field: value}).validate()
