"""Collects what the plant reports (status chunks, the final Done) into a run result."""

from __future__ import annotations

from dataclasses import dataclass, field

from bus import codec
from bus.keys import Keys
from bus.messages import Done, ObstacleFrame, Status
from bus.transport import Bus


@dataclass
class RunResult:
    t: list[float] = field(default_factory=list)
    P: list[float] = field(default_factory=list)
    traj_t: list[float] = field(default_factory=list)
    positions: list[tuple[tuple[float, float], ...]] = field(default_factory=list)
    sprayed: float = 0.0
    overdose: float = 0.0
    done: Done | None = None
    rejected: int = 0
    obstacle_frames: list[ObstacleFrame] = field(default_factory=list)
    """Every ``plant/obstacles`` frame, in tick order once complete."""

    @property
    def complete(self) -> bool:
        """Done has arrived and so has every status sample and obstacle frame it counts."""
        return (self.done is not None and len(self.t) >= self.done.samples
                and len(self.obstacle_frames) >= self.done.obstacle_frames)


class Collector:
    """Subscribes to the plant's status and done messages of one run."""

    def __init__(self, bus: Bus, keys: Keys) -> None:
        self.result = RunResult()
        self._next_tick = 0
        bus.subscribe(keys.status, self._on_status)
        bus.subscribe(keys.done, self._on_done)
        bus.subscribe(keys.obstacles, self._on_obstacles)

    def _on_status(self, key: str, payload: bytes) -> None:
        try:
            st = codec.decode(Status, payload)
        except codec.MessageError:
            self.result.rejected += 1
            return
        r = self.result
        r.t.extend(st.t)
        r.P.extend(st.P)
        r.traj_t.extend(st.traj_t)
        r.positions.extend(st.positions)
        r.sprayed = st.sprayed
        r.overdose = st.overdose

    def _on_done(self, key: str, payload: bytes) -> None:
        try:
            self.result.done = codec.decode(Done, payload)
        except codec.MessageError:
            self.result.rejected += 1

    def _on_obstacles(self, key: str, payload: bytes) -> None:
        try:
            frame = codec.decode(ObstacleFrame, payload)
        except codec.MessageError:
            self.result.rejected += 1
            return
        frames = self.result.obstacle_frames
        frames.append(frame)
        if len(frames) > 1 and frames[-2].tick > frame.tick:
            frames.sort(key=lambda f: f.tick)
