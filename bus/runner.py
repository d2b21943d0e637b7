"""Runs one node over a real Zenoh session: readiness, the dispatch loop, shutdown.

Readiness protocol (docs/protocol.md, Readiness): a node declares its subscriptions, then its
``alive`` token; once it has seen the ``alive`` token of every peer it must hear
(so its session knows their subscriptions), it declares its ``ready`` token
``ready/<role>/<id>/pid<N>``.  The launcher starts the run when every ``ready``
token is up.  The node loop exits on the launcher's Shutdown message (anything else
on that key is counted as rejected and ignored), on SIGTERM
or SIGINT, or at its wall-clock deadline; every wait is bounded.

What a node offers the runner (timers, handshake, its end) is :class:`diffmas.bus.node.Node`.
"""

from __future__ import annotations

import os
import resource
import signal
import sys
import time
from collections.abc import Callable, Iterable, Sequence

import zenoh

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import Shutdown
from diffmas.bus.node import IDLE_WAKE, Node
from diffmas.bus.zenoh_bus import ZenohBus


def mark(what: str) -> None:
    """With ``DIFFMAS_MARKS`` set (benchmarks: ``bench/bench_scale_phases.py``), write
    ``MARK <what> <pid> <CLOCK_MONOTONIC s> <this process's CPU s> <its minor faults>`` on
    stderr in one write. The monotonic clock is the machine's, so the marks of every
    process of a run line up; a forked child's CPU and fault counts start at its fork."""
    if _MARKS:
        ru = resource.getrusage(resource.RUSAGE_SELF)
        line = f"MARK {what} {os.getpid()} {time.monotonic():.6f} {ru.ru_utime + ru.ru_stime:.6f} {ru.ru_minflt}\n"
        os.write(2, line.encode())


_MARKS = bool(os.environ.get("DIFFMAS_MARKS"))


class Stop(Exception):
    """Raised by the signal handler to leave the loop cleanly."""


def install_stop_handlers() -> None:
    def handler(signum: int, frame: object) -> None:
        raise Stop(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


def serve(
    config: zenoh.Config,
    keys: Keys,
    role: str,
    ident: int | str,
    make_node: Callable[[ZenohBus], Node | None],
    expect_alive: Iterable[str] = (),
    deadline_s: float = 3600.0,
    exit_when_finished: bool = False,
    on_exit: Callable[[], None] | None = None,
) -> int:
    """Open a session, build the node, announce readiness, run until told to stop.

    Returns the process exit status (0 clean, 1 deadline or error).
    """
    return serve_group(config, keys, role, [ident], lambda bus, _ident: make_node(bus), expect_alive,
                       deadline_s, exit_when_finished, on_exit)


def serve_group(
    config: zenoh.Config,
    keys: Keys,
    role: str,
    idents: Sequence[int | str],
    make_node: Callable[[ZenohBus, int | str], Node | None],
    expect_alive: Iterable[str] = (),
    deadline_s: float = 3600.0,
    exit_when_finished: bool = False,
    on_exit: Callable[[], None] | None = None,
) -> int:
    """:func:`serve` for several nodes of one role hosted by this process on one session.

    Each node keeps its own id, keys, ``alive`` and ``ready`` tokens and handshake, as if
    it had a process of its own; they share the session, its threads and the bus lock
    (their handlers run one at a time, as in one process over the in-memory bus).  With
    ``exit_when_finished`` the process ends once every node is finished.  A node refused
    by its peer ends the process with status 1, as a lone node's would.
    """
    if not idents:
        raise ValueError("serve_group: no node to serve")
    host = _Host(keys, role, idents, expect_alive, deadline_s, exit_when_finished)
    try:
        # Opening the session is inside the try: a SIGINT/SIGTERM while it connects is a
        # clean stop too (the recorder's file is finalised by ``on_exit``).
        host.run(host.open(config, make_node))
    except Stop:
        pass
    finally:
        host.close(on_exit)
    return host.status


class _Host:
    """The nodes :func:`serve_group` hosts on one session: its state, and its steps — open,
    the loop's turns (readiness, refusal, dispatch, polls, the end), close."""

    def __init__(self, keys: Keys, role: str, idents: Sequence[int | str], expect_alive: Iterable[str],
                 deadline_s: float, exit_when_finished: bool) -> None:
        self.keys, self.role, self.idents = keys, role, idents
        self.label = str(idents[0]) if len(idents) == 1 else f"{idents[0]}+{len(idents) - 1}"  # the first and how many more
        self.deadline_s, self.exit_when_finished = deadline_s, exit_when_finished
        self.start = time.monotonic()
        self.bus: ZenohBus | None = None
        self.shutdown = False
        self.status = 0
        self.holder: list[Node | None] = []
        """What ``make_node`` returned for each id so far (None: no node)."""
        self.nodes: list[tuple[int | str, Node]] = []
        self.waiting = set(expect_alive)
        """The peers' ``alive`` tokens not seen yet."""
        self.unready: dict[int | str, Node | None] = {}
        """The ids whose ``ready`` token is not declared yet."""
        self.announced = False
        self.interval = IDLE_WAKE

    def open(self, config: zenoh.Config, make_node: Callable[[ZenohBus, int | str], Node | None]) -> ZenohBus:
        """The session, the nodes, their ``alive`` tokens."""
        # Handlers run on Zenoh's threads; this thread only runs timers and watches for
        # the end, so it need not be woken by every message.
        role, keys = self.role, self.keys
        mark(f"{role}.serve")
        self.bus = bus = ZenohBus(zenoh.open(config), wake_on_message=False)
        mark(f"{role}.open")
        bus.subscribe(keys.shutdown, self._on_shutdown)
        with bus.locked():  # handlers may fire as soon as a node subscribes
            for ident in self.idents:
                self.holder.append(make_node(bus, ident))
        mark(f"{role}.node")
        self.nodes = [(ident, node) for ident, node in zip(self.idents, self.holder, strict=True) if node is not None]
        # The shortest wait any node asks for, so that none of its timers run late.
        self.interval = min((node.poll_interval for _, node in self.nodes), default=IDLE_WAKE)
        if self.waiting:
            # One peer (an agent waits for the plant): watch its token alone, so N agents
            # do not each hear every other agent's token (N² callbacks at start-up).
            bus.watch_tokens(next(iter(self.waiting)) if len(self.waiting) == 1 else keys.all_alive, self._on_alive)
        for ident in self.idents:
            bus.declare_token(keys.alive(role, ident))
        self.unready = dict(zip(self.idents, self.holder, strict=True))
        return bus

    def _on_shutdown(self, key: str, payload: bytes) -> None:
        try:
            codec.decode(Shutdown, payload)
        except codec.MessageError:  # only the launcher's Shutdown ends the node
            for node in self.holder:  # each hosted node heard it, as it would in a process of its own
                if node is not None:
                    node.reject(key)
            return
        self.shutdown = True
        if self.bus is not None:
            self.bus.wake()

    def _on_alive(self, key: str, alive: bool) -> None:
        if alive and key in self.waiting:
            self.waiting.discard(key)
            if not self.waiting and self.bus is not None:
                self.bus.wake()  # declare ``ready`` now, not at the next timeout

    def run(self, bus: ZenohBus) -> None:
        """The loop, until Shutdown or :meth:`_turn` says the process ends."""
        while not self.shutdown:
            if self._turn(bus):
                return

    def _turn(self, bus: ZenohBus) -> bool:
        """One turn of the loop; True: the process ends (``status`` says how)."""
        if time.monotonic() - self.start > self.deadline_s:
            return self._fail(self.label, f"deadline of {self.deadline_s:.0f} s passed; exiting")
        if self.unready and not self.waiting:
            self._declare_ready(bus)
        refused = [(ident, why) for ident, node in self.nodes if (why := node.refused)]
        if refused:
            return self._fail(refused[0][0], f"not taking part: {refused[0][1]}")
        bus.dispatch(timeout=self.interval)
        if bus.error is not None:
            return self._fail(self.label, str(bus.error))
        if self.nodes:
            with bus.locked():
                now = time.monotonic()
                for _, node in self.nodes:
                    node.poll(now)
        return self.exit_when_finished and bool(self.nodes) and all(node.finished for _, node in self.nodes)

    def _declare_ready(self, bus: ZenohBus) -> None:
        """Every peer is seen: announce the nodes (once), then the ``ready`` token of each
        that is welcomed."""
        with bus.locked():
            if not self.announced:
                for _, node in self.nodes:
                    node.announce()
                self.announced = True
            for ident, maybe in list(self.unready.items()):
                if maybe is None or maybe.welcomed:
                    del self.unready[ident]
                    if not self.unready:  # marked first: the launcher may act on the token at once
                        mark(f"{self.role}.ready")
                    bus.declare_token(self.keys.ready(self.role, ident, os.getpid()))

    def _fail(self, who: int | str, why: str) -> bool:
        print(f"diffmas {self.role} {who}: {why}", file=sys.stderr)
        self.status = 1
        return True

    def close(self, on_exit: Callable[[], None] | None) -> None:
        """The end, however it came: ``on_exit``, then the session closed."""
        role = self.role
        mark(f"{role}.end")
        if os.environ.get("DIFFMAS_RUSAGE"):  # per-process CPU figures for benchmarks
            ru = resource.getrusage(resource.RUSAGE_SELF)
            print(f"RUSAGE {role} {','.join(map(str, self.idents))} user={ru.ru_utime:.3f} sys={ru.ru_stime:.3f} "
                  f"maxrss_kb={ru.ru_maxrss} vcsw={ru.ru_nvcsw}", file=sys.stderr)
        try:
            if on_exit is not None:
                on_exit()
            mark(f"{role}.close")
            if self.bus is not None:
                self.bus.close()
            mark(f"{role}.closed")
        except Stop:  # a second signal while closing: leave now (the OS ends the session)
            self.status = self.status or 1
