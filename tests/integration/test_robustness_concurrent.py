"""Two runs at once with different run ids (issue 7, item 3): no cross-talk, each equals its solo run.

Over real processes the two `diffmas run` share the machine (ports, process groups,
output files); over the in-memory bus they share one medium, so only the run prefix
(bus/keys.py) keeps them apart.  Metrics must be identical to the solo runs' except wall times.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from mcap.reader import make_reader

from diffmas.bus.transport import MemoryBus, MemoryHub
from diffmas.runs.assembly import assemble
from diffmas.runs.inprocess import run_inprocess
from diffmas.scenario.root import load_scenario
from tests.helpers import PAPER, ROOT, comparable, read_metrics, run_cli

pytestmark = pytest.mark.integration

# Different groupings and seeds: a message of one run acted on by the other would show.
RUNS = {"ra": ("grouping-2x2-mobile.toml", ["--seed", "3"]), "rb": ("grouping-3x3-mobile.toml", ["--seed", "4"])}
SHORT = "duration=2.0"  # 8 control ticks: enough to show any cross-talk


def test_two_inprocess_runs_on_one_bus_do_not_cross_talk():
    a = assemble(load_scenario(PAPER / RUNS["ra"][0], [SHORT], seed=3))
    b = assemble(load_scenario(PAPER / RUNS["rb"][0], [SHORT], seed=4))
    solo_a, solo_b = run_inprocess(a, "ra"), run_inprocess(b, "rb")
    hub = MemoryHub()
    both: dict[str, object] = {}

    def start_b(key: str, payload: bytes) -> None:
        # At run A's first tick, start run B on the same hub: B's loop then delivers the
        # messages of both runs, interleaved, until both are done.  A's later ticks arrive
        # inside that loop, so B is marked started before it runs, not when it returns.
        if "started" not in both:
            both["started"] = True
            both["rb"] = run_inprocess(b, "rb", hub=hub)

    MemoryBus(hub).subscribe("diffmas/ra/clock/tick", start_b)
    both["ra"] = run_inprocess(a, "ra", hub=hub)
    for name, solo in (("ra", solo_a), ("rb", solo_b)):
        got = both[name]
        assert got.t == solo.t and got.P == solo.P and got.positions == solo.positions and got.done == solo.done
        assert got.rejected == 0


def _run(name: str, out, *extra: str) -> list[str]:
    scenario, args = RUNS[name]
    return [sys.executable, "-m", "diffmas", "run", str(PAPER / scenario), *args, "--out", str(out),
            "--run-id", name, "--quiet", "--no-plots", "--set", SHORT, *extra]


def test_two_process_runs_at_once_each_equal_their_solo_run(tmp_path):
    solo = {}
    for name in RUNS:
        proc = run_cli(*_run(name, tmp_path / f"solo-{name}")[3:], timeout=180)
        assert proc.returncode == 0, proc.stderr
        solo[name] = read_metrics(tmp_path / f"solo-{name}")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    procs = {name: subprocess.Popen(_run(name, tmp_path / f"both-{name}"), env=env, stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True) for name in RUNS}
    try:
        errs = {name: p.communicate(timeout=240)[1] for name, p in procs.items()}
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)
    for name, p in procs.items():
        assert p.returncode == 0, errs[name]
        both = read_metrics(tmp_path / f"both-{name}")
        assert comparable(both) == comparable(solo[name])
        with open(tmp_path / f"both-{name}" / "run.mcap", "rb") as f:
            topics = {ch.topic for ch in make_reader(f).get_summary().channels.values()}
        bus_topics = {t for t in topics if t.startswith("diffmas/")}
        assert bus_topics and all(t.startswith(f"diffmas/{name}/") for t in bus_topics), sorted(bus_topics)[:5]
