"""A recording streamed to Foxglove: its bus messages through the live view's code.

The bus messages of the file (not its recorded views: those are rebuilt, by the same
:class:`diffmas.view.feed.ViewFeed` a live run goes through) are fed in simulated-time order,
paced by :func:`diffmas.recorder.replay.play` (``rate`` × real time, 0: as fast as possible,
looped or not).  No Zenoh: the messages go from the file to the server.  Each loop
starts the views afresh and tells clients to reset (a new session: time went back).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from diffmas.recorder.reader import Recording
from diffmas.recorder.replay import Controls, Item, play
from diffmas.view.address import Address
from diffmas.view.feed import ViewFeed
from diffmas.view.node import report
from diffmas.view.server import ViewServer


def stream(rec: Recording, items: list[Item], addr: Address, *, rate: float = 1.0, loops: int | None = 1,
           wait: float = 5.0, linger: float = 0.0, controls: Controls | None = None,
           say: Callable[[str], None] = print, progress: Callable[[int, float], None] | None = None) -> int:
    """Serve ``items`` (a :func:`diffmas.recorder.replay.plan`) at ``addr``; returns messages streamed.

    Waits up to ``wait`` s for a client to subscribe before the first message; serves
    the last state ``linger`` s after the last one."""
    keys = rec.keys
    scenario: dict[str, Any] | None = rec.run_meta.get("scenario")
    server = ViewServer(addr, keys, name=f"diffmas replay {rec.path.name}")
    say(f"diffmas replay: Foxglove: open {server.addr.url} (Open connection → Foxglove WebSocket)")
    if not isinstance(scenario, dict):
        scenario = None
    feeds = [ViewFeed(keys, server, scenario)]
    try:
        end = time.monotonic() + max(wait, 0.0)
        while not server.listener.clients and time.monotonic() < end:
            time.sleep(0.01)
        if not server.listener.clients:
            say("diffmas replay: no Foxglove client subscribed yet; streaming anyway")

        def publish(key: str, payload: bytes) -> None:
            feeds[-1].feed([key], [payload])

        def step(n: int, t: float) -> None:
            if progress is not None:
                progress(n, t)
            if n % len(items) == 0 and (loops is None or n < len(items) * loops):  # the next loop
                feeds.append(ViewFeed(keys, server, scenario))
                server.clear_session()

        sent = play(items, publish, rate=rate, loops=loops, controls=controls, progress=step if items else None)
        if linger > 0:
            server.status(f"the recording is over; serving its last state for {linger:g} s")
            time.sleep(linger)
        return sent
    finally:
        say(report(server, feeds[-1], "diffmas replay"))
        server.stop()
