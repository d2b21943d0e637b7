"""The recorder under load (lossless, by sequence number) and killed with SIGKILL (recover)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from diffmas.bus.zconfig import free_port, zenoh_config
from diffmas.recorder.recover import count_messages
from tests.helpers import KILL_LOSS_S, ROOT, run_cli
from tests.integration.runwatch import LineReader

pytestmark = pytest.mark.integration

PUBLISHER = ROOT / "bench" / "load_publisher.py"


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(ROOT))


class Router:
    """The test process is the Zenoh router; it watches the recorder's readiness token."""

    def __init__(self, run_id: str):
        import zenoh

        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.session = zenoh.open(zenoh_config("router", listen=[self.endpoint]))
        self.ready = threading.Event()
        self.watch = self.session.liveliness().declare_subscriber(
            f"diffmas/{run_id}/ready/recorder/**", lambda s: self.ready.set(), history=True)

    def close(self):
        self.watch.undeclare()
        self.session.close()


def _start_recorder(router: Router, run_id: str, out: Path) -> subprocess.Popen:
    """The recorder, its output to ``out`` + ``.log`` (a pipe nobody reads could block it)."""
    with open(_log(out), "w") as log:
        proc = subprocess.Popen([sys.executable, "-m", "diffmas", "recorder", "--connect", router.endpoint,
                                 "--run-id", run_id, "-o", str(out), "--deadline", "120"],
                                env=_env(), stdout=log, stderr=subprocess.STDOUT, text=True)
    if not router.ready.wait(30):
        proc.kill()
        proc.wait(timeout=10)
        raise AssertionError(f"the recorder never got ready: {_log(out).read_text()}")
    return proc


def _log(path: Path) -> Path:
    return path.with_name(path.name + ".log")


def _wait_count(path: Path, want: int, timeout: float) -> int:
    end = time.monotonic() + timeout
    n = 0
    while time.monotonic() < end:
        n = count_messages(path) if path.exists() else 0
        if n >= want:
            return n
        time.sleep(0.1)
    return n


def _sequences(path: Path) -> dict[str, list[int]]:
    with open(path, "rb") as f:
        out: dict[str, list[int]] = {}
        for _, ch, msg in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(ch.topic, []).append(msg.sequence)
    return out


def test_lossless_under_load_by_sequence_number(tmp_path):
    run_id = f"load-{os.getpid()}"
    router = Router(run_id)
    n_pub, seconds = 3, 3.0
    out = tmp_path / "load.mcap"
    pubs: list[subprocess.Popen] = []
    pub_log = open(tmp_path / "publishers.log", "w")
    rec = None
    try:
        rec = _start_recorder(router, run_id, out)
        for i in range(n_pub):
            pubs.append(subprocess.Popen(
                [sys.executable, str(PUBLISHER), "--connect", router.endpoint, "--key", f"diffmas/{run_id}/load/{i}",
                 "--seconds", str(seconds), "--size", "300"],
                env=_env(), stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=pub_log, text=True))
        published = {}
        for p in pubs:
            # Bounded: a publisher blocks (reliable, BLOCK) while the recorder stalls.
            assert p.stdout is not None
            try:
                r = json.loads(LineReader(p.stdout).line(timeout=seconds + 60))
            except AssertionError as exc:
                raise AssertionError(f"{exc}: {pub_log.name}: {Path(pub_log.name).read_text()}") from None
            published[r["key"]] = r["published"]
        total = sum(published.values())
        assert total > 3000, published  # full speed for several seconds
        print(f"published {published}")
        assert _wait_count(out, total, 60) == total
        rec.send_signal(signal.SIGINT)
        assert rec.wait(timeout=20) == 0, _log(out).read_text()
    finally:
        for p in pubs:
            if p.poll() is None:
                p.stdin.close()
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(timeout=10)
        pub_log.close()
        if rec is not None and rec.poll() is None:
            rec.kill()
            rec.wait(timeout=10)
        router.close()
    seqs = _sequences(out)
    for key, n in published.items():
        assert seqs[key] == list(range(n)), key  # every message, in order, none twice
    with open(out, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        stats = reader.get_summary().statistics
    assert json.loads(meta["diffmas.recorder"]["gaps"]) == 0
    assert stats.message_count == total


def test_sigkill_then_recover_keeps_all_but_the_last_fraction_of_a_second(tmp_path):
    from diffmas.bus.zenoh_bus import ZenohBus

    run_id = f"kill-{os.getpid()}"
    router = Router(run_id)
    out = tmp_path / "killed.mcap"
    rate = 2000.0
    rec = None
    bus = ZenohBus(router.session)
    key = f"diffmas/{run_id}/load/0"
    try:
        rec = _start_recorder(router, run_id, out)
        pub = bus.publisher(key)
        end = time.monotonic() + 20
        while not pub.matching_status.matching and time.monotonic() < end:
            time.sleep(0.005)
        t0 = time.monotonic()
        n = 0
        killed_at = None
        while time.monotonic() - t0 < 20 and killed_at is None:
            due = t0 + n / rate
            while time.monotonic() < due:
                time.sleep(0.0005)
            bus.publish(key, b'{"t":%.6f,"n":%d}' % (time.monotonic() - t0, n))
            n += 1
            if n % 500 == 0 and count_messages(out) > 3000:
                rec.send_signal(signal.SIGKILL)
                killed_at = n
        assert killed_at is not None, "the recorder never wrote 3000 messages"
        rec.wait(timeout=10)
    finally:
        if rec is not None and rec.poll() is None:
            rec.kill()
            rec.wait(timeout=10)
        bus._pubs.clear()  # the session belongs to the router; close it there
        router.close()
    fixed = tmp_path / "fixed.mcap"
    proc = run_cli("recover", str(out), "-o", str(fixed), timeout=60)
    assert proc.returncode == 3, proc.stdout + proc.stderr  # the file was cut short
    assert "saved" in proc.stdout
    got = _sequences(fixed)[key]
    assert got == list(range(len(got)))  # a prefix: nothing missing before the cut
    print(f"killed after {killed_at} published; recovered {len(got)}")
    assert len(got) >= killed_at - rate * KILL_LOSS_S, (len(got), killed_at)
