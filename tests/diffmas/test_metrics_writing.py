"""metrics.json is made fast without changing a byte: its trajectories are the same lists
as robot-by-robot appends make, and ``write_json`` writes exactly what
``json.dumps(data, indent=1)`` writes (NaN as ``NaN``, non-ASCII escaped, floats by repr)."""

from __future__ import annotations

import json
import math
import random

from diffmas.report.metrics import metrics_json, trajectories
from diffmas.report.output import write_json
from diffmas.runs.assembly import assemble
from diffmas.runs.inprocess import run_inprocess
from diffmas.scenario.root import load_scenario
from tests.helpers import PAPER


def appended(traj_t, positions, n_agents):
    """The reference: one append per sample and robot."""
    traj = {str(i): [] for i in range(n_agents)}
    for t, row in zip(traj_t, positions):
        for i, (x, y) in enumerate(row):
            traj[str(i)].append([t, x, y])
    return traj


def test_trajectories_are_the_appended_lists():
    rng = random.Random(3)
    specials = [math.nan, -0.0, 0.0, 1e-300, 1.5e20, math.inf]
    for n, samples in ((1, 1), (3, 7), (20, 50), (5, 0)):
        traj_t = [0.01 * k for k in range(samples)]
        positions = [tuple((rng.choice(specials) if rng.random() < 0.1 else rng.random(), rng.random())
                           for _ in range(n)) for _ in range(samples)]
        got, want = trajectories(traj_t, positions, n), appended(traj_t, positions, n)
        assert json.dumps(got) == json.dumps(want)  # NaN != NaN: compared as text
        assert list(got) == list(want)
    # More position rows than times, and rows of another length than N: as far as each goes.
    ragged = [((0.1, 0.2), (0.3, 0.4)), ((0.5, 0.6),), ((0.7, 0.8), (0.9, 1.0))]
    for traj_t in ([0.0, 0.1, 0.2], [0.0, 0.1]):
        assert trajectories(traj_t, ragged, 2) == appended(traj_t, ragged, 2)
    assert trajectories([0.0, 0.1], ragged[:1], 2) == appended([0.0, 0.1], ragged[:1], 2)


def test_metrics_json_file_is_byte_identical_to_json_indent(tmp_path):
    s = load_scenario(PAPER / "grouping-2x2-mobile.toml", [], None)
    metrics = metrics_json(run_inprocess(assemble(s)), s, agent_processes=1, wall={"sim": 0.5})
    assert len(metrics["trajectories"]["0"]) > 1
    write_json(tmp_path / "metrics.json", metrics)
    assert (tmp_path / "metrics.json").read_bytes() == json.dumps(metrics, indent=1).encode()
    # Not finite JSON (NaN, infinity) and non-ASCII text: still Python's own output.
    metrics["P_final"] = math.nan
    metrics["trajectories"]["0"][0][1] = -math.inf
    metrics["scenario"] = "grille-é"
    write_json(tmp_path / "odd.json", metrics)
    assert (tmp_path / "odd.json").read_bytes() == json.dumps(metrics, indent=1).encode()
    assert not list(tmp_path.glob("*.tmp"))
