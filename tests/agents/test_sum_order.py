"""The summation order of the built-in law's sums over a cell's sensors (docs/protocol.md,
Summation order), checked on a real run's messages.

The 4x4 paper scenario runs in-process; every robot's AgentTick (the readings it acted
on) and the Command it answered with (its cell, packed, and what it computed from it)
are taken off the bus.  From the wire alone, the cell's sums — Σ readings (the spray),
Σ w and Σ w·s (the target), w = max(reading, 0) — are computed three ways:

- a plain loop in increasing sensor order: within a relative 1e-12 of the built-in
  agent, and not the same bits at every tick;
- numpy's calls as the built-in law makes them (``numpy.add.reduce``, the matrix
  product ``w @ sensors``): the command's spray and target, bit for bit;
- numpy's pairwise summation written out as the page states it: ``numpy.add.reduce``'s
  sums, bit for bit.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import AgentTick, Command
from diffmas.runs.assembly import assemble
from diffmas.runs.inprocess import run_inprocess
from diffmas.scenario.root import load_scenario

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "paper" / "grouping-4x4-mobile.toml"
RTOL = 1e-12
"""The bound docs/protocol.md states between a plain loop and the built-in order."""


def loop_sum(values: list[float]) -> float:
    """Left to right, in the order given (increasing sensor index)."""
    total = 0.0
    for v in values:
        total += v
    return total


def pairwise_sum(values: list[float]) -> float:
    """numpy's pairwise summation of a contiguous float64 array, as docs/protocol.md spells
    it: fewer than 8 terms in a loop; up to 128 in 8 interleaved partial sums combined as
    ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7)), the remainder added after in order;
    more split at n2 = n // 2 rounded down to a multiple of 8, each half summed so."""
    n = len(values)
    if n < 8:
        return loop_sum(values)
    if n <= 128:
        r = values[:8]
        i = 8
        while i + 8 <= n:
            r = [r[j] + values[i + j] for j in range(8)]
            i += 8
        total = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
        for v in values[i:]:
            total += v
        return total
    n2 = n // 2
    n2 -= n2 % 8
    return pairwise_sum(values[:n2]) + pairwise_sum(values[n2:])


@pytest.fixture(scope="module")
def run() -> tuple[float, np.ndarray, list[tuple[AgentTick, Command]]]:
    """(spray gain, the (M, 2) sensor mesh, every (AgentTick, Command) of the run)."""
    s = load_scenario(SCENARIO)
    a = assemble(s)
    keys = Keys("sumorder")
    ticks: dict[tuple[int, int], AgentTick] = {}
    cmds: dict[tuple[int, int], Command] = {}

    def on_tick(key: str, payload: bytes) -> None:
        m = codec.decode(AgentTick, payload)
        ticks[(m.tick, m.agent)] = m

    def on_cmd(key: str, payload: bytes) -> None:
        c = codec.decode(Command, payload)
        cmds[(c.tick, c.agent)] = c

    run_inprocess(a, keys.run, taps=[(keys.all_agent_ticks, on_tick), (keys.all_cmds, on_cmd)])
    pairs = [(ticks[k], cmds[k]) for k in sorted(cmds)]
    assert len(pairs) == len(ticks) == a.n_agents * len(a.schedule.ticks()) > 300
    return s.agents.spray_gain, a.sensors_xy, pairs


def cell_of(cmd: Command, m2: int) -> np.ndarray:
    """The ascending sensor indices of the command's cell (numpy.packbits, big bit order)."""
    assert len(cmd.cell) == math.ceil(m2 / 8)
    bits = np.unpackbits(np.frombuffer(cmd.cell, dtype=np.uint8))
    assert not bits[m2:].any()  # the last byte is padded with zeros
    idx = np.flatnonzero(bits[:m2])
    assert len(idx) == cmd.cell_size > 0
    return idx


def test_a_plain_loop_in_sensor_order_agrees_within_1e_12_but_not_bit_for_bit(run):
    gain, sensors, pairs = run
    worst, differ = 0.0, 0
    for msg, cmd in pairs:
        idx = cell_of(cmd, len(sensors))
        inside = msg.readings()[idx].tolist()
        w = [max(v, 0.0) for v in inside]
        xy = sensors[idx].tolist()
        total, wsum = loop_sum(inside), loop_sum(w)
        mx, my = loop_sum([wi * s[0] for wi, s in zip(w, xy)]), loop_sum([wi * s[1] for wi, s in zip(w, xy)])
        spray = gain * max(total / len(idx), 0.0)
        target = (mx / wsum, my / wsum)
        for got, built_in in ((total, float(np.add.reduce(msg.readings()[idx]))), (spray, cmd.spray),
                              (target[0], cmd.target[0]), (target[1], cmd.target[1])):
            assert math.isclose(got, built_in, rel_tol=RTOL, abs_tol=0.0), (msg.tick, msg.agent, got, built_in)
            worst = max(worst, abs(got - built_in) / abs(built_in))
        differ += (spray, target) != (cmd.spray, cmd.target)
    # Not the same bits: that is why bit-for-bit equality needs the built-in order.
    assert differ > 0 and worst > 0.0


def test_numpy_order_reproduces_the_built_in_command_bit_for_bit(run):
    gain, sensors, pairs = run
    for msg, cmd in pairs:
        idx = cell_of(cmd, len(sensors))
        inside = msg.readings()[idx]
        w = np.maximum(inside, 0.0)
        wsum = float(np.add.reduce(w))
        spray = gain * max(float(np.add.reduce(inside)) / len(idx), 0.0)
        target = tuple(c / wsum for c in (w @ sensors[idx]).tolist())
        assert (spray, target) == (cmd.spray, cmd.target), (msg.tick, msg.agent)
        # numpy.add.reduce is the pairwise summation the page writes out.
        assert pairwise_sum(inside.tolist()) == float(np.add.reduce(inside))
        assert pairwise_sum(w.tolist()) == wsum
        assert msg.t == cmd.t  # the command echoes its tick's time


def test_the_pairwise_order_as_written_is_numpys_for_every_length():
    rng = np.random.default_rng(7)
    for n in [*range(0, 300), 511, 512, 513, 841, 1000, 1024, 4095]:
        x = rng.standard_normal(n) * 10.0 ** rng.integers(-6, 6, n)
        assert pairwise_sum(x.tolist()) == float(np.add.reduce(x)), n
