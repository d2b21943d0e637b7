"""Collects what the plant reports (status chunks, the final Done) into a run result,
and every node's report of the payloads it refused (``diag/rejected``)."""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, fields

from diffmas.bus.completion import plant_complete, reporting_nodes
from diffmas.bus.keys import Keys
from diffmas.bus.messages import Done, ObstacleFrame, Rejected, Status
from diffmas.bus.rejects import Rejects
from diffmas.bus.transport import Bus


@dataclass
class RunResult:
    t: list[float] = field(default_factory=list)
    P: list[float] = field(default_factory=list)
    traj_t: list[float] = field(default_factory=list)
    positions: list[tuple[tuple[float, float], ...]] = field(default_factory=list)
    sprayed: float = 0.0
    overdose: float = 0.0
    done: Done | None = None
    tick: int = -1
    """The control tick of the latest status."""
    rejected_by_kind: dict[str, int] = field(default_factory=dict)
    """What the collector itself refused, per key kind."""
    reports: dict[str, Rejected] = field(default_factory=dict)
    """Node ("agent/3") → its report of what it refused (sent as its part of the run ends)."""
    obstacle_frames: list[ObstacleFrame] = field(default_factory=list)
    """Every ``plant/obstacles`` frame, in tick order once complete."""

    @property
    def rejected(self) -> int:
        return sum(self.rejected_by_kind.values())

    @property
    def complete(self) -> bool:
        """Done has arrived and so has every status sample and obstacle frame it counts
        (:func:`diffmas.bus.completion.plant_complete`)."""
        return plant_complete(self.done, len(self.t), len(self.obstacle_frames))

    def snapshot(self) -> RunResult:
        """A copy whose lists and dicts are its own (the samples in them are shared: none
        is ever changed once stored), for reading while handlers go on filling this one."""
        snap = copy.copy(self)
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, (list, dict)):
                setattr(snap, f.name, value.copy())
        return snap

    def unreported(self, n_agents: int) -> list[str]:
        """The plant and the live agents whose ``diag/rejected`` report has not arrived
        (each sends it as its part of the run ends; the dead send none)."""
        return [w for w in reporting_nodes(range(n_agents), self.done) if w not in self.reports]


class Collector:
    """Subscribes to the plant's status and done messages of one run."""

    def __init__(self, bus: Bus, keys: Keys) -> None:
        self.result = RunResult()
        self.rejects = Rejects(keys, "launcher/0")
        self.rejects.by_kind = self.result.rejected_by_kind  # one table, read by the metrics
        bus.subscribe(keys.status, self._on_status)
        bus.subscribe(keys.done, self._on_done)
        bus.subscribe(keys.rejected, self._on_report)
        bus.subscribe(keys.obstacles, self._on_obstacles)

    def _on_status(self, key: str, payload: bytes) -> None:
        st = self.rejects.decode(Status, key, payload)
        if st is None:
            return
        r = self.result
        r.tick = st.tick
        r.t.extend(st.t)
        r.P.extend(st.P)
        r.traj_t.extend(st.traj_t)
        r.positions.extend(st.positions)
        r.sprayed = st.sprayed
        r.overdose = st.overdose

    def _on_done(self, key: str, payload: bytes) -> None:
        done = self.rejects.decode(Done, key, payload)
        if done is not None and self.result.done is None:
            self.result.done = done

    def _on_report(self, key: str, payload: bytes) -> None:
        rep = self.rejects.decode(Rejected, key, payload)
        if rep is not None:
            self.result.reports[rep.node] = rep

    def _on_obstacles(self, key: str, payload: bytes) -> None:
        frame = self.rejects.decode(ObstacleFrame, key, payload)
        if frame is None:
            return
        frames = self.result.obstacle_frames
        frames.append(frame)
        if len(frames) > 1 and frames[-2].tick > frame.tick:
            frames.sort(key=lambda f: f.tick)
