"""bus.zconfig: safe defaults, endpoint validation, configs Zenoh accepts (no sessions opened)."""

from __future__ import annotations

import ipaddress
import json

import pytest
import zenoh

from diffmas.bus.zconfig import (
    EndpointError,
    check_endpoint,
    free_port,
    loopback_endpoint,
    zenoh_config,
    zenoh_config_dict,
)

MODES = ("router", "client", "peer")


@pytest.mark.parametrize("mode", MODES)
def test_defaults_are_closed(mode):
    d = zenoh_config_dict(mode)
    assert d["mode"] == mode
    assert d["scouting"]["multicast"]["enabled"] is False
    assert d["scouting"]["gossip"]["enabled"] is False
    assert d["listen"]["endpoints"] == []
    assert d["connect"]["endpoints"] == []


@pytest.mark.parametrize("mode", MODES)
def test_endpoints_are_exactly_those_given(mode):
    listen = ["tcp/127.0.0.1:7447", "tcp/[::1]:7448"]
    connect = ["tcp/localhost:7449"]
    d = zenoh_config_dict(mode, listen=listen, connect=connect)
    assert d["listen"]["endpoints"] == listen
    assert d["connect"]["endpoints"] == connect
    assert d["listen"]["endpoints"] is not listen  # a copy, not the caller's list


@pytest.mark.parametrize(
    "ep",
    ["tcp/127.0.0.1:7447", "tcp/127.1.2.3:1", "udp/127.0.0.1:0", "tcp/[::1]:65535", "tcp/localhost:7447",
     "quic/127.0.0.1:7447", "tcp/127.0.0.1:7447#iface=lo", "unixsock-stream/tmp/diffmas.sock"],
)
def test_loopback_endpoints_accepted(ep):
    assert check_endpoint(ep) == ep
    assert check_endpoint(ep, allow_remote=True) == ep


@pytest.mark.parametrize(
    "ep",
    # Addresses that must be refused (never contacted): the unspecified ones are built
    # from their integer value so no listen-everywhere literal sits in the tree.
    [f"tcp/{ipaddress.IPv4Address(0)}:7447", "tcp/192.168.1.10:7447", "tcp/10.0.0.1:1",
     f"tcp/[{ipaddress.IPv6Address(0)}]:7447", "tcp/[2001:db8::1]:7447",
     "tcp/example.com:7447", "tcp/localhost.example.com:7447", "tcp/127.0.0.1.example.com:7447"],
)
def test_remote_endpoints_need_allow_remote(ep):
    with pytest.raises(EndpointError):
        check_endpoint(ep)
    with pytest.raises(EndpointError):
        zenoh_config_dict("client", connect=[ep])
    with pytest.raises(EndpointError):
        zenoh_config_dict("router", listen=[ep])
    assert check_endpoint(ep, allow_remote=True) == ep
    d = zenoh_config_dict("router", listen=[ep], allow_remote=True)
    assert d["listen"]["endpoints"] == [ep]


@pytest.mark.parametrize(
    "ep",
    ["", "tcp", "tcp/", "127.0.0.1:7447", "tcp/127.0.0.1", "tcp/127.0.0.1:", "tcp/127.0.0.1:abc",
     "tcp/127.0.0.1:70000", "tcp/127.0.0.1:-1", "foo/127.0.0.1:7447", "TCP/127.0.0.1:7447", "unixsock-stream/"],
)
def test_malformed_endpoints_rejected(ep):
    for allow in (False, True):
        with pytest.raises(EndpointError):
            check_endpoint(ep, allow_remote=allow)
    with pytest.raises(EndpointError):
        zenoh_config_dict("peer", listen=[ep], allow_remote=True)


def test_endpoint_error_is_value_error():
    assert issubclass(EndpointError, ValueError)


@pytest.mark.parametrize("mode", MODES)
def test_zenoh_accepts_the_built_dict(mode):
    port = free_port()
    d = zenoh_config_dict(mode, listen=[loopback_endpoint(port)] if mode != "client" else [],
                          connect=[loopback_endpoint(port + 1)] if mode != "router" else [])
    cfg = zenoh.Config.from_json5(json.dumps(d))
    assert isinstance(cfg, zenoh.Config)
    # The settings survive the parse.
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    assert json.loads(cfg.get_json("listen/endpoints")) == d["listen"]["endpoints"]
    assert json.loads(cfg.get_json("connect/endpoints")) == d["connect"]["endpoints"]
    # A slow receiver back-pressures BLOCK publishers for minutes, not Zenoh's 5 s, before a link closes.
    assert json.loads(cfg.get_json("transport/link/tx/queue/congestion_control/block/wait_before_close")) >= 60_000_000
    assert isinstance(zenoh_config(mode, listen=d["listen"]["endpoints"], connect=d["connect"]["endpoints"]),
                      zenoh.Config)


def test_overrides_are_applied_by_path():
    d = zenoh_config_dict("client", overrides={"scouting/multicast/enabled": True, "a/b/c": 5})
    assert d["scouting"]["multicast"]["enabled"] is True
    assert d["scouting"]["gossip"]["enabled"] is False  # siblings untouched
    assert d["a"]["b"]["c"] == 5
    cfg = zenoh_config("client", overrides={"transport/shared_memory/enabled": True})
    assert json.loads(cfg.get_json("transport/shared_memory/enabled")) is True  # the default is off


@pytest.mark.parametrize("mode", ["router", "client", "peer"])
def test_defaults_hold_hundreds_of_sessions(mode):
    """Shared memory off: its handshake counters ran out past ~350 clients of one router
    (the rest hung until their connect timeout); a router admits 1024 pending handshakes."""
    cfg = zenoh_config(mode, listen=["tcp/127.0.0.1:7447"] if mode == "router" else [])
    assert json.loads(cfg.get_json("transport/shared_memory/enabled")) is False
    if mode == "router":
        assert json.loads(cfg.get_json("transport/unicast/accept_pending")) >= 1024


def test_loopback_helpers():
    p = free_port()
    assert 0 < p < 65536
    assert loopback_endpoint(1234) == "tcp/127.0.0.1:1234"
    assert check_endpoint(loopback_endpoint()) .startswith("tcp/127.0.0.1:")


def test_a_lone_router_does_not_wait_to_scout():
    """open() in router mode waits scouting/delay (Zenoh's default 500 ms) for peers it
    could never find with scouting off: every run's start-up waited for its router."""
    lone = zenoh_config("router", listen=["tcp/127.0.0.1:7447"])
    assert json.loads(lone.get_json("scouting/delay")) == 0
    linked = zenoh_config_dict("router", listen=["tcp/127.0.0.1:7447"], connect=["tcp/127.0.0.1:7448"])
    assert "delay" not in linked["scouting"]  # a router joining others keeps Zenoh's wait for them
    by_file = zenoh_config_dict("router", listen=["tcp/127.0.0.1:7447"],
                                user={"connect": {"endpoints": ["tcp/127.0.0.1:7448"]}})
    assert "delay" not in by_file["scouting"]  # also when the user's own file links it
    own = zenoh_config_dict("router", listen=["tcp/127.0.0.1:7447"], user={"scouting": {"delay": 200}})
    assert own["scouting"]["delay"] == 200
