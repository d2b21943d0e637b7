"""Watching a run live in Foxglove (issue 17), over real processes and real WebSockets.

- ``diffmas run --foxglove``: a client speaking the Foxglove WebSocket protocol gets
  serverInfo, the advertised views and raw channels, and messages that decode as their
  schemas say, while a 4×4 run goes on; the run's metrics.json is the one of the same
  run without a view, apart from wall times;
- the same with abusive clients — one that never reads, one that leaves mid-run, one
  that sends garbage, fifty at once — and with the view SIGKILLed mid-run (the run
  completes, exit 0, and says the view stopped);
- ``diffmas replay --foxglove`` streams a recording the same way, without Zenoh, in
  simulated-time order;
- ``diffmas view`` joins a run launched by somebody else;
- a port in use: exit 2 naming it, before any process starts.

Every wait is bounded; every process is ended by its pid.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from harness.fgclient import FIELD, POLLUTION, SCENE, SUBPROTOCOLS, FoxgloveClient, check_views, open_ws
from tests.helpers import PAPER, ROOT, read_metrics, run_cli
from tests.integration.runwatch import RunWatch, wait_gone

pytestmark = pytest.mark.integration

SCENARIO = str(PAPER / "grouping-4x4-mobile.toml")
ROBOTS = 16
LONGER = ("--set", "duration=8")
"""8 simulated s (40 ticks): time for fifty clients to connect while the run goes."""


def _without_wall(m: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in m.items() if k != "wall_s"}


def _url(run: RunWatch) -> str:
    line = run.wait_line("Foxglove: open ws://", timeout=60)
    found = re.search(r"ws://[0-9.]+:[0-9]+", line)
    assert found, line
    return found.group(0)


@pytest.fixture(scope="module")
def plain(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The 4×4 run without a view (its metrics.json and run.mcap)."""
    out = tmp_path_factory.mktemp("plain")
    r = run_cli("run", SCENARIO, *LONGER, "--out", str(out), "--no-plots", "--quiet", "--run-id", "fg-plain",
                timeout=180)
    assert r.returncode == 0, r.stderr
    return out


@contextmanager
def _watched(*args: str, topics: set[str] | None = None) -> Iterator[tuple[RunWatch, FoxgloveClient]]:
    """``diffmas ARGS`` (a verb that prints its Foxglove URL) and a client reading it;
    both ended (by pid) and no child left behind, however the test ends."""
    run = RunWatch(*args)
    client = None
    try:
        client = FoxgloveClient(_url(run), topics)
        yield run, client
    finally:
        if client is not None:
            client.close()
        run.close()
    assert not wait_gone(list(run.seen)), f"orphans: {run.seen}"


def test_a_client_sees_the_run_live_and_the_run_is_unchanged(tmp_path, plain):
    out = tmp_path / "out"
    with _watched("run", SCENARIO, "--out", str(out), "--no-plots", "--run-id", "fg-live", "--foxglove", "0",
                  "--foxglove-linger", "1", *LONGER) as (run, client):
        assert client.subprotocol in SUBPROTOCOLS
        client.wait_for([FIELD, SCENE], 3, timeout=90)
        assert run.wait(timeout=150) == 0, run.stderr()
        err = run.finish()
    counts = check_views(client.got, "fg-live", ROBOTS)
    print("received per topic:", {t: n for t, n in counts.items() if t.startswith("foxglove/")})
    assert counts[POLLUTION] > 100
    assert client.got.times and client.got.times == sorted(client.got.times)  # the server's clock: simulated
    assert re.search(r"diffmas view: served ws://\S+: 1 client\(s\).* 0 lost", err), err
    assert _without_wall(read_metrics(out)) == _without_wall(read_metrics(plain))


def _silent_socket(url: str) -> socket.socket:
    """A TCP socket to ``url`` with a tiny receive buffer (a reader that stops reading
    stalls the server's writes to it at once, not after megabytes of kernel buffer)."""
    host, port = url[len("ws://"):].rsplit(":", 1)
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.settimeout(10)
    s.connect((host, int(port)))
    return s


def _abuse(url: str, stop: threading.Event, notes: dict[str, Any]) -> list[Any]:
    """Start the abusive clients; return what must be closed."""
    keep: list[Any] = []
    # 1. subscribes to everything, then never reads again
    sock = _silent_socket(url)
    notes["mute"] = "{}:{}".format(*sock.getsockname())
    mute = open_ws(url, sock=sock, max_queue=1, open_timeout=10)
    keep.append(mute)
    mute.recv(timeout=10)  # serverInfo
    adv = json.loads(mute.recv(timeout=10))
    mute.send(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": i + 1, "channelId": ch["id"]} for i, ch in enumerate(adv["channels"])]}))
    # 2. garbage: not JSON, unknown operations, bad subscriptions, binary junk
    junk = open_ws(url, open_timeout=10)
    keep.append(junk)
    for frame in ("not json at all", '{"op": "nonsense"}',
                  '{"op": "subscribe", "subscriptions": [{"id": 1, "channelId": 99999}]}', '{"op": "subscribe"}',
                  "[1, 2, 3]", b"\x00\xff\xfe junk", b"\x01", b"\x02" + os.urandom(64)):
        junk.send(frame)
    # 3. fifty clients reading the field and the scene
    many = [FoxgloveClient(url, {FIELD, SCENE}) for _ in range(50)]
    keep.extend(many)
    notes["many"] = many
    # 4. one that leaves mid-run without a close handshake
    leaver = FoxgloveClient(url)

    def leave() -> None:
        # At its first field message: the fifty clients before it take a while to join,
        # and a quiet machine's run is over within a few field messages of that.
        leaver.wait_for([FIELD], 1, timeout=60)
        notes["left"] = True
        leaver.ws.socket.close()

    notes["leaver"] = threading.Thread(target=leave, daemon=True)
    notes["leaver"].start()
    keep.append(leaver)
    return keep


def test_abusive_clients_change_nothing(tmp_path, plain):
    out = tmp_path / "out"
    run = RunWatch("run", SCENARIO, "--out", str(out), "--no-plots", "--run-id", "fg-abuse", "--foxglove", "0",
                   *LONGER)
    keep: list[Any] = []
    notes: dict[str, Any] = {}
    try:
        url = _url(run)
        keep = _abuse(url, threading.Event(), notes)
        assert run.wait(timeout=240) == 0, run.stderr()
        err = run.finish()
        notes["leaver"].join(timeout=60)
        assert notes.get("left"), "the leaving client never saw the field and left"
        assert sum(1 for c in notes["many"] if c.count(FIELD) > 0) == 50
        assert re.search(r"diffmas view: served ws://\S+: 5[0-9] client\(s\) \(at most 5[0-9] at once\)", err), err
        # The closing line reports the per-client drops.  Whether the never-reading client
        # has reached the slow threshold (view.server.BACKLOGGED queued in the kernel) by the
        # end depends on how fast the run went (a quiet machine's 1.2 s run may not get
        # there), so which client is slow is asserted where the test sets the pace:
        # tests/view/test_view_server.py::test_a_client_that_never_reads_is_counted_slow_and_a_reader_is_not.
        assert re.search(r"dropped per slow client: (none|\S+ [0-9]+)", err), err
        assert "Traceback" not in err, err
    finally:
        for c in keep:
            try:
                c.close()
            except Exception:  # noqa: BLE001 - a client we broke on purpose
                pass
        run.close()
    assert not wait_gone(list(run.seen)), f"orphans: {run.seen}"
    assert _without_wall(read_metrics(out)) == _without_wall(read_metrics(plain))


def test_sigkill_of_the_view_the_run_completes(tmp_path, plain):
    out = tmp_path / "out"
    with _watched("run", SCENARIO, "--out", str(out), "--no-plots", "--run-id", "fg-kill", "--foxglove", "0",
                  *LONGER, topics={FIELD, SCENE}) as (run, client):
        client.wait_for([FIELD], 2, timeout=90)
        pid = run.kid("view")
        os.kill(pid, signal.SIGKILL)
        assert run.wait(timeout=150) == 0, run.stderr()
        err = run.finish()
        assert client.closed.wait(10)
    assert re.search(rf"view process \(pid {pid}\) died with signal 9 \(SIGKILL\) at tick \d+ .*; "
                     r"the Foxglove view stopped; the run carries on without it", err), err
    assert _without_wall(read_metrics(out)) == _without_wall(read_metrics(plain))


def test_replay_streams_a_recording_to_foxglove(plain):
    with _watched("replay", str(plain / "run.mcap"), "--foxglove", "0", "--rate", "4", "--wait", "30",
                  "--linger", "1", "--no-keys") as (run, client):
        assert run.wait(timeout=120) == 0, run.stderr()
        err = run.finish()
    counts = check_views(client.got, "fg-plain", ROBOTS)
    for topic in (FIELD, SCENE, POLLUTION):
        stamps = [ns for ns, _ in client.got.messages[topic]]
        assert stamps == sorted(stamps), topic  # simulated-time order
    assert counts[FIELD] >= 35, counts  # 40 ticks; the first may go before the subscription lands
    assert "diffmas replay: served" in err, err


def test_view_joins_a_run_launched_elsewhere(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        router_port = s.getsockname()[1]
    endpoint = f"tcp/127.0.0.1:{router_port}"
    run = RunWatch("run", SCENARIO, "--out", str(tmp_path / "out"), "--no-plots", "--run-id", "fg-join",
                   "--listen", endpoint, *LONGER)
    view = None
    client = None
    try:
        run.wait_line("; running", timeout=90)
        view = RunWatch("view", "--connect", endpoint, "--run-id", "fg-join", "--foxglove", "0", "--deadline", "120")
        client = FoxgloveClient(_url(view), {FIELD, SCENE})
        client.wait_for([FIELD, SCENE], 3, timeout=90)
        assert view.wait(timeout=120) == 0, view.stderr()  # it ends at the plant's Done
        assert run.wait(timeout=120) == 0, run.stderr()
        assert re.search(r"diffmas view: served .* 0 lost", view.finish()), view.stderr()
        last = json.loads(client.got.messages[SCENE][-1][1])
        robots = [e for e in last["entities"] if e["id"] == "robots"]
        assert robots and len(robots[0]["spheres"]) == ROBOTS
    finally:
        if client is not None:
            client.close()
        for w in (view, run):
            if w is not None:
                w.close()


def test_a_port_in_use_is_refused_before_anything_starts(tmp_path, plain):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        t0 = time.monotonic()
        r = run_cli("run", SCENARIO, "--out", str(tmp_path / "out"), "--foxglove", str(port), timeout=60)
        assert r.returncode == 2, r.stderr
        assert f"port {port} is in use" in r.stderr and "forked" not in r.stderr, r.stderr
        assert not (tmp_path / "out" / "metrics.json").exists()
        r = run_cli("replay", str(plain / "run.mcap"), "--foxglove", f"127.0.0.1:{port}", timeout=60)
        assert r.returncode == 2 and f"port {port} is in use" in r.stderr, r.stderr
        r = run_cli("view", "--run-id", "x", "--foxglove", str(port), timeout=60)
        assert r.returncode == 2 and f"port {port} is in use" in r.stderr, r.stderr
        print(f"three refusals in {time.monotonic() - t0:.1f} s")
    for bad, why in (("70000", "outside 0..65535"), ("abc", "is not a number"),
                     ("10.255.255.1:8765", "not an address of this machine")):
        r = run_cli("run", SCENARIO, "--foxglove", bad, timeout=60)
        assert r.returncode == 2 and why in r.stderr, r.stderr


def _unprivileged() -> list[str]:
    """A command prefix that runs without the right to bind ports below 1024 (root keeps
    it unless the capability is dropped), or skip."""
    start = Path("/proc/sys/net/ipv4/ip_unprivileged_port_start")
    if start.exists() and int(start.read_text()) <= 80:
        pytest.skip("every port is unprivileged on this machine")
    if os.geteuid() != 0:
        return []
    if shutil.which("setpriv") is None:
        pytest.skip("root, and no setpriv to drop CAP_NET_BIND_SERVICE")
    return ["setpriv", "--bounding-set=-net_bind_service", "--inh-caps=-net_bind_service",
            "--ambient-caps=-net_bind_service"]


def test_a_port_not_permitted_is_refused_before_anything_starts(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([*_unprivileged(), sys.executable, "-m", "diffmas", "run", SCENARIO, "--out",
                        str(tmp_path / "out"), "--foxglove", "80"], capture_output=True, text=True, timeout=60,
                       env=env)
    assert r.returncode == 2, r.stderr
    assert "--foxglove 127.0.0.1:80: port 80 is not permitted" in r.stderr and "forked" not in r.stderr, r.stderr
