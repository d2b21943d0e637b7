#!/usr/bin/env python3
"""Recorder throughput beside a bare Zenoh subscriber on the same traffic (not a test).

In one run, for each payload size: N publisher processes (bench/load_publisher.py)
send a fixed number of numbered messages each at full speed through a router (this
process); a bare subscriber process receives them, then the recorder (``diffmas
recorder``, once per ``--compression``) records the same traffic to MCAP.  The bare
subscriber is as cheap as zenoh-python allows, in its two shapes: a callback that
only counts (``len`` of the payload, no copy), and a thread draining a FIFO channel
(the recorder's own shape); the faster of the two is the reference.  Sustained rate
= messages / (last − first receive time) on the receiving side; CPU = the receiving
process's user + system time over that stretch, per message (less sensitive to a
busy machine than the rates); "all cpu" adds the publishers' (as each reports it) and
the router's (this process): on a quiet machine its 2 cores are what limits the rates,
so the ratio of rates follows that of all cpu.  Runs alternate ``--repeat`` times
(rounds) and the best of each is shown (the machine is shared), with the spread of the
per-round ratios.

With ``--other TREE`` (a checkout of another commit, e.g. ``git archive C | tar -x -C
/tmp/c``), each round also runs that tree's recorder, right after or before this tree's
(the order alternating round by round), on the same traffic: the router, the publishers
and the bare subscribers are this tree's, the same reference for both; each recorder
runs with its own tree on ``PYTHONPATH``.  The writer-thread table (this tree's code in
this process) is then left out.

    python -m bench.bench_recorder [--publishers 3] [--seconds 3] [--sizes 200,4000] [--compression zstd,lz4,none]
    python -m bench.bench_recorder --other /tmp/c [--compression zstd]
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import select
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import zenoh

from bench.report import Table, emit
from diffmas.bus.zconfig import free_port, zenoh_config

ROOT = Path(__file__).resolve().parent.parent

BARE = r"""
import sys, time, json, threading, resource
import zenoh
from diffmas.bus.zconfig import zenoh_config
want, shape = %(want)d, %(shape)r
s = zenoh.open(zenoh_config("client", connect=[%(ep)r], allow_remote=True))
st = {"n": 0, "bytes": 0, "first": 0, "last": 0, "cpu0": 0.0}
done = threading.Event()
def cpu():
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime
def on(sample):
    now = time.time_ns()
    if st["n"] == 0:
        st["first"], st["cpu0"] = now, cpu()
    st["n"] += 1
    st["bytes"] += len(sample.payload)
    st["last"] = now
    if st["n"] >= want:
        done.set()
if shape == "callback":
    sub = s.declare_subscriber(%(keyexpr)r, on)
else:
    sub = s.declare_subscriber(%(keyexpr)r, zenoh.handlers.FifoChannel(8192))
    def drain():
        n, try_recv, end = 0, sub.try_recv, time.monotonic() + 240
        while n < want and time.monotonic() < end:
            sample = try_recv()
            if sample is None:
                time.sleep(0.0002)
                continue
            now, b = time.time_ns(), sample.payload.to_bytes()
            if n == 0:
                st["first"], st["cpu0"] = now, cpu()
            n += 1
            st["bytes"] += len(b)
            st["last"] = now
        st["n"] = n
        done.set()
    threading.Thread(target=drain, daemon=True).start()
tok = s.liveliness().declare_token(%(token)r)
done.wait(240)  # then report what arrived (the parent waits longer)
st["cpu"] = cpu() - st.pop("cpu0")
print(json.dumps(st), flush=True)
s.close()
"""


def proc_cpu(pid: int) -> float:
    """User + system CPU seconds of a running process (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


_runs = itertools.count()


def env(tree: Path = ROOT) -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(tree))


def publishers(ep: str, run: str, n: int, count: int, size: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, str(ROOT / "bench" / "load_publisher.py"), "--connect", ep,
                              "--key", f"diffmas/{run}/load/{i}", "--count", str(count), "--seconds", "600",
                              "--size", str(size)], env=env(), stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            for i in range(n)]


def publisher_cpu(pubs: list[subprocess.Popen], timeout: float = 60) -> float:
    """The publishers' CPU seconds while publishing, from the line each prints when done."""
    end, total = time.monotonic() + timeout, 0.0
    for p in pubs:
        assert p.stdout is not None
        if select.select([p.stdout], [], [], max(0.0, end - time.monotonic()))[0]:
            total += json.loads(p.stdout.readline()).get("cpu", 0.0)
    return total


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


def bare(session: zenoh.Session, ep: str, n: int, count: int, size: int, shape: str) -> dict:
    run = f"bare{size}-{next(_runs)}"
    token = f"diffmas/{run}/ready/bare/0"
    code = BARE % {"root": str(ROOT), "want": n * count, "ep": ep, "keyexpr": f"diffmas/{run}/**", "token": token,
                   "shape": shape}
    sub = subprocess.Popen([sys.executable, "-c", code], env=env(), stdout=subprocess.PIPE, text=True)
    wait_token(session, token)
    router0 = time.process_time()
    pubs = publishers(ep, run, n, count, size)
    out = json.loads(sub.communicate(timeout=300)[0])
    out["router_cpu"] = time.process_time() - router0
    out["publisher_cpu"] = publisher_cpu(pubs)
    finish(pubs)
    return out


def recorder(session: zenoh.Session, ep: str, n: int, count: int, size: int, tmp: Path, compression: str,
             tree: Path = ROOT) -> dict:
    """One recorder run of ``tree``'s ``diffmas recorder`` on the traffic of ``n`` publishers."""
    from mcap.reader import make_reader

    run = f"rec{size}-{next(_runs)}"
    path = tmp / f"{run}.mcap"
    rec = subprocess.Popen([sys.executable, "-m", "diffmas", "recorder", "--connect", ep, "--run-id", run,
                            "-o", str(path), "--deadline", "600", "--compression", compression], env=env(tree))
    wait_token(session, f"diffmas/{run}/ready/recorder/**")
    cpu0 = proc_cpu(rec.pid)
    router0 = time.process_time()
    pubs = publishers(ep, run, n, count, size)
    end = time.monotonic() + 300
    # No reading of the file while it is written: parsing it (every record, chunks
    # decompressed) here, in the router's process, took CPU from the traffic.  The
    # publishers report when they have sent all; the recorder has written all once its
    # file has stopped growing, and the recorder has been idle, for several flush
    # intervals (chunks close every 0.1 s): a recorder still busy (a stall on a loaded
    # machine) is waited for, not stopped and its tail counted as lost.
    for p in pubs:
        assert p.stdout is not None
        select.select([p.stdout], [], [], max(0.0, end - time.monotonic()))
    size_seen, cpu_seen, still = -1, proc_cpu(rec.pid), time.monotonic()
    while time.monotonic() < end:
        time.sleep(0.05)
        now_size, now_cpu = (path.stat().st_size if path.exists() else 0), proc_cpu(rec.pid)
        if now_size != size_seen or now_cpu - cpu_seen > 0.01:  # over one 10 ms clock tick in 50 ms: busy
            size_seen, still = now_size, time.monotonic()
        elif time.monotonic() - still > 0.5:
            break
        cpu_seen = now_cpu
    # From before the publishers start to here: their start-up and the last 0.5 s are idle
    # wake-ups of the recorder (a few ms).
    cpu = proc_cpu(rec.pid) - cpu0
    router_cpu = time.process_time() - router0
    rec.send_signal(signal.SIGINT)
    rec.wait(timeout=60)
    pub_cpu = publisher_cpu(pubs)
    finish(pubs)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        st = summary.statistics if summary is not None else None
        if st is None:
            raise SystemExit(f"{path}: no summary statistics (the recorder did not close the file)")
        nbytes = sum(len(m.data) for _, _, m in reader.iter_messages(log_time_order=False))
        gaps = json.loads({m.name: m.metadata for m in reader.iter_metadata()}["diffmas.recorder"]["gaps"])
    return {"n": st.message_count, "bytes": nbytes, "first": st.message_start_time, "last": st.message_end_time,
            "gaps": gaps, "file_bytes": path.stat().st_size, "cpu": cpu, "router_cpu": router_cpu,
            "publisher_cpu": pub_cpu}


def writer_costs(size: int, comps: list[str], n: int = 60000) -> dict[str, dict[str, float]]:
    """Where the writer thread's time goes, without Zenoh (CPU µs per message, best of 3),
    in batches of ``diffmas.recorder.node.BATCH`` columns (as ``Inbox.take_columns`` gives them):
    ``record``, all of ``RecorderNode.record_columns`` on the writer thread (channel ids,
    sequence check, simulated-time stamps, MCAP records), ``packing``, the chunks'
    compression and CRC on the BatchWriter's second thread; ``batch``, the batch
    MCAP path alone (``diffmas.recorder.chunks.BatchWriter.add_batch``); ``library``, the mcap
    library's ``Writer.add_message`` once per message for the same messages."""
    import io

    import numpy as np
    from mcap.writer import Writer

    from diffmas.bus.attachment import TIMED
    from diffmas.bus.keys import Keys
    from diffmas.recorder.chunks import BatchWriter
    from diffmas.recorder.node import BATCH, RecorderNode
    from diffmas.recorder.writer import _COMPRESSION_TYPE, CHUNK_SIZE

    att = TIMED  # timed, as the load publishers send them
    pad = b"x" * size
    now = time.time_ns()
    batch = [(f"diffmas/w/load/{i % 3}", b'{"t":%.6f,"n":%d,"pad":"%s"}' % (i * 1e-5, i, pad),
              att.pack(i % 3, i // 3, float(b"%.6f" % (i * 1e-5))),
              now + i) for i in range(n)]
    payloads = [p for _, p, _, _ in batch]
    cids = np.arange(n, dtype=np.uint16) % 3 + 1
    times = np.array([t for _, _, _, t in batch], np.uint64)
    seqs = np.arange(n, dtype=np.uint32)
    columns = [[list(c) for c in zip(*batch[j:j + BATCH])] for j in range(0, n, BATCH)]
    out = {}

    def library(comp: str) -> Writer:
        w = Writer(io.BytesIO(), chunk_size=CHUNK_SIZE, compression=_COMPRESSION_TYPE[comp])
        w.start()
        sid = w.register_schema("s", "jsonschema", b"{}")
        for i in range(3):
            w.register_channel(f"t{i}", "json", sid)
        return w

    with tempfile.TemporaryDirectory() as tmp:
        for comp in comps:
            costs: dict[str, list[float]] = {"record": [], "packing": [], "batch": [], "library": []}
            for k in range(3):
                node = RecorderNode(None, Keys("w"), Path(tmp) / f"w{k}.mcap", compression=comp, views=False)
                c0, p0 = time.thread_time(), time.process_time()
                for cols in columns:
                    node.record_columns(*cols)
                node.log.flush()
                c1, p1 = time.thread_time(), time.process_time()
                costs["record"].append((c1 - c0) / n * 1e6)
                costs["packing"].append(((p1 - p0) - (c1 - c0)) / n * 1e6)  # the chunk-compressing thread
                node.close()
                add = library(comp).add_message
                c0 = time.thread_time()
                for i, (_, payload, _, t) in enumerate(batch):
                    add(int(cids[i]), t, payload, t, i)
                costs["library"].append((time.thread_time() - c0) / n * 1e6)
                w = BatchWriter(io.BytesIO(), chunk_size=CHUNK_SIZE, compression=_COMPRESSION_TYPE[comp])
                w.start()
                sid = w.register_schema("s", "jsonschema", b"{}")
                for i in range(3):
                    w.register_channel(f"t{i}", "json", sid)
                c0 = time.thread_time()
                for j in range(0, n, BATCH):
                    w.add_batch(cids[j:j + BATCH], times[j:j + BATCH], payloads[j:j + BATCH], times[j:j + BATCH],
                                seqs[j:j + BATCH])
                costs["batch"].append((time.thread_time() - c0) / n * 1e6)
            out[comp] = {name: min(v) for name, v in costs.items()}
    return out


def calibrate(session: zenoh.Session, ep: str, n: int, size: int, seconds: float) -> int:
    """Messages per publisher for about ``seconds`` of traffic: from a short bare run
    (runs of a fraction of a second swing by a third on this shared machine)."""
    probe = 20000
    r = bare(session, ep, n, probe, size, "fifo")
    if r["n"] < n * probe:
        raise SystemExit(f"calibration: the bare subscriber got {r['n']} of {n * probe} messages")
    return min(50 * probe, max(probe, int(rate(r)[0] * seconds / n)))


def all_cpu(r: dict) -> float:
    """CPU µs per message of the publishers, the router and the receiver together: the
    2 cores are the limit, so a receiver's rate follows it."""
    return (r["cpu"] + r["router_cpu"] + r["publisher_cpu"]) / max(r["n"], 1) * 1e6


def rate(r: dict) -> tuple[float, float, float]:
    """(msg/s, MB/s, CPU µs per message) of one receiving run."""
    secs = max((r["last"] - r["first"]) / 1e9, 1e-9)
    return r["n"] / secs, r["bytes"] / secs / 1e6, r["cpu"] / max(r["n"], 1) * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--publishers", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=3.0,
                    help="traffic per run, about (s): sets the messages per publisher from a short first run")
    ap.add_argument("--count", type=int, default=0, help="messages per publisher (instead of --seconds)")
    ap.add_argument("--sizes", default="200,4000", help="payload padding sizes in bytes, comma-separated")
    ap.add_argument("--repeat", type=int, default=3, help="alternate bare/recorder this many times; best of each")
    ap.add_argument("--compression", default="zstd,lz4,none", help="recorder chunk compressions to measure")
    ap.add_argument("--other", type=Path, default=None,
                    help="a checkout of another commit: its recorder runs in every round beside this tree's")
    a = ap.parse_args()
    comps = a.compression.split(",")
    # (label, tree, compression) of every recorder measured, in a round's order.
    recs = [(f"recorder {c}", ROOT, c) for c in comps]
    if a.other is not None:
        recs = [(f"recorder {c}, {name}", tree, c) for c in comps
                for name, tree in (("this tree", ROOT), ("other tree", a.other.resolve()))]
    ep = f"tcp/127.0.0.1:{free_port()}"
    session = zenoh.open(zenoh_config("router", listen=[ep]))
    print(f"# cpus={os.cpu_count()} python={sys.version.split()[0]} load={os.getloadavg()[0]:.1f} "
          f"publishers={a.publishers}, {f'count={a.count} each' if a.count else f'about {a.seconds:g} s of traffic'} "
          f"per run, best of {a.repeat}" + (f"; other tree {a.other.resolve()}" if a.other else ""))
    sizes = [int(s) for s in a.sizes.split(",")]
    writer = Table("The recorder's writer thread without Zenoh (CPU µs per message, best of 3)",
                   ["payload B", "compression", "record", "packing thread", "batch MCAP path alone",
                    "mcap library add_message"],
                   note="add_message: the mcap library's Writer on the same messages (zstd at the library's "
                        "level 3).")
    through = Table(f"Recorder throughput beside a bare Zenoh subscriber ({a.publishers} publisher processes; "
                    f"best of {a.repeat} alternated rounds)",
                    ["payload B", "receiver", "msg/s", "MB/s", "CPU µs/msg", "ratio to bare", "gaps", "lost",
                     "ratio per round: median (min–max)", "all CPU µs/msg"],
                    note="ratio to bare: msg/s against the faster bare subscriber shape; per round: each "
                         "round's receiver against that round's bare; all CPU: publishers, router and "
                         "receiver together.")
    for size in sizes if a.other is None else []:
        costs = writer_costs(size, comps)
        for c, v in costs.items():
            writer.add(size, c, f"{v['record']:.2f}", f"{v['packing']:.2f}", f"{v['batch']:.2f}",
                       f"{v['library']:.2f}")
        print(f"# writer thread without Zenoh, {size} B payload, CPU us/msg: " + ", ".join(
            f"{c}: record {v['record']:.2f} + packing thread {v['packing']:.2f} (batch MCAP path alone "
            f"{v['batch']:.2f}, mcap library add_message {v['library']:.2f}"
            f"{' with zstd at its level 3' if c == 'zstd' else ''})" for c, v in costs.items()))
    print(f"{'payload':>8} {'receiver':>16} {'msg/s':>8} {'MB/s':>7} {'cpu us/msg':>10} {'ratio':>6} {'gaps':>5} "
          f"{'lost':>5}  {'ratio per round: median (min-max)':>34} {'all cpu us/msg':>14}")
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for size in sizes:
                runs: dict[str, list[dict]] = {name: [] for name in ("bare callback", "bare fifo", *(r[0] for r in recs))}
                count = a.count or calibrate(session, ep, a.publishers, size, a.seconds)
                print(f"# {size} B: {count} messages per publisher", flush=True)
                for k in range(a.repeat):  # alternated, so all see the same load on a shared machine
                    for shape in ("callback", "fifo"):
                        runs[f"bare {shape}"].append(bare(session, ep, a.publishers, count, size, shape))
                    # The two trees' recorders swap places every other round: neither always
                    # runs first after the bare subscribers.
                    for label, tree, comp in (recs if k % 2 == 0 or a.other is None else
                                              [r for pair in zip(recs[1::2], recs[0::2]) for r in pair]):
                        runs[label].append(recorder(session, ep, a.publishers, count, size, Path(tmp), comp, tree))
                best = {name: max(rate(r) for r in rs) for name, rs in runs.items()}
                ref = max(best["bare callback"][0], best["bare fifo"][0])
                # Each round's runs follow one another within seconds, so they share the
                # machine's state of the moment: a round's ratio (its receiver against the
                # faster bare shape of the same round) is less exposed to the drift of a
                # shared machine than the ratio of bests across rounds.
                refs = [max(rate(c)[0], rate(f)[0]) or float("nan")
                        for c, f in zip(runs["bare callback"], runs["bare fifo"])]
                for name, (msgs, mb, cpu) in best.items():
                    lost = max(a.publishers * count - r["n"] for r in runs[name])  # the worst run
                    gaps = max(r.get("gaps", 0) for r in runs[name])
                    rounds = sorted(rate(r)[0] / q for r, q in zip(runs[name], refs))
                    spread = f"{statistics.median(rounds):.2f} ({rounds[0]:.2f}-{rounds[-1]:.2f})"
                    print(f"{size:>7}B {name:>16} {msgs:>8.0f} {mb:>7.1f} {cpu:>10.2f} {msgs / ref:>6.2f} {gaps:>5} "
                          f"{lost:>5}  {spread:>34} {min(map(all_cpu, runs[name])):>14.2f}", flush=True)
                    through.add(size, name, f"{msgs:.0f}", f"{mb:.1f}", f"{cpu:.2f}", f"{msgs / ref:.2f}", gaps,
                                lost, spread, f"{min(map(all_cpu, runs[name])):.2f}")
    finally:
        session.close()
    emit([writer, through] if a.other is None else [through])
    return 0


if __name__ == "__main__":
    sys.exit(main())
