"""5,000 malformed payloads published into a live run's topics (issue 7, item 3).

The run must end exactly as a clean run (same metrics), and every node must count what
it refused: its report in ``metrics.json`` → ``rejected`` equals, per node, the number
of injected payloads on the keys it subscribes to.  Over the in-memory bus (fast, exact
by construction) and over real processes, with the payloads sent by a separate process.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import msgspec
import pytest
from mcap.reader import make_reader

from diffmas.bus.keys import Keys
from diffmas.bus.transport import MemoryBus, MemoryHub
from diffmas.bus.zconfig import loopback_endpoint
from diffmas.report.metrics import rejected_metrics
from diffmas.runs.assembly import assemble
from diffmas.runs.inprocess import run_inprocess
from diffmas.scenario.root import load_scenario
from tests.helpers import PAPER, ROOT, comparable, read_metrics, run_cli
from tests.integration.runwatch import LineReader
from tests.malformed import expected_rejects, malformed

pytestmark = pytest.mark.integration

SCENARIO = PAPER / "grouping-2x2-mobile.toml"
N = 4


def test_inprocess_run_with_malformed_payloads_equals_the_clean_run():
    a = assemble(load_scenario(SCENARIO))
    clean = run_inprocess(a, "junk")
    keys = Keys("junk")
    junk = malformed(keys, N, 23, 841)
    hub = MemoryHub()
    injector = MemoryBus(hub)
    sent = []

    def at_first_tick(key: str, payload: bytes) -> None:  # every node is subscribed by now
        if not sent:
            sent.append(True)
            for k, p in junk:
                injector.publish(k, p)

    injector.subscribe(keys.tick, at_first_tick)
    dirty = run_inprocess(a, "junk", hub=hub)
    assert dirty.t == clean.t and dirty.P == clean.P and dirty.positions == clean.positions
    assert msgspec.structs.replace(dirty.done, rejected=0) == clean.done
    got = {node: r["total"] for node, r in rejected_metrics(dirty).items()}
    assert got == expected_rejects(keys, junk, N, runner=False)
    assert all(r["total"] == 0 for r in rejected_metrics(clean).values())


@pytest.mark.timeout(600)  # two 20 s runs, analyze and openloop: longer than the default under load
def test_process_run_with_malformed_payloads_from_another_process(tmp_path):
    args = ["--quiet", "--no-plots", "--set", "duration=20.0"]
    clean = run_cli("run", str(SCENARIO), "--out", str(tmp_path / "clean"), *args, timeout=180)
    assert clean.returncode == 0, clean.stderr
    endpoint, run_id = loopback_endpoint(), "junk-run"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    inj_log = open(tmp_path / "injector.log", "w")
    inj = subprocess.Popen([sys.executable, "-m", "tests.integration.inject_malformed", "--connect", endpoint, "--run-id", run_id,
                            "--agents", str(N), "--ticks", "98", "--timeout", "120"],
                           env=env, stdout=subprocess.PIPE, stderr=inj_log, text=True)
    run = None
    try:
        assert inj.stdout is not None
        inj_lines = LineReader(inj.stdout)  # every read of the child's pipe bounded
        assert "connecting" in inj_lines.line(timeout=60)  # it connects as soon as the router listens
        run = subprocess.Popen([sys.executable, "-m", "diffmas", "run", str(SCENARIO), "--out", str(tmp_path / "dirty"),
                                "--listen", endpoint, "--run-id", run_id, *args],
                               env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        _, run_err = run.communicate(timeout=240)
        inj.wait(timeout=60)
        inj_out = inj_lines.rest(timeout=10)
    finally:
        for p in (run, inj):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(timeout=10)
        inj_log.close()
    inj_err = (tmp_path / "injector.log").read_text()
    assert run.returncode == 0, run_err
    assert inj.returncode == 0, inj_err
    report = json.loads(inj_out.strip().splitlines()[-1])
    assert report["published"] == 5000 and report["done"]
    # The counts below are exact only if the payloads were all in before the run ended.
    assert report["ticks_after"] >= 5, f"the run ended too soon after the injection: {report}"
    m_clean, m_dirty = read_metrics(tmp_path / "clean"), read_metrics(tmp_path / "dirty")
    assert comparable(m_dirty) == comparable(m_clean)
    keys = Keys(run_id)
    junk = malformed(keys, N, 98, 841)
    got = {node: r["total"] for node, r in m_dirty["rejected"].items()}
    assert got == expected_rejects(keys, junk, N, runner=True)
    assert m_dirty["rejected_messages"] == sum(got.values())
    assert m_clean["rejected_messages"] == 0
    # The recorder kept every injected payload, and its gap count is untouched.
    with open(tmp_path / "dirty" / "run.mcap", "rb") as f:
        reader = make_reader(f)
        meta = {r.name: dict(r.metadata) for r in reader.iter_metadata()}
    rec = {k: json.loads(v) if v[:1] in "[{" else v for k, v in meta["diffmas.recorder"].items()}
    assert int(rec["gaps"]) == 0
    mine = [p for p in rec["publishers"] if p["publisher"] == report["pub_id"]]
    assert sum(p["received"] for p in mine) == 5000 and all(p["gaps"] == 0 for p in mine)
    # The attacked recording alone rebuilds the same metrics, refused payloads included.
    again = run_cli("analyze", str(tmp_path / "dirty" / "run.mcap"), "--out", str(tmp_path / "again"), timeout=120)
    assert again.returncode == 0, again.stderr
    m_again = read_metrics(tmp_path / "again")
    assert comparable(m_again) == comparable(m_dirty) and m_again["rejected"] == m_dirty["rejected"]
    # ... and the agents re-run open loop on it decide exactly as they did.
    ol = run_cli("openloop", str(tmp_path / "dirty" / "run.mcap"), timeout=120)
    assert ol.returncode == 0, ol.stdout + ol.stderr
