"""`diffmas replay --rate` reaches the replay: a real replay process over Zenoh on loopback,
paced at rate 2 and at rate 0.5, timed on this test's clock.

The recording is the session's in-memory one (``memrec``: 2 s of simulated time, 0.0 to
2.0 s).  The replay paces each message from one start (recorder.replay.play: lateness does
not add up), so from the first message received to the last takes span / rate: 1 s at rate
2, 4 s at rate 0.5, each within the machine's slack (conftest.SLACK_S) either way, the
first message received late or the last.  A replay that ignored ``--rate`` (rate 1: 2 s
both) is 1 s off at rate 2 and 2 s off at rate 0.5: four and eight times the slack.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from diffmas.bus.zconfig import free_port, zenoh_config
from tests.helpers import SLACK_S, run_cli
from tests.recorder.memrec_fixture import MemoryRecording, memrec  # noqa: F401

pytestmark = pytest.mark.integration

def _replay_wall(path: Path, rate: float, n_messages: int) -> float:
    """Replay ``path`` at ``rate`` to a loopback router of this test's; the wall seconds
    from the first message received to the last."""
    import zenoh

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = zenoh.open(zenoh_config("router", listen=[endpoint]))
    lock, when = threading.Lock(), []

    def on(sample: zenoh.Sample) -> None:
        now = time.monotonic()
        with lock:
            when.append(now)

    sub = session.declare_subscriber("**", on)
    try:
        began = time.monotonic()
        proc = run_cli("replay", str(path), "--connect", endpoint, "--rate", str(rate), "--wait", "20",
                       "--linger", "0.5", "--quiet", timeout=60)
        took = time.monotonic() - began
        assert proc.returncode == 0, proc.stderr
        end = time.monotonic() + 10
        while time.monotonic() < end:
            with lock:
                if len(when) >= n_messages:
                    break
            time.sleep(0.01)
        with lock:
            assert len(when) == n_messages, (len(when), n_messages)
            wall = when[-1] - when[0]
        assert took >= wall  # the process cannot end before its last message left
        return wall
    finally:
        sub.undeclare()
        session.close()


def test_replay_rate_scales_the_wall_time(memrec: MemoryRecording):  # noqa: F811 - the fixture
    from diffmas.recorder.reader import open_recording
    from diffmas.recorder.replay import plan

    items = plan(open_recording(str(memrec.path)), topics=None, exclude=None, start=None, end=None, remap=None)
    span = items[-1].t - items[0].t
    assert span == pytest.approx(2.0)
    walls = {rate: _replay_wall(memrec.path, rate, len(items)) for rate in (2.0, 0.5)}
    print("replay walls (s), by rate:", walls)
    off = {rate: wall for rate, wall in walls.items() if not span / rate - SLACK_S <= wall <= span / rate + SLACK_S}
    assert not off, f"replay walls (s) by rate, want span / rate ± {SLACK_S}, off at rate(s) {sorted(off)}: {walls}"
