"""The view node: a run's bus traffic, live, on a Foxglove WebSocket server.

It subscribes to the whole run like the recorder, but off the run's critical path:

- its queue is Zenoh's ring channel (:meth:`diffmas.bus.zenoh_bus.ZenohBus.subscribe_ring`),
  which drops the oldest sample when full instead of waiting, so neither a slow
  view node nor a slow Foxglove client can back-pressure a publisher;
- it is on no barrier: the plant never waits for it, and the launcher waits for its
  ``ready`` token before tick 0 (so it sees the run from the start) only until it
  dies or :data:`diffmas.runs.launcher.VIEW_GRACE` s have passed;
- it publishes nothing on the bus, so a run's results cannot depend on it.

Its thread takes what the ring holds every :data:`POLL_S` and feeds it to
:class:`diffmas.view.feed.ViewFeed`; the Foxglove SDK's own threads serve the clients.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import Any

from diffmas.bus.keys import Keys
from diffmas.bus.node import Node
from diffmas.bus.zenoh_bus import Inbox, ZenohBus
from diffmas.view.address import Address
from diffmas.view.feed import ViewFeed
from diffmas.view.server import ViewServer

POLL_S = 0.1
"""Wall seconds between the node's turns (its latency): the field and the scene are
drawn at most once a turn (and once per :data:`FRAME_S`), as their latest state
(:mod:`diffmas.view.feed`)."""
FRAME_S = 0.25
"""Wall seconds at least between two frames of the field or of the scene (the latest
state each time; the states between are dropped, counted)."""
RING = 65536
"""Samples the ring holds for the node between turns before it drops the oldest."""
TAKE = 8192
"""Samples the node takes per call (a turn takes all that is there)."""


class ViewNode(Node):
    """The bus side of a view: ring subscription → :class:`ViewFeed` (``serve`` runs it)."""

    poll_interval = POLL_S
    finished: bool = False
    """With ``until_done``: the plant's Done has come (``serve`` then ends the node)."""

    def __init__(self, bus: ZenohBus, keys: Keys, feed: ViewFeed, until_done: bool = False) -> None:
        self.keys = keys
        self.feed = feed
        self.until_done = until_done
        self.inbox: Inbox = bus.subscribe_ring(keys.everything, RING)
        self.finished = False

    def poll(self, now: float) -> None:
        take = self.inbox.take_columns
        while True:
            keys, payloads, atts, _ = take(TAKE)
            if keys:
                self.feed.feed(keys, payloads, atts, now=now)
            if len(keys) < TAKE:
                break
        self.feed.flush(now)
        self.finished = self.until_done and self.feed.done


def report(server: ViewServer, feed: ViewFeed, who: str = "diffmas view") -> str:
    """The closing line: clients, what was sent, what was lost or skipped."""
    s, f = server.summary(), feed.summary()
    skipped = ", ".join(f"{n} {t}" for t, n in f["dropped"].items()) or "none"
    slow = "; ".join(f"{peer} {n}" for peer, n in s["slow"].items()) or "none"
    return (f"{who}: served {server.addr.url}: {s['clients']} client(s) (at most {s['most_at_once']} at once), "
            f"{s['sent']} messages sent; {f['received']} bus messages received, {f['lost']} lost, "
            f"{f['view_errors']} unreadable; view frames dropped (latest only): {skipped}; "
            f"dropped per slow client: {slow}")


def view_main(keys: Keys, endpoint: str, addr: Address, deadline: float, *, linger: float = 0.0,
              scenario: dict[str, Any] | None = None, until_done: bool = False, user: Any = None,
              say: Callable[[str], None] | None = None) -> int:
    """The view's process body: server up (URL printed), then the node until Shutdown
    (``until_done``: until the plant's Done), then ``linger`` s more serving the last
    state, then a summary line.  Starts the SDK's threads: call it in a child (or a
    process that will not fork)."""
    import zenoh

    from diffmas.bus.runner import Stop, install_stop_handlers, serve
    from diffmas.bus.zconfig import zenoh_config

    out = say or (lambda line: print(line, file=sys.stderr, flush=True))
    install_stop_handlers()
    server = ViewServer(addr, keys, name=f"diffmas {keys.run}")
    out(f"diffmas view: Foxglove: open {server.addr.url} (Open connection → Foxglove WebSocket)")
    feed = ViewFeed(keys, server, scenario, FRAME_S)
    code = 0
    try:
        code = serve(zenoh_config("client", connect=[endpoint], allow_remote=True, user=user), keys, "view", 0,
                     lambda bus: ViewNode(bus, keys, feed, until_done), deadline_s=deadline,
                     exit_when_finished=until_done)
        feed.flush(math.inf)  # the last state, if it came too soon after the frame before
        if linger > 0:
            server.status(f"the run is over; serving its last state for {linger:g} s")
            time.sleep(linger)
    except Stop:
        pass
    except zenoh.ZError as exc:  # e.g. no router at the endpoint
        out(f"diffmas view: {endpoint}: {exc}")
        code = 1
    finally:
        out(report(server, feed))
        server.stop()
    return code
