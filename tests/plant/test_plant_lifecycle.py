"""plant.lifecycle and the node's run through it: waiting → running → finished, nothing else."""

from __future__ import annotations

import numpy as np
import pytest

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import Command, Start
from diffmas.bus.transport import MemoryBus, MemoryHub
from diffmas.plant.lifecycle import ALLOWED, Lifecycle, LifecycleError, Phase
from diffmas.plant.node import PlantNode, Schedule
from diffmas.plant.scheduling import Lockstep, Realtime
from diffmas.plant.world import PlantParams
from diffmas.runs.assembly import assemble
from diffmas.runs.inprocess import run_inprocess
from diffmas.scenario.root import load_scenario
from tests.handshake import join
from tests.helpers import PAPER


def test_the_allowed_transitions_are_the_run_in_order():
    life = Lifecycle()
    assert life.waiting and life.history == [Phase.WAITING]
    life.to(Phase.RUNNING)
    assert life.running
    life.to(Phase.FINISHED)
    assert life.finished and life.history == [Phase.WAITING, Phase.RUNNING, Phase.FINISHED]


@pytest.mark.parametrize("path", [
    (Phase.FINISHED,), (Phase.WAITING,), (Phase.RUNNING, Phase.WAITING), (Phase.RUNNING, Phase.RUNNING),
    (Phase.RUNNING, Phase.FINISHED, Phase.RUNNING), (Phase.RUNNING, Phase.FINISHED, Phase.FINISHED),
])
def test_an_illegal_transition_raises_and_changes_nothing(path):
    life = Lifecycle()
    *legal, bad = path
    for p in legal:
        life.to(p)
    before = (life.phase, list(life.history))
    with pytest.raises(LifecycleError, match=f"{life.phase.value} → {bad.value}"):
        life.to(bad)
    assert (life.phase, life.history) == before


def test_every_phase_has_its_successors_listed():
    assert set(ALLOWED) == set(Phase)
    assert ALLOWED[Phase.FINISHED] == frozenset()


def _cmd(tick: int, agent: int = 0) -> bytes:
    return codec.encode(Command(tick=tick, t=0.0, agent=agent, acceleration=(0.0, 0.0), spray=0.0, target=(0.5, 0.5),
                                cell_size=0, heard=0, known=(), known_seq=()))


def test_a_lockstep_run_goes_through_the_phases_in_order():
    s = load_scenario(PAPER / "grouping-2x2-mobile.toml", ["duration=1.0"])
    a = assemble(s)
    keys, hub = Keys("life"), MemoryHub()
    nodes: list[PlantNode] = []
    sent: list[tuple[str, Phase]] = []
    """(key, the plant's phase as it published on it)."""
    watch = MemoryBus(hub)

    def install(plant: PlantNode) -> None:
        nodes.append(plant)
        assert plant.lifecycle.history == [Phase.WAITING] and not plant.started
        assert isinstance(plant.scheduling, Lockstep)
        publish = plant.bus.publish

        def spy(key: str, payload: bytes, t: float | None = None) -> None:
            sent.append((key, plant.lifecycle.phase))
            publish(key, payload, t)

        plant.bus.publish = spy  # type: ignore[method-assign]
        watch.publish(keys.cmd(0), _cmd(0))  # before the start: refused, counted

    run_inprocess(a, "life", hub=hub, install_plant=install)
    plant = nodes[0]
    assert plant.lifecycle.history == [Phase.WAITING, Phase.RUNNING, Phase.FINISHED]
    assert plant.started and plant.finished
    assert [k for k, _ in sent].count(keys.tick) == len(plant.ticks) == 3
    assert sent[-1] == (keys.done, Phase.FINISHED)
    cut = next(i for i, (_k, ph) in enumerate(sent) if ph is Phase.FINISHED)
    welcomes = {keys.welcome(i) for i in range(a.n_agents)}
    # Waiting, it only answers Hellos, and tells robot 0 why its early command was refused.
    assert {k for k, ph in sent[:cut] if ph is Phase.WAITING} == welcomes | {keys.notice(0)}
    assert {ph for k, ph in sent[:cut] if k not in welcomes | {keys.notice(0)}} == {Phase.RUNNING}
    assert {k for k, _ in sent[:cut]} >= {keys.tick, keys.status, keys.diag_comm, keys.agent_tick(0)}
    assert keys.tick not in {k for k, _ in sent[cut:]}
    refused = plant.rejects.total
    assert refused == 1  # the early command; every agent command of the run was taken
    watch.publish(keys.cmd(0), _cmd(len(plant.ticks)))  # after Done: refused too
    hub.run()
    assert plant.rejects.total == refused + 1 and plant.lifecycle.finished


def test_a_realtime_run_goes_through_the_phases_in_order():
    keys, hub = Keys("rt"), MemoryHub()
    node = PlantNode(MemoryBus(hub), keys, PlantParams(), np.array([[0.5, 0.5]]), Schedule(30, 10, 10),
                     realtime=True, rate=1.0)
    assert isinstance(node.scheduling, Realtime) and node.poll_interval == pytest.approx(0.005)
    node.poll(1.0)  # waiting: the clock does not start
    assert node.lifecycle.waiting and node.core.step == 0
    bus = join(hub, keys, [0])
    bus.publish(keys.start, codec.encode(Start(expect=("agent/0",), wall_time=0.0)))
    hub.run()
    assert node.lifecycle.running
    node.poll(10.0)
    node.poll(10.0 + 15 * 0.002)
    assert node.tick == 0 and node.lifecycle.running
    node.poll(10.0 + 31 * 0.002)
    assert node.lifecycle.history == [Phase.WAITING, Phase.RUNNING, Phase.FINISHED] and node.core.step == 30
    node.poll(20.0)  # finished: nothing moves
    assert node.core.step == 30 and node.lifecycle.finished
