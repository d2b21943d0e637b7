#!/usr/bin/env python3
"""A separate process that publishes malformed payloads into a live run (robustness tests).

Prints a "connecting" line, then connects to the run's router (retrying until it
listens: start the run after that line), waits (bounded) for the run's first valid tick — every node
is subscribed by then — publishes :func:`malformed.malformed` through the project's bus
(reliable, BLOCK, with its own publisher id and sequence numbers), then counts the valid
ticks it sees until the plant's Done, and prints one JSON line:
``{"published", "pub_id", "ticks_after", "done"}``.  ``ticks_after`` says how much of the
run was left when the last payload had gone (the counts are exact only if it was some).

    python -m tests.integration.inject_malformed --connect tcp/127.0.0.1:7447 --run-id R --agents 4
"""

from __future__ import annotations

import argparse
import json
import sys
import threading

import zenoh

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import Done, Tick
from diffmas.bus.zconfig import zenoh_config
from diffmas.bus.zenoh_bus import ZenohBus
from tests.malformed import malformed


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--run-id", required=True)
    ap.add_argument("--agents", type=int, required=True)
    ap.add_argument("--ticks", type=int, default=20)
    ap.add_argument("--sensors", type=int, default=841)
    ap.add_argument("--count", type=int, default=5000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout", type=float, default=120.0)
    a = ap.parse_args()
    keys = Keys(a.run_id)
    payloads = malformed(keys, a.agents, a.ticks, a.sensors, a.count, a.seed)
    # Start the run once this line is out: the session below retries until the router
    # listens (bus.zconfig), so it is subscribed before the run's first tick.
    print(json.dumps({"connecting": a.connect}), flush=True)
    bus = ZenohBus(zenoh.open(zenoh_config("client", connect=[a.connect])))
    ticks = [0]
    first, done = threading.Event(), threading.Event()

    def on_tick(key: str, payload: bytes) -> None:
        try:
            codec.decode(Tick, payload)
        except codec.MessageError:
            return
        ticks[0] += 1
        first.set()

    def on_done(key: str, payload: bytes) -> None:
        try:
            codec.decode(Done, payload)
        except codec.MessageError:
            return
        done.set()

    bus.subscribe(keys.tick, on_tick)
    bus.subscribe(keys.done, on_done)
    out = {"published": 0, "pub_id": f"{bus.pub_id:016x}", "ticks_after": 0, "done": False}
    try:
        if not first.wait(a.timeout):
            print(json.dumps(out | {"error": "no tick"}), flush=True)
            return 1
        for key, payload in payloads:
            bus.publish(key, payload)
            out["published"] += 1
        mark = ticks[0]
        out["done"] = done.wait(a.timeout)
        out["ticks_after"] = ticks[0] - mark
        print(json.dumps(out), flush=True)
        return 0
    finally:
        bus.close()


if __name__ == "__main__":
    sys.exit(main())
