"""Runs one node over a real Zenoh session: readiness, the dispatch loop, shutdown.

Readiness protocol (docs/protocol.md, Readiness): a node declares its subscriptions, then its
``alive`` token; once it has seen the ``alive`` token of every peer it must hear
(so its session knows their subscriptions), it declares its ``ready`` token
``ready/<role>/<id>/pid<N>``.  The launcher starts the run when every ``ready``
token is up.  The node loop exits on the launcher's Shutdown message (anything else
on that key is counted as rejected and ignored), on SIGTERM
or SIGINT, or at its wall-clock deadline; every wait is bounded.
"""

from __future__ import annotations

import os
import resource
import signal
import sys
import time
from collections.abc import Callable, Iterable
from typing import Protocol

import zenoh

from . import codec
from .keys import Keys
from .messages import Shutdown
from .zenoh_bus import ZenohBus

IDLE_WAKE = 0.5
"""Seconds between wake-ups of the main thread of a node without timers (an agent, the
router): it only watches for the end — Shutdown and readiness wake it at once, and with
hundreds of agents on one machine a short wake-up period would cost CPU for nothing."""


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


class Node(Protocol):
    """A node: handlers on the bus; ``finished`` once its part of the run is over.

    A node that needs timers also has ``poll(now)``, called with the wall time (s).
    A node with a handshake also has ``announce()`` (called once its peers are seen),
    ``welcomed`` (its ``ready`` token waits for it) and ``refused`` (why, or None).
    """

    @property
    def finished(self) -> bool: ...  # an attribute or a read-only property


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
    start = time.monotonic()
    bus: ZenohBus | None = None
    shutdown = False
    holder: list[Node | None] = []

    def on_shutdown(key: str, payload: bytes) -> None:
        nonlocal shutdown
        try:
            codec.decode(Shutdown, payload)
        except codec.MessageError:  # only the launcher's Shutdown ends the node
            rejects = getattr(holder[0], "rejects", None) if holder else None
            if rejects is not None:
                rejects.count(key)
            return
        shutdown = True
        if bus is not None:
            bus.wake()

    status = 0
    try:
        # Opening the session is inside the try: a SIGINT/SIGTERM while it connects is a
        # clean stop too (the recorder's file is finalised by ``on_exit``).
        # Handlers run on Zenoh's threads; this thread only runs timers and watches for
        # the end, so it need not be woken by every message.
        mark(f"{role}.serve")
        bus = ZenohBus(zenoh.open(config), wake_on_message=False)
        mark(f"{role}.open")
        bus.subscribe(keys.shutdown, on_shutdown)
        with bus.locked():  # handlers may fire as soon as the node subscribes
            node = make_node(bus)
            holder.append(node)
        mark(f"{role}.node")
        poll = getattr(node, "poll", None)
        waiting = set(expect_alive)

        def on_alive(key: str, alive: bool) -> None:
            if alive and key in waiting:
                waiting.discard(key)
                if not waiting:
                    bus.wake()  # declare ``ready`` now, not at the next timeout

        if waiting:
            # One peer (an agent waits for the plant): watch its token alone, so N agents
            # do not each hear every other agent's token (N² callbacks at start-up).
            bus.watch_tokens(next(iter(waiting)) if len(waiting) == 1 else keys.all_alive, on_alive)
        bus.declare_token(keys.alive(role, ident))
        ready = announced = False
        while not shutdown:
            now = time.monotonic()
            if now - start > deadline_s:
                print(f"diffmas {role} {ident}: deadline of {deadline_s:.0f} s passed; exiting", file=sys.stderr)
                status = 1
                break
            if not ready and not waiting:
                with bus.locked():
                    if not announced and node is not None and hasattr(node, "announce"):
                        node.announce()
                    announced = True
                    if getattr(node, "welcomed", True):
                        bus.declare_token(keys.ready(role, ident, os.getpid()))
                        ready = True
                        mark(f"{role}.ready")
            if getattr(node, "refused", None):
                print(f"diffmas {role} {ident}: not taking part: {node.refused}", file=sys.stderr)  # type: ignore[union-attr]
                status = 1
                break
            bus.dispatch(timeout=getattr(node, "poll_interval", 0.05 if poll is not None else IDLE_WAKE))
            if bus.error is not None:
                print(f"diffmas {role} {ident}: {bus.error}", file=sys.stderr)
                status = 1
                break
            if node is not None:
                if poll is not None:
                    with bus.locked():
                        poll(time.monotonic())
                if exit_when_finished and node.finished:
                    break
    except Stop:
        pass
    finally:
        mark(f"{role}.end")
        if os.environ.get("DIFFMAS_RUSAGE"):  # per-process CPU figures for benchmarks
            ru = resource.getrusage(resource.RUSAGE_SELF)
            print(f"RUSAGE {role} {ident} user={ru.ru_utime:.3f} sys={ru.ru_stime:.3f} "
                  f"maxrss_kb={ru.ru_maxrss} vcsw={ru.ru_nvcsw}", file=sys.stderr)
        try:
            if on_exit is not None:
                on_exit()
            mark(f"{role}.close")
            if bus is not None:
                bus.close()
            mark(f"{role}.closed")
        except Stop:  # a second signal while closing: leave now (the OS ends the session)
            status = status or 1
    return status
