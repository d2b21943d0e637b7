#!/usr/bin/env python3
"""Raw Zenoh barrier micro-benchmark (loopback only).

Topology (one run):
  * router      -- a zenoh session in mode "router" listening on
                   tcp/127.0.0.1:<free port>, in its own process
                   (or, with ``router="coordinator"``, the coordinator itself);
  * coordinator -- a client that publishes a tick and waits for N replies;
  * N agents    -- client processes; on each tick each replies on its own key.

All processes are ``os.fork()``-ed from this (warm) parent, which has imported
zenoh/numpy but never opens a Zenoh session itself, so it can run many
measurements in a row.  Every child opens its own session after the fork.

Readiness is gated without sleeps: each agent declares a liveliness token after
its subscriber/publisher; the coordinator waits (bounded) until it has seen all
N tokens, then runs warm-up ticks (re-sent on timeout, bounded) before the
timed ticks.  Every child also has a hard SIGALRM deadline and the parent
reaps / SIGKILLs its children by pid at the end.

Network rule: multicast scouting and gossip disabled; explicit
tcp/127.0.0.1 endpoints only; clients never listen.

Usage:
    python -m bench.raw_barrier                     # N in 1 4 16 81
    python -m bench.raw_barrier --n 16 --ticks 2000
    python -m bench.raw_barrier --router coordinator --express

Importable:
    from bench.raw_barrier import measure_barrier   # -> seconds per tick
"""
from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import select
import signal
import socket
import struct
import sys
import threading
import time

import numpy as np  # noqa: F401  (warm parent: imported before forking)
import zenoh

from bench.report import Table, emit
from diffmas.bus.zconfig import zenoh_config as build_zenoh_config

TICK = struct.Struct("<BI")  # cmd, seq
REPLY = struct.Struct("<II")  # agent id, seq
CMD_TICK, CMD_STOP = 0, 1

BLOCK = zenoh.CongestionControl.BLOCK
RELIABLE = zenoh.Reliability.RELIABLE


# --------------------------------------------------------------------------
# configuration
# --------------------------------------------------------------------------
def free_port() -> int:
    """A currently free TCP port on 127.0.0.1."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def zenoh_config(mode: str, port: int) -> zenoh.Config:
    """The project's own loopback-only config (bus/zconfig.py), so the comparison is fair.

    mode "router": listen on tcp/127.0.0.1:<port>, connect nowhere.
    mode "client": connect to tcp/127.0.0.1:<port>, listen nowhere.
    """
    ep = f"tcp/127.0.0.1:{port}"
    if mode == "router":
        return build_zenoh_config("router", listen=[ep])
    return build_zenoh_config(mode, connect=[ep])  # type: ignore[arg-type]


def family_cpu_seconds(ppid: int) -> float:
    """User+system CPU seconds of all live processes whose parent is ppid
    (i.e. router, coordinator and agents of one run; all threads)."""
    tot = 0
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == ppid:
            tot += int(fields[11]) + int(fields[12])
    return tot / os.sysconf("SC_CLK_TCK")


def machine_busy_seconds() -> float:
    """Busy CPU seconds of the whole machine (all processes) from /proc/stat."""
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    return (sum(v) - v[3] - v[4]) / os.sysconf("SC_CLK_TCK")


def publisher(session: zenoh.Session, key: str, express: bool = False):
    return session.declare_publisher(
        key, congestion_control=BLOCK, reliability=RELIABLE, express=express
    )


# --------------------------------------------------------------------------
# process plumbing
# --------------------------------------------------------------------------
_parent_fds: set[int] = set()  # parent-side pipe ends, closed in every child


def fork_child(fn, *args, deadline_s: float, **kwargs) -> tuple[int, int]:
    """Fork; run fn(wfd, *args, **kwargs) in the child with a hard SIGALRM
    deadline.  Returns (pid, read fd of the child's message pipe)."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # child
        code = 1
        try:
            os.close(r)
            for fd in list(_parent_fds):
                try:
                    os.close(fd)
                except OSError:
                    pass
            _parent_fds.clear()
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            signal.signal(signal.SIGALRM, signal.SIG_DFL)  # default: terminate
            signal.alarm(max(1, int(deadline_s)))
            fn(w, *args, **kwargs)
            code = 0
        except BaseException as e:  # noqa: BLE001
            try:
                send_msg(w, {"error": f"{type(e).__name__}: {e}"})
            except Exception:  # noqa: BLE001
                pass
        finally:
            os._exit(code)
    os.close(w)
    _parent_fds.add(r)
    return pid, r


def send_msg(fd: int, obj) -> None:
    os.write(fd, (json.dumps(obj) + "\n").encode())


class MsgReader:
    """Line-oriented JSON messages from a child's pipe, with timeouts."""

    def __init__(self, fd: int):
        self.fd, self.buf = fd, b""

    def read(self, timeout: float):
        end = time.monotonic() + timeout
        for _ in range(100_000):
            if b"\n" in self.buf:
                line, self.buf = self.buf.split(b"\n", 1)
                msg = json.loads(line)
                if "error" in msg:
                    raise RuntimeError(f"child failed: {msg['error']}")
                return msg
            left = end - time.monotonic()
            if left <= 0:
                break
            rr, _, _ = select.select([self.fd], [], [], left)
            if rr:
                chunk = os.read(self.fd, 65536)
                if not chunk:
                    raise RuntimeError("child exited without reporting")
                self.buf += chunk
        raise TimeoutError("timed out waiting for child message")


def reap(pids: list[int], timeout: float) -> None:
    """Wait for our children (by pid) up to timeout, then SIGKILL the rest."""
    live = set(pids)
    end = time.monotonic() + timeout
    for _ in range(100_000):
        if not live:
            return
        for pid in list(live):
            try:
                done, _ = os.waitpid(pid, os.WNOHANG)
            except ChildProcessError:
                done = pid
            if done:
                live.discard(pid)
        if not live or time.monotonic() > end:
            break
        select.select([], [], [], 0.01)  # short back-off while reaping
    for pid in live:
        try:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        except (ProcessLookupError, ChildProcessError):
            pass


# --------------------------------------------------------------------------
# roles
# --------------------------------------------------------------------------
def router_main(wfd: int, port: int, stop_fd: int) -> None:
    """Standalone router; runs until stop_fd reaches EOF (or SIGALRM)."""
    s = zenoh.open(zenoh_config("router", port))
    send_msg(wfd, {"ready": True})
    select.select([stop_fd], [], [])  # EOF when the parent closes its end
    s.close()


def agent_main(wfd: int, i: int, port: int, prefix: str, express: bool,
               timeout: float) -> None:
    s = zenoh.open(zenoh_config("client", port))
    pub = publisher(s, f"{prefix}/reply/{i}", express)
    stop = threading.Event()

    def on_tick(sample):
        cmd, seq = TICK.unpack(sample.payload.to_bytes())
        if cmd == CMD_STOP:
            stop.set()
        else:
            pub.put(REPLY.pack(i, seq))

    sub = s.declare_subscriber(f"{prefix}/tick", on_tick)
    tok = s.liveliness().declare_token(f"{prefix}/ready/{i}")
    stop.wait(timeout)
    tok.undeclare()
    sub.undeclare()
    s.close()


def _ready_gate(s: zenoh.Session, prefix: str, n: int):
    """Liveliness subscriber counting distinct ready agents; returns event."""
    seen: set[str] = set()
    ev = threading.Event()
    lock = threading.Lock()

    def on_ready(sample):
        if sample.kind == zenoh.SampleKind.PUT:
            with lock:
                seen.add(str(sample.key_expr))
                if len(seen) >= n:
                    ev.set()

    sub = s.liveliness().declare_subscriber(f"{prefix}/ready/*", on_ready,
                                            history=True)
    return ev, sub


def coordinator_main(wfd: int, n: int, port: int, prefix: str, router: str,
                     ticks: int, warmup: int, express: bool,
                     ready_timeout: float, tick_timeout: float) -> None:
    mode = "router" if router == "coordinator" else "client"
    s = zenoh.open(zenoh_config(mode, port))
    pub = publisher(s, f"{prefix}/tick", express)

    cur = [-1]
    seen = bytearray(n)
    count = [0]
    done = threading.Event()

    def on_reply(sample):
        aid, seq = REPLY.unpack(sample.payload.to_bytes())
        if seq == cur[0] and not seen[aid]:
            seen[aid] = 1
            count[0] += 1
            if count[0] == n:
                done.set()

    rsub = s.declare_subscriber(f"{prefix}/reply/*", on_reply)
    ready_ev, lsub = _ready_gate(s, prefix, n)
    send_msg(wfd, {"listening": True, "t": time.time()})
    if not ready_ev.wait(ready_timeout):
        raise TimeoutError("agents not ready")
    t_ready = time.time()

    def tick(seq: int, timeout: float) -> bool:
        done.clear()
        seen[:] = bytes(n)
        count[0] = 0
        cur[0] = seq
        pub.put(TICK.pack(CMD_TICK, seq))
        return done.wait(timeout)

    # warm-up: re-send a tick whose replies don't all arrive (bounded)
    seq = 0
    for _ in range(warmup):
        for _attempt in range(10):
            if tick(seq, 1.0):
                break
        else:
            raise TimeoutError("warm-up tick never completed")
        seq += 1

    lat = np.empty(ticks)
    c0, m0 = family_cpu_seconds(os.getppid()), machine_busy_seconds()
    t0 = time.perf_counter()
    for k in range(ticks):
        ts = time.perf_counter()
        if not tick(seq, tick_timeout):
            raise TimeoutError(f"tick {k}: {count[0]}/{n} replies")
        lat[k] = time.perf_counter() - ts
        seq += 1
    elapsed = time.perf_counter() - t0
    cpu = family_cpu_seconds(os.getppid()) - c0
    other = max(0.0, machine_busy_seconds() - m0 - cpu)

    pub.put(TICK.pack(CMD_STOP, 0))
    send_msg(wfd, {
        "elapsed": elapsed, "ticks": ticks, "t_ready": t_ready,
        "cpu": cpu, "other_cpu": other,
        "p50": float(np.median(lat)) if ticks else 0.0,
        "p99": float(np.percentile(lat, 99)) if ticks else 0.0,
    })
    lsub.undeclare()
    rsub.undeclare()
    s.close()


# --------------------------------------------------------------------------
# orchestration
# --------------------------------------------------------------------------
def run_topology(n: int, agent_fn, agent_args: tuple, coord_fn,
                 coord_args: tuple, router: str = "separate",
                 budget_s: float = 120.0) -> dict:
    """Fork router (if separate), coordinator and n agents; return the
    coordinator's final message, plus "t_fork0" (wall time before the first
    agent fork).  agent_fn(wfd, i, port, prefix, *agent_args);
    coord_fn(wfd, n, port, prefix, router, *coord_args)."""
    if router not in ("separate", "coordinator"):
        raise ValueError(router)
    port = free_port()
    prefix = f"bench/{os.getpid()}/{port}"
    pids: list[int] = []  # coordinator + agents
    router_pid = None
    fds: list[int] = []
    stop_r = stop_w = None
    try:
        if router == "separate":
            stop_r, stop_w = os.pipe()
            _parent_fds.add(stop_w)
            pid, rfd = fork_child(router_main, port, stop_r,
                                  deadline_s=budget_s + 30)
            os.close(stop_r)
            stop_r = None
            router_pid = pid
            fds.append(rfd)
            MsgReader(rfd).read(30.0)
        pid, cfd = fork_child(coord_fn, n, port, prefix, router, *coord_args,
                              deadline_s=budget_s + 20)
        pids.append(pid)
        fds.append(cfd)
        creader = MsgReader(cfd)
        creader.read(30.0)  # session open (and listening, if router)
        t_fork0 = time.time()
        for i in range(n):
            pid, afd = fork_child(agent_fn, i, port, prefix, *agent_args,
                                  deadline_s=budget_s + 10)
            pids.append(pid)
            fds.append(afd)
        t_forked = time.time()
        res = creader.read(budget_s)
        res["t_fork0"], res["t_forked"] = t_fork0, t_forked
        return res
    finally:
        reap(pids, timeout=15.0)  # coordinator + agents
        if stop_w is not None:
            os.close(stop_w)
            _parent_fds.discard(stop_w)
        if stop_r is not None:
            os.close(stop_r)
        if router_pid is not None:
            reap([router_pid], timeout=10.0)
        for fd in fds:
            os.close(fd)
            _parent_fds.discard(fd)


def run_barrier(n: int, ticks: int, warmup: int | None = None,
                router: str = "separate", express: bool = False) -> dict:
    """One full barrier run; returns dict with elapsed/p50/p99/ready times."""
    if warmup is None:
        warmup = max(20, min(200, ticks // 10))
    tick_timeout = 10.0
    ready_timeout = 30.0 + 0.5 * n
    budget = ready_timeout + (warmup + ticks) * 0.05 + 60.0
    res = run_topology(
        n, agent_main, (express, budget),
        coordinator_main, (ticks, warmup, express, ready_timeout,
                           tick_timeout),
        router=router, budget_s=budget)
    return res


def measure_barrier(n: int, ticks: int, router: str = "separate",
                    express: bool = False) -> float:
    """Seconds per barrier tick (warm-up excluded) for n agent processes."""
    res = run_barrier(n, ticks, router=router, express=express)
    return res["elapsed"] / res["ticks"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[1, 4, 16, 81])
    ap.add_argument("--ticks", type=int, default=1000)
    ap.add_argument("--router", choices=["separate", "coordinator"],
                    default="separate")
    ap.add_argument("--express", action="store_true")
    a = ap.parse_args(argv)
    print(f"# raw zenoh barrier  router={a.router} express={a.express} "
          f"ticks={a.ticks} cpus={os.cpu_count()} "
          f"zenoh={importlib.metadata.version('eclipse-zenoh')}")
    print("# cpu us/tick: CPU of router+coordinator+agents per tick;"
          " other%: CPU of unrelated processes during the timed loop")
    print(f"{'N':>4} {'ticks/s':>10} {'us/tick':>10} {'p50 us':>9} "
          f"{'p99 us':>9} {'cpu us/tick':>11} {'other%':>7} {'ready s':>8}")
    table = Table(f"Raw Zenoh barrier (router {a.router}, express {a.express}, {a.ticks} ticks)",
                  ["N", "ticks/s", "µs/tick", "p50 µs", "p99 µs", "CPU µs/tick", "other %", "ready s"],
                  note="CPU: router + coordinator + agents per tick; other %: CPU of unrelated processes "
                       "during the timed loop (the machine's load).")
    for n in a.n:
        r = run_barrier(n, a.ticks, router=a.router, express=a.express)
        spt = r["elapsed"] / r["ticks"]
        print(f"{n:>4} {1 / spt:>10.1f} {spt * 1e6:>10.1f} "
              f"{r['p50'] * 1e6:>9.1f} {r['p99'] * 1e6:>9.1f} "
              f"{r['cpu'] / r['ticks'] * 1e6:>11.1f} "
              f"{100 * r['other_cpu'] / r['elapsed'] / os.cpu_count():>7.1f} "
              f"{r['t_ready'] - r['t_fork0']:>8.2f}", flush=True)
        table.add(n, f"{1 / spt:.1f}", f"{spt * 1e6:.1f}", f"{r['p50'] * 1e6:.1f}", f"{r['p99'] * 1e6:.1f}",
                  f"{r['cpu'] / r['ticks'] * 1e6:.1f}", f"{100 * r['other_cpu'] / r['elapsed'] / os.cpu_count():.1f}",
                  f"{r['t_ready'] - r['t_fork0']:.2f}")
    emit([table])
    return 0


if __name__ == "__main__":
    sys.exit(main())
