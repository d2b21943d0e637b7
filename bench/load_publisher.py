#!/usr/bin/env python3
"""One publisher of synthetic load for recorder tests and benchmarks (not a test).

Publishes numbered JSON messages on KEY through the project's bus (reliable, BLOCK,
with the per-publisher sequence attachment and the payload's time, as every timed bus
message has) as fast as it can (or at --rate per second) for --seconds or --count
messages, whichever ends first; prints one JSON line {"key", "published", "elapsed",
"cpu"} (cpu: this process's user + system seconds while it published); then keeps its
session open until stdin closes (Zenoh drops what is still queued when a session
closes), at most --linger s.

    python -m bench.load_publisher --connect tcp/127.0.0.1:7447 --key diffmas/r/load/0 --seconds 3
"""

from __future__ import annotations

import argparse
import json
import resource
import select
import sys
import time

import zenoh

from diffmas.bus.zconfig import zenoh_config
from diffmas.bus.zenoh_bus import ZenohBus


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--key", required=True)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--count", type=int, default=10**9)
    ap.add_argument("--size", type=int, default=200, help="padding bytes per message")
    ap.add_argument("--rate", type=float, default=0.0, help="messages per second (0: full speed)")
    ap.add_argument("--linger", type=float, default=120.0)
    a = ap.parse_args()
    bus = ZenohBus(zenoh.open(zenoh_config("client", connect=[a.connect], allow_remote=True)))
    pub = bus.publisher(a.key)
    end = time.monotonic() + 30
    # zenoh's stub types Publisher.matching_status as bool; it is a MatchingStatus.
    while not pub.matching_status.matching and time.monotonic() < end:  # type: ignore[attr-defined]
        time.sleep(0.005)
    pad = "x" * a.size
    n = 0
    ru = resource.getrusage(resource.RUSAGE_SELF)
    cpu0 = ru.ru_utime + ru.ru_stime
    t0 = time.monotonic()
    stop = t0 + a.seconds
    publish, key, now = bus.publish, a.key, time.monotonic
    while n < a.count:
        if n % 64 == 0 and now() >= stop:
            break
        if a.rate > 0:
            due = t0 + n / a.rate
            while now() < due:
                time.sleep(min(0.001, due - now()))
        t = b"%.6f" % (now() - t0)
        publish(key, b'{"t":%s,"n":%d,"pad":"%s"}' % (t, n, pad.encode()), float(t))  # t as the payload says it
        n += 1
    elapsed = time.monotonic() - t0
    ru = resource.getrusage(resource.RUSAGE_SELF)
    print(json.dumps({"key": a.key, "published": n, "elapsed": elapsed, "cpu": ru.ru_utime + ru.ru_stime - cpu0}),
          flush=True)
    select.select([sys.stdin], [], [], a.linger)
    bus.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
