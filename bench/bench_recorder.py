#!/usr/bin/env python3
"""Recorder throughput beside a bare Zenoh subscriber on the same traffic (not a test).

In one run, for each payload size: N publisher processes (bench/load_publisher.py)
send a fixed number of numbered messages each at full speed through a router (this
process); first a bare subscriber process receives them (a Zenoh callback that only
counts), then the recorder (``diffmas recorder``) records the same traffic to MCAP.
Sustained rate = messages / (last − first receive time) on the receiving side; the
two alternate ``--repeat`` times and the best of each is shown (the machine is shared).

    python bench/bench_recorder.py [--publishers 3] [--count 40000] [--sizes 200,4000]
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import zenoh  # noqa: E402

from bus.zconfig import free_port, zenoh_config  # noqa: E402

BARE = r"""
import sys, time, json, threading
sys.path.insert(0, %(root)r)
import zenoh
from bus.zconfig import zenoh_config
want = %(want)d
s = zenoh.open(zenoh_config("client", connect=[%(ep)r], allow_remote=True))
st = {"n": 0, "bytes": 0, "first": 0, "last": 0}
done = threading.Event()
def on(sample):
    b = sample.payload.to_bytes()
    now = time.time_ns()
    if st["n"] == 0:
        st["first"] = now
    st["n"] += 1
    st["bytes"] += len(b)
    st["last"] = now
    if st["n"] >= want:
        done.set()
sub = s.declare_subscriber(%(keyexpr)r, on)
tok = s.liveliness().declare_token(%(token)r)
done.wait(300)
print(json.dumps(st), flush=True)
s.close()
"""


_runs = itertools.count()


def env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(ROOT))


def publishers(ep: str, run: str, n: int, count: int, size: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, str(ROOT / "bench" / "load_publisher.py"), "--connect", ep,
                              "--key", f"diffmas/{run}/load/{i}", "--count", str(count), "--seconds", "600",
                              "--size", str(size)], env=env(), stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            for i in range(n)]


def finish(pubs: list[subprocess.Popen]) -> None:
    for p in pubs:
        if p.stdin:
            p.stdin.close()
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()


def wait_token(session: zenoh.Session, keyexpr: str, timeout: float = 30) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if list(session.liveliness().get(keyexpr, timeout=1.0)):
            return
        time.sleep(0.02)
    raise SystemExit(f"no {keyexpr} token within {timeout} s")


def bare(session: zenoh.Session, ep: str, n: int, count: int, size: int) -> dict:
    run = f"bare{size}-{next(_runs)}"
    token = f"diffmas/{run}/ready/bare/0"
    code = BARE % {"root": str(ROOT), "want": n * count, "ep": ep, "keyexpr": f"diffmas/{run}/**", "token": token}
    sub = subprocess.Popen([sys.executable, "-c", code], env=env(), stdout=subprocess.PIPE, text=True)
    wait_token(session, token)
    pubs = publishers(ep, run, n, count, size)
    out = json.loads(sub.communicate(timeout=300)[0])
    finish(pubs)
    return out


def recorder(session: zenoh.Session, ep: str, n: int, count: int, size: int, tmp: Path) -> dict:
    from mcap.reader import make_reader

    from recorder.recover import count_messages

    run = f"rec{size}-{next(_runs)}"
    path = tmp / f"{run}.mcap"
    rec = subprocess.Popen([sys.executable, "-m", "diffmas", "recorder", "--connect", ep, "--run-id", run,
                            "-o", str(path), "--deadline", "600"], env=env())
    wait_token(session, f"diffmas/{run}/ready/recorder/**")
    pubs = publishers(ep, run, n, count, size)
    end = time.monotonic() + 300
    while count_messages(path) < n * count and time.monotonic() < end:
        time.sleep(0.2)
    rec.send_signal(signal.SIGINT)
    rec.wait(timeout=60)
    finish(pubs)
    with open(path, "rb") as f:
        reader = make_reader(f)
        st = reader.get_summary().statistics
        nbytes = sum(len(m.data) for _, _, m in reader.iter_messages(log_time_order=False))
        gaps = json.loads({m.name: m.metadata for m in reader.iter_metadata()}["diffmas.recorder"]["gaps"])
    return {"n": st.message_count, "bytes": nbytes, "first": st.message_start_time, "last": st.message_end_time,
            "gaps": gaps, "file_bytes": path.stat().st_size}


def rate(r: dict) -> tuple[float, float]:
    secs = max((r["last"] - r["first"]) / 1e9, 1e-9)
    return r["n"] / secs, r["bytes"] / secs / 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--publishers", type=int, default=3)
    ap.add_argument("--count", type=int, default=40000, help="messages per publisher")
    ap.add_argument("--sizes", default="200,4000", help="payload padding sizes in bytes, comma-separated")
    ap.add_argument("--repeat", type=int, default=3, help="alternate bare/recorder this many times; best of each")
    a = ap.parse_args()
    ep = f"tcp/127.0.0.1:{free_port()}"
    session = zenoh.open(zenoh_config("router", listen=[ep]))
    print(f"# cpus={os.cpu_count()} python={sys.version.split()[0]} load={os.getloadavg()[0]:.1f} "
          f"publishers={a.publishers} count={a.count} each, best of {a.repeat}")
    print(f"{'payload':>8} {'bare msg/s':>11} {'bare MB/s':>10} {'rec msg/s':>10} {'rec MB/s':>9} {'ratio':>6} {'gaps':>5} {'lost':>5}")
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for size in (int(s) for s in a.sizes.split(",")):
                bs, rs = [], []
                for _ in range(a.repeat):  # alternated, so both see the same load on a shared machine
                    bs.append(bare(session, ep, a.publishers, a.count, size))
                    rs.append(recorder(session, ep, a.publishers, a.count, size, Path(tmp)))
                (bm, bb), (rm, rb) = max(rate(b) for b in bs), max(rate(r) for r in rs)
                r = {"gaps": max(r["gaps"] for r in rs), "n": min(r["n"] for r in rs)}
                lost = a.publishers * a.count - r["n"]
                print(f"{size:>7}B {bm:>11.0f} {bb:>10.1f} {rm:>10.0f} {rb:>9.1f} {rm / bm:>6.2f} {r['gaps']:>5} {lost:>5}",
                      flush=True)
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
