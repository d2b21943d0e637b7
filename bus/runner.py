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
from collections.abc import Callable, Iterable, Sequence
from typing import Protocol

import zenoh

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import Shutdown
from diffmas.bus.zenoh_bus import ZenohBus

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
    label = str(idents[0]) if len(idents) == 1 else f"{idents[0]}+{len(idents) - 1}"  # the first and how many more
    start = time.monotonic()
    bus: ZenohBus | None = None
    shutdown = False
    holder: list[Node | None] = []

    def on_shutdown(key: str, payload: bytes) -> None:
        nonlocal shutdown
        try:
            codec.decode(Shutdown, payload)
        except codec.MessageError:  # only the launcher's Shutdown ends the node
            for node in holder:  # each hosted node heard it, as it would in a process of its own
                rejects = getattr(node, "rejects", None)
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
        with bus.locked():  # handlers may fire as soon as a node subscribes
            for ident in idents:
                holder.append(make_node(bus, ident))
        mark(f"{role}.node")
        nodes = [(ident, node) for ident, node in zip(idents, holder, strict=True) if node is not None]
        polls = [poll for _, node in nodes if (poll := getattr(node, "poll", None)) is not None]
        # The shortest wait any node asks for, so that none of its timers run late.
        interval = min((getattr(node, "poll_interval", 0.05 if hasattr(node, "poll") else IDLE_WAKE)
                        for _, node in nodes), default=IDLE_WAKE)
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
        for ident in idents:
            bus.declare_token(keys.alive(role, ident))
        announced = False
        unready = dict(zip(idents, holder, strict=True))
        while not shutdown:
            now = time.monotonic()
            if now - start > deadline_s:
                print(f"diffmas {role} {label}: deadline of {deadline_s:.0f} s passed; exiting", file=sys.stderr)
                status = 1
                break
            if unready and not waiting:
                with bus.locked():
                    if not announced:
                        for _, node in nodes:
                            if hasattr(node, "announce"):
                                node.announce()
                        announced = True
                    for ident, maybe in list(unready.items()):
                        if getattr(maybe, "welcomed", True):
                            del unready[ident]
                            if not unready:  # marked first: the launcher may act on the token at once
                                mark(f"{role}.ready")
                            bus.declare_token(keys.ready(role, ident, os.getpid()))
            refused = [(ident, why) for ident, node in nodes if (why := getattr(node, "refused", None))]
            if refused:
                print(f"diffmas {role} {refused[0][0]}: not taking part: {refused[0][1]}", file=sys.stderr)
                status = 1
                break
            bus.dispatch(timeout=interval)
            if bus.error is not None:
                print(f"diffmas {role} {label}: {bus.error}", file=sys.stderr)
                status = 1
                break
            if polls:
                with bus.locked():
                    now = time.monotonic()
                    for poll in polls:
                        poll(now)
            if exit_when_finished and nodes and all(node.finished for _, node in nodes):
                break
    except Stop:
        pass
    finally:
        mark(f"{role}.end")
        if os.environ.get("DIFFMAS_RUSAGE"):  # per-process CPU figures for benchmarks
            ru = resource.getrusage(resource.RUSAGE_SELF)
            print(f"RUSAGE {role} {','.join(map(str, idents))} user={ru.ru_utime:.3f} sys={ru.ru_stime:.3f} "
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
