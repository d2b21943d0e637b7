"""The diffmas program cannot hang in interpreter shutdown after its verb has returned."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

from tests.helpers import ROOT, SLACK_S


def test_a_thread_that_never_ends_cannot_hold_the_process_past_the_grace():
    # A non-daemon thread blocked forever is what zenoh-python's callback threads can be
    # at exit; without the watchdog this child would never end (the timeout would fire).
    code = textwrap.dedent("""
        import threading
        from diffmas.cli import main as cli
        threading.Thread(target=threading.Event().wait, daemon=False).start()
        cli.exit_within(0.5, 7)
    """)
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    took = time.monotonic() - t0
    assert r.returncode == 7, r.stderr
    assert "shutdown took over 0.5 s; exiting" in r.stderr
    assert took < 0.5 + 10 + SLACK_S  # the interpreter's start-up and imports, then the grace


def test_a_normal_exit_is_not_delayed_by_the_watchdog():
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "diffmas", "--help"], cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and "usage: diffmas" in r.stdout
    assert "shutdown took over" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "diffmas", "run", "no-such-file.toml"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "no-such-file.toml" in r.stderr
    assert time.monotonic() - t0 < 20  # far below two graces: the watchdog never waited
