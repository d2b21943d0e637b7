"""The one place that builds Zenoh configurations.

Layered: safe defaults → scenario/CLI options → explicit overrides.  Defaults are
loopback only: multicast scouting and gossip off, explicit endpoints on
``tcp/127.0.0.1``, one router and clients (a router with N clients is N links).
A non-loopback endpoint is accepted only when the caller says the user asked for it
(``allow_remote=True``, i.e. an explicit ``--listen``/``--connect`` flag).

For real deployments across machines a user may lay their own Zenoh configuration file
(JSON5, Zenoh's own format: TLS certificates, access control, authentication, ...) on
top of these defaults with :func:`load_user_config`; the endpoints and the mode stay
ours (they come from ``--listen``/``--connect`` and the verb, and are checked).
"""

from __future__ import annotations

import ipaddress
import json
import socket
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import json5
import zenoh

Mode = Literal["router", "client", "peer"]


class EndpointError(ValueError):
    """An endpoint that is malformed, or not on loopback where loopback is required."""


class ZenohConfigError(ValueError):
    """A user's Zenoh configuration file that cannot be read, parsed or accepted by Zenoh.

    The message starts with the file's path and names the key and value at fault.
    """


# Set by diffmas, never by a user's file: the mode is the verb's, the endpoints are
# --listen/--connect (checked by :func:`check_endpoint`), so a file cannot quietly move
# a node onto another interface than the one its command line names.
RESERVED_KEYS = ("mode", "listen/endpoints", "connect/endpoints")

# TLS settings that name files: checked to exist when the file is loaded, so a typo is
# a bad-input error (exit 2) rather than a session that fails to open after start-up.
_TLS_FILE_KEYS = ("root_ca_certificate", "listen_private_key", "listen_certificate",
                  "connect_private_key", "connect_certificate")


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


def _get(d: Mapping[str, Any], dotted: str) -> Any:
    """``d["a"]["b"]`` for ``"a/b"``; None when any part is missing."""
    node: Any = d
    for part in dotted.split("/"):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


def merge_config(base: Mapping[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    """``top`` laid over ``base``: objects merge key by key, anything else in ``top`` replaces."""
    out = dict(base)
    for key, value in top.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge_config(out[key], value)
        else:
            out[key] = value
    return out


def load_user_config(path: str | Path) -> dict[str, Any]:
    """Read a user's Zenoh configuration file (JSON5) to lay over ours; validate it.

    Returns the file's object as a dict (pass it as ``user=`` to :func:`zenoh_config`).
    Raises :class:`ZenohConfigError` naming the file and the key/value at fault when the
    file is missing or not JSON5, sets one of :data:`RESERVED_KEYS`, names a TLS file
    that does not exist, or is rejected by Zenoh's own schema (unknown key, wrong type).
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ZenohConfigError(f"{p}: cannot read the Zenoh configuration: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ZenohConfigError(f"{p}: not UTF-8 text: {exc}") from None
    try:
        data = json5.loads(text)
    except ValueError as exc:
        raise ZenohConfigError(f"{p}: not a JSON5 Zenoh configuration: {exc}") from None
    if not isinstance(data, dict):
        raise ZenohConfigError(f"{p}: expected an object at the top level, got {type(data).__name__}")
    for key in RESERVED_KEYS:
        if _get(data, key) is not None:
            raise ZenohConfigError(
                f"{p}: {key} = {json.dumps(_get(data, key))}: set by diffmas, not by the file "
                "(the verb is the mode; endpoints are --listen/--connect); remove it")
    tls = _get(data, "transport/link/tls") or {}
    for key in _TLS_FILE_KEYS:
        value = tls.get(key) if isinstance(tls, Mapping) else None
        # Relative paths are Zenoh's: from the process's working directory.
        if isinstance(value, str) and not Path(value).is_file():
            raise ZenohConfigError(f"{p}: transport/link/tls/{key} = {value!r}: no such file")
    try:
        zenoh.Config.from_json5(json.dumps(merge_config(zenoh_config_dict("client"), data)))
    except zenoh.ZError as exc:
        raise ZenohConfigError(f"{p}: Zenoh rejects it: {exc}") from None
    return data


BLOCK_WAIT_BEFORE_CLOSE_US = 120_000_000
"""How long a blocked reliable publisher waits for a slow receiver before Zenoh gives up
on the link (µs): 2 minutes, so back-pressure slows a run rather than losing data."""


def zenoh_config_dict(
    mode: Mode,
    *,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    allow_remote: bool = False,
    user: Mapping[str, Any] | None = None,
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
        "transport": {
            # No shared-memory transport: payloads are plain bytes over TCP, and the SHM
            # handshake draws on a finite pool of counters — past ~350 sessions on one
            # router new clients hung in the handshake until their connect timeout.
            "shared_memory": {"enabled": False},
            # A BLOCK message that finds the link's queue full waits at most this long
            # (µs), then Zenoh closes the link and what was queued is lost.  Its default,
            # 5 s, lost messages of a recorder starved of CPU on a heavily loaded machine;
            # a dead peer is still found by the lease (10 s) long before this.
            "link": {"tx": {"queue": {"congestion_control": {"block": {
                "wait_before_close": BLOCK_WAIT_BEFORE_CLOSE_US}}}}},
        },
        # Return from open() only once the router has sent its declarations, so a
        # fresh session already knows the subscribers that exist.
        "open": {"return_conditions": {"declares": True}},
    }
    if mode == "router":
        cfg["timestamping"] = {"enabled": {"router": False}}
        # Hundreds of clients connect at once at start-up: let their handshakes queue
        # (Zenoh's default admits 100 at a time and turns the rest away to retry).
        cfg["transport"]["unicast"] = {"accept_pending": 1024}
    if user:
        cfg = merge_config(cfg, user)
    for dotted, value in (overrides or {}).items():
        node = cfg
        *path, last = dotted.split("/")
        for part in path:
            node = node.setdefault(part, {})
        node[last] = value
    scouting = cfg.get("scouting", {})
    if (mode == "router" and not cfg.get("connect", {}).get("endpoints")
            and not scouting.get("multicast", {}).get("enabled") and not scouting.get("gossip", {}).get("enabled")):
        # open() waits scouting/delay (Zenoh's default 500 ms) for peers to scout; a
        # router that scouts for none and connects to none has none to wait for, and
        # every run's start-up waited for it (the router is ready last).  Judged on the
        # merged configuration, so a user's file that links routers keeps the wait.
        cfg["scouting"].setdefault("delay", 0)
    return cfg


def zenoh_config(
    mode: Mode,
    *,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    allow_remote: bool = False,
    user: Mapping[str, Any] | None = None,
    overrides: dict[str, Any] | None = None,
) -> zenoh.Config:
    """A loopback-safe Zenoh config: scouting off, explicit endpoints only.

    ``user`` is a user's own configuration (:func:`load_user_config`) laid over these
    defaults (then the endpoints given here).  ``overrides`` maps Zenoh config paths
    (``"transport/link/tls/root_ca_certificate"``) to values, for settings such as TLS or access control passed through by users.
    """
    d = zenoh_config_dict(mode, listen=listen, connect=connect, allow_remote=allow_remote, user=user,
                          overrides=overrides)
    return zenoh.Config.from_json5(json.dumps(d))
