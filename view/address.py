"""``[HOST:]PORT`` of a Foxglove server, checked before anything starts.

The host defaults to 127.0.0.1 (loopback): a view is served on another address only
when the user names it.  :func:`check_address` binds the port once and lets it go, so a
port in use, not permitted, or on an address this machine does not have is refused
with exit 2 before a single process is forked (the server itself binds it later, in
the view's own process).
"""

from __future__ import annotations

import errno
import socket
from dataclasses import dataclass

DEFAULT_HOST = "127.0.0.1"


class AddressError(ValueError):
    """A ``--foxglove`` value that cannot be served (the message names it)."""


@dataclass(frozen=True)
class Address:
    host: str
    port: int

    @property
    def url(self) -> str:
        """What to type into Foxglove's "Open connection" (Foxglove WebSocket)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"


def parse_address(text: str, flag: str = "--foxglove") -> Address:
    """``PORT``, ``HOST:PORT`` or ``[IPV6]:PORT``; port 0 means any free port."""
    raw = text.strip()
    host, port_s = DEFAULT_HOST, raw
    if raw.startswith("["):
        end = raw.find("]")
        if end < 0 or raw[end + 1:end + 2] != ":":
            raise AddressError(f"{flag} {text!r}: expected [HOST]:PORT")
        host, port_s = raw[1:end], raw[end + 2:]
    elif ":" in raw:
        host, _, port_s = raw.rpartition(":")
    if not host:
        raise AddressError(f"{flag} {text!r}: empty host")
    try:
        port = int(port_s)
    except ValueError:
        raise AddressError(f"{flag} {text!r}: port {port_s!r} is not a number") from None
    if not 0 <= port <= 65535:
        raise AddressError(f"{flag} {text!r}: port {port} is outside 0..65535")
    return Address(host, port)


def check_address(addr: Address, flag: str = "--foxglove") -> Address:
    """Bind ``addr`` once (as the server will, SO_REUSEADDR) and release it; the address
    with port 0 replaced by the free port found.  AddressError naming the port if not."""
    try:
        infos = socket.getaddrinfo(addr.host, addr.port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise AddressError(f"{flag} {addr.host}:{addr.port}: host {addr.host!r} does not resolve "
                           f"({exc.strerror})") from None
    family, kind, proto, _, sockaddr = infos[0]
    with socket.socket(family, kind, proto) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(sockaddr)
            s.listen(1)
        except OSError as exc:
            why = {errno.EADDRINUSE: "is in use", errno.EACCES: "is not permitted",
                   errno.EADDRNOTAVAIL: f"cannot be bound: {addr.host} is not an address of this machine"}.get(
                       exc.errno or 0, f"cannot be bound ({exc.strerror})")
            raise AddressError(f"{flag} {addr.host}:{addr.port}: port {addr.port} {why}") from None
        port = s.getsockname()[1]
    return Address(addr.host, port)


def served_address(text: str, linger: float = 0.0, linger_flag: str = "--foxglove-linger") -> Address:
    """A verb's ``--foxglove`` value and its linger (s), checked: the address to serve
    on (port 0 → a free one).  AddressError naming the flag and the bad value."""
    if not linger >= 0:
        raise AddressError(f"{linger_flag} {linger}: must be ≥ 0 s")
    return check_address(parse_address(text))
