"""One completion rule (diffmas.bus.completion) for the recorder and the launcher's collector."""

from __future__ import annotations

from pathlib import Path

from diffmas.bus import codec
from diffmas.bus.completion import plant_complete, reporting_nodes
from diffmas.bus.keys import Keys
from diffmas.bus.messages import Done, Rejected, Status
from diffmas.bus.transport import MemoryBus, MemoryHub
from diffmas.recorder.messages import RunInfo
from diffmas.recorder.node import RecorderNode
from diffmas.runs.collector import Collector

KEYS = Keys("done-rule")


def _done(samples: int, frames: int = 0, dropped: dict[str, int] | None = None) -> Done:
    return Done(t=1.0, ticks=3, dropped=dropped or {}, rejected=0, samples=samples, obstacle_frames=frames)


def _status(tick: int, ts: tuple[float, ...]) -> bytes:
    return codec.encode(Status(tick=tick, t=ts, P=tuple(0.0 for _ in ts), traj_t=(), positions=(), sprayed=0.0,
                               overdose=0.0))


def test_the_plant_is_complete_once_done_and_every_sample_and_frame_it_counts_are_in():
    assert not plant_complete(None, 10, 10)
    assert not plant_complete(_done(3), 2)
    assert plant_complete(_done(3), 3) and plant_complete(_done(3), 4)
    assert not plant_complete(_done(3, frames=2), 3, 1)
    assert plant_complete(_done(3, frames=2), 3, 2)
    assert plant_complete(_done(3, frames=2), 3)  # frames not counted: not asked for


def test_the_reports_awaited_are_the_plants_and_every_agent_not_dropped():
    assert reporting_nodes(range(3), None) == ["plant/0", "agent/0", "agent/1", "agent/2"]
    assert reporting_nodes(range(3), _done(0, dropped={"1": 4})) == ["plant/0", "agent/0", "agent/2"]
    assert reporting_nodes(["0", "1"], _done(0, dropped={"0": 1})) == ["plant/0", "agent/1"]


def test_recorder_and_collector_agree_message_by_message(tmp_path: Path):
    hub = MemoryHub()
    rec = RecorderNode(MemoryBus(hub), KEYS, tmp_path / "run.mcap", views=False)
    collector = Collector(MemoryBus(hub), KEYS)
    plant = MemoryBus(hub)

    def send(key: str, payload: bytes) -> tuple[bool, bool]:
        plant.publish(key, payload)
        hub.run()
        rec.poll(0.0)
        return rec.complete, collector.result.complete

    try:
        # Done first (delivery across keys is not ordered), then the samples it counts.
        assert send(KEYS.done, codec.encode(_done(3, dropped={"1": 2}))) == (False, False)
        assert send(KEYS.status, _status(0, (0.1, 0.2))) == (False, False)
        assert send(KEYS.status, _status(1, (0.3,))) == (True, True)
        # Under `diffmas run` the recorder also waits for the report of every node that lived.
        info = RunInfo(agent_processes=3, wall={"total": 1.0}, agent_pids={"0": 10, "1": 11, "2": 12})
        assert send(KEYS.diag("run"), codec.encode(info)) == (False, True)
        assert collector.result.unreported(3) == ["plant/0", "agent/0", "agent/2"]
        for node in ("plant/0", "agent/0"):
            assert send(KEYS.rejected, codec.encode(Rejected(node=node, total=0))) == (False, True)
        assert send(KEYS.rejected, codec.encode(Rejected(node="agent/2", total=0))) == (True, True)
        assert collector.result.unreported(3) == []
    finally:
        rec.close()
