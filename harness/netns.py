"""Private networks of Linux network namespaces, for the multi-host test and bench.

:class:`Lan` makes one network namespace per role, as if each were its own machine on
one switch: the first role's namespace (the hub) holds a bridge, and every other
namespace is joined to it by a veth pair.  Each namespace gets one address on a private
/24 (the hub ``.1``, the others ``.2``, ``.3``, ...) that exists only inside these
namespaces; nothing is created in the caller's namespace (each veth pair is made inside
the hub with its peer moved straight into its namespace), so the host's network is
never touched.  Names carry the pid and a random suffix, so two runs never clash.

``lan.exec_argv(role, argv)`` runs a command inside a role's namespace
(``ip netns exec NS ...`` execs in place: the pid of the Popen is the command's own).
:meth:`Lan.close` ends whatever still runs inside the namespaces (their pids, from
``ip netns pids``, all started by the caller) and deletes the namespaces.

Needs root (or CAP_SYS_ADMIN + CAP_NET_ADMIN) and the ``ip`` tool; :func:`unavailable`
says why not, for a clear skip.
"""

from __future__ import annotations

import functools
import ipaddress
import os
import secrets
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager

IP_TIMEOUT_S = 10.0
"""Bound on each ``ip`` command (s)."""


class NetnsError(RuntimeError):
    """An ``ip`` command that failed while building or removing a namespace network."""


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=IP_TIMEOUT_S)
    if check and proc.returncode != 0:
        raise NetnsError(f"ip {' '.join(args)}: exit {proc.returncode}: {proc.stderr.strip()}")
    return proc


def unavailable() -> str | None:
    """Why network namespaces cannot be made here (None when they can): tries one."""
    if not sys.platform.startswith("linux"):
        return f"network namespaces are Linux only (this is {sys.platform})"
    if shutil.which("ip") is None:
        return "the `ip` tool (iproute2) is not installed"
    probe = f"dmprobe{os.getpid()}{secrets.token_hex(3)}"
    made = _ip("netns", "add", probe, check=False)
    if made.returncode != 0:
        return f"`ip netns add` is not permitted here: {made.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return None


class Lan:
    """One namespace per role on a private bridged /24; see the module docstring.

    ``roles``: names of the hosts, the first is the hub (it holds the bridge).
    ``subnet``: the private IPv4 /24 to number them on.
    """

    def __init__(self, roles: Sequence[str], subnet: str = "10.77.0.0/24", prefix: str = "dm") -> None:
        if len(set(roles)) != len(roles) or len(roles) < 2:
            raise ValueError(f"roles {list(roles)!r}: need two or more distinct names")
        net = ipaddress.ip_network(subnet)
        if not net.is_private or net.prefixlen != 24:
            raise ValueError(f"subnet {subnet!r}: need a private /24")
        tag = f"{prefix}{os.getpid()}{secrets.token_hex(2)}"
        self.names = {role: f"{tag}-{role}" for role in roles}
        self.addresses = {role: str(net.network_address + 1 + k) for k, role in enumerate(roles)}
        self.hub = roles[0]
        self._made: list[str] = []
        try:
            self._build(list(roles), net.prefixlen)
        except BaseException:
            self.close()
            raise

    def _build(self, roles: list[str], plen: int) -> None:
        for role in roles:
            _ip("netns", "add", self.names[role])
            self._made.append(self.names[role])
            _ip("-n", self.names[role], "link", "set", "lo", "up")
        hub = self.names[self.hub]
        _ip("-n", hub, "link", "add", "br0", "type", "bridge")
        _ip("-n", hub, "addr", "add", f"{self.addresses[self.hub]}/{plen}", "dev", "br0")
        _ip("-n", hub, "link", "set", "br0", "up")
        for k, role in enumerate(roles[1:], start=1):
            ns = self.names[role]
            _ip("-n", hub, "link", "add", f"v{k}", "type", "veth", "peer", "name", "eth0", "netns", ns)
            _ip("-n", hub, "link", "set", f"v{k}", "master", "br0")
            _ip("-n", hub, "link", "set", f"v{k}", "up")
            _ip("-n", ns, "addr", "add", f"{self.addresses[role]}/{plen}", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")

    def endpoint(self, role: str, port: int = 7447, proto: str = "tcp") -> str:
        """The Zenoh endpoint of ``role``'s address, e.g. ``tcp/10.77.0.1:7447``."""
        return f"{proto}/{self.addresses[role]}:{port}"

    def exec_argv(self, role: str, argv: Sequence[str]) -> list[str]:
        """``argv`` run inside ``role``'s namespace (same pid: ``ip netns exec`` execs)."""
        return ["ip", "netns", "exec", self.names[role], *argv]

    def where(self, role: str) -> Callable[[list[str]], list[str]]:
        """A wrapper that runs an argv inside ``role``'s namespace (for nodeprocs)."""
        return functools.partial(self.exec_argv, role)

    def pids(self) -> list[int]:
        """Pids of the processes still running in any of these namespaces."""
        out: list[int] = []
        for ns in self._made:
            proc = _ip("netns", "pids", ns, check=False)
            out += [int(p) for p in proc.stdout.split() if p.isdigit()]
        return out

    def close(self, grace_s: float = 3.0) -> None:
        """End what still runs inside (SIGTERM, then SIGKILL after ``grace_s``); delete the namespaces."""
        for sig in (signal.SIGTERM, signal.SIGKILL):
            left = self.pids()
            for pid in left:
                try:
                    os.kill(pid, sig)
                except ProcessLookupError:
                    pass
            end = time.monotonic() + grace_s
            while left and time.monotonic() < end:
                time.sleep(0.05)
                left = self.pids()
            if not left:
                break
        errors = []
        for ns in reversed(self._made):
            proc = _ip("netns", "del", ns, check=False)
            if proc.returncode != 0:
                errors.append(f"{ns}: {proc.stderr.strip()}")
        self._made.clear()
        if errors:
            raise NetnsError("could not delete namespaces: " + "; ".join(errors))

    def __enter__(self) -> Lan:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def existing() -> list[str]:
    """Names of the network namespaces on this machine (for checks that none is left)."""
    return [line.split()[0] for line in _ip("netns", "list").stdout.splitlines() if line.strip()]


@contextmanager
def lan_for_test(roles: Sequence[str], subnet: str = "10.77.0.0/24") -> Iterator[Lan]:
    """A :class:`Lan` for one test: skipped (with the reason) where namespaces cannot be made,
    closed afterwards, and checked to leave no namespace behind."""
    import pytest

    reason = unavailable()
    if reason is not None:
        pytest.skip(reason)
    lan = Lan(roles, subnet=subnet)
    names = set(lan.names.values())
    try:
        yield lan
    finally:
        lan.close()
    assert not names & set(existing()), "a namespace was left behind"
