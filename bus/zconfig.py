"""The one place that builds Zenoh configurations.

Layered: safe defaults → scenario/CLI options → explicit overrides.  Defaults are
loopback only: multicast scouting and gossip off, explicit endpoints on
``tcp/127.0.0.1``, one router and clients (a router with N clients is N links).
A non-loopback endpoint is accepted only when the caller says the user asked for it
(``allow_remote=True``, i.e. an explicit ``--listen``/``--connect`` flag).
"""

from __future__ import annotations

import ipaddress
import json
import socket
from typing import Any, Literal, Sequence

import zenoh

Mode = Literal["router", "client", "peer"]


class EndpointError(ValueError):
    """An endpoint that is malformed, or not on loopback where loopback is required."""


def free_port() -> int:
    """A currently free TCP port on 127.0.0.1 (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def loopback_endpoint(port: int | None = None) -> str:
    return f"tcp/127.0.0.1:{port if port is not None else free_port()}"


def check_endpoint(endpoint: str, *, allow_remote: bool = False) -> str:
    """Validate ``proto/host:port`` (or ``unixsock-stream/PATH``); return it.

    Unless ``allow_remote``, the host must be a loopback address.
    """
    proto, sep, rest = endpoint.partition("/")
    if not sep or not rest:
        raise EndpointError(f"endpoint {endpoint!r}: expected PROTO/HOST:PORT, e.g. tcp/127.0.0.1:7447")
    if proto == "unixsock-stream":
        return endpoint
    if proto not in ("tcp", "udp", "tls", "quic", "ws"):
        raise EndpointError(f"endpoint {endpoint!r}: unknown protocol {proto!r}")
    host, sep, port = rest.split("#", 1)[0].rpartition(":")
    if not sep or not (port.isascii() and port.isdigit()) or not 0 <= int(port) <= 65535:
        raise EndpointError(f"endpoint {endpoint!r}: expected a port number after ':'")
    host = host.strip("[]")
    if not allow_remote:
        try:
            loop = ipaddress.ip_address(host).is_loopback
        except ValueError:
            loop = host == "localhost"
        if not loop:
            raise EndpointError(
                f"endpoint {endpoint!r}: only loopback addresses are allowed by default; "
                "pass it explicitly with --listen/--connect to use another interface"
            )
    return endpoint


def zenoh_config_dict(
    mode: Mode,
    *,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    allow_remote: bool = False,
    overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The configuration as a plain dict (see :func:`zenoh_config`)."""
    for ep in (*listen, *connect):
        check_endpoint(ep, allow_remote=allow_remote)
    cfg: dict[str, Any] = {
        "mode": mode,
        "listen": {"endpoints": list(listen)},
        "connect": {
            "endpoints": list(connect),
            # Children may start a few ms before their router listens: retry fast
            # rather than after Zenoh's default 1 s.
            "timeout_ms": 20000,
            "exit_on_failure": True,
            "retry": {"period_init_ms": 5, "period_max_ms": 100, "period_increase_factor": 1.5},
        },
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        # Return from open() only once the router has sent its declarations, so a
        # fresh session already knows the subscribers that exist.
        "open": {"return_conditions": {"declares": True}},
    }
    if mode == "router":
        cfg["timestamping"] = {"enabled": {"router": False}}
    for dotted, value in (overrides or {}).items():
        node = cfg
        *path, last = dotted.split("/")
        for part in path:
            node = node.setdefault(part, {})
        node[last] = value
    return cfg


def zenoh_config(
    mode: Mode,
    *,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    allow_remote: bool = False,
    overrides: dict[str, Any] | None = None,
) -> zenoh.Config:
    """A loopback-safe Zenoh config: scouting off, explicit endpoints only.

    ``overrides`` maps Zenoh config paths (``"transport/link/tls/root_ca_certificate"``)
    to values, for settings such as TLS or access control passed through by users.
    """
    d = zenoh_config_dict(mode, listen=listen, connect=connect, allow_remote=allow_remote, overrides=overrides)
    return zenoh.Config.from_json5(json.dumps(d))
