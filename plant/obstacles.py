"""Obstacles as world objects: shapes, motion, and the ground-truth safety monitor (docs/model.md, Obstacles).

Pure (numpy only; time is an argument).  Lengths in domain lengths, times in simulated
seconds, velocities in lengths/s, angles in degrees (counter-clockwise).

- Shapes: a circle, or a polygon in the obstacle's body frame (centred on its
  reference point): rectangle, chamfered rectangle (corners cut at 45°), any simple
  polygon.  Rotation by a fixed heading ``angle`` (the body does not turn as it moves).
- Motion: static; constant velocity from a start time; along waypoints at a constant
  speed, stopping at the last one or looping back to the first.  The state at time t
  (position, velocity) is a pure function of t.
- :class:`SafetyMonitor`: each plant step, clearances robot disc ↔ obstacle and robot ↔
  robot, contact events (collisions), and time robots spend in forbidden zones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from diffmas.world.shapes import Nearest, shape_nearest

ShapeKind = Literal["circle", "polygon"]


@dataclass(frozen=True)
class Shape:
    """A circle (``radius``) or a polygon (``vertices`` (V, 2), body frame)."""

    kind: ShapeKind
    radius: float = 0.0
    vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


def circle(radius: float) -> Shape:
    return Shape("circle", radius=float(radius))


def rectangle(width: float, height: float) -> Shape:
    """Axis-aligned in the body frame, centred on the reference point."""
    w, h = width / 2.0, height / 2.0
    return Shape("polygon", vertices=np.array([[-w, -h], [w, -h], [w, h], [-w, h]]))


def chamfered_rectangle(width: float, height: float, chamfer: float) -> Shape:
    """A rectangle with each corner cut by a 45° chamfer of leg ``chamfer`` (< half the shorter side)."""
    w, h, c = width / 2.0, height / 2.0, chamfer
    return Shape("polygon", vertices=np.array([
        [-w + c, -h], [w - c, -h], [w, -h + c], [w, h - c], [w - c, h], [-w + c, h], [-w, h - c], [-w, -h + c]]))


def polygon(vertices: np.ndarray) -> Shape:
    return Shape("polygon", vertices=np.asarray(vertices, dtype=float).reshape(-1, 2))


@dataclass(frozen=True)
class Motion:
    """Where the reference point is at time t.

    ``path`` (W, 2): W = 1 is static (or constant velocity if ``velocity`` is set);
    W ≥ 2 is waypoints followed at ``speed`` from ``start``; ``loop`` closes the path.
    Before ``start`` the obstacle waits at the first point.
    """

    path: np.ndarray
    velocity: tuple[float, float] = (0.0, 0.0)
    speed: float = 0.0
    loop: bool = False
    start: float = 0.0

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(position (2,), velocity (2,)) at time ``t`` (s)."""
        p0 = self.path[0]
        tau = max(t - self.start, 0.0)
        moving = t >= self.start
        if len(self.path) == 1:
            v = np.asarray(self.velocity, dtype=float)
            return p0 + v * tau, (v if moving else np.zeros(2))
        pts = np.vstack([self.path, self.path[:1]]) if self.loop else self.path
        seg = np.diff(pts, axis=0)
        lens = np.hypot(seg[:, 0], seg[:, 1])
        total = float(lens.sum())
        if total <= 0.0 or self.speed <= 0.0:
            return p0.copy(), np.zeros(2)
        s = self.speed * tau
        if self.loop:
            s = math.fmod(s, total)
        elif s >= total:
            return pts[-1].copy(), np.zeros(2)
        cum = np.concatenate([[0.0], np.cumsum(lens)])
        k = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(lens) - 1))
        u = seg[k] / lens[k] if lens[k] > 0 else np.zeros(2)
        return pts[k] + u * (s - cum[k]), (u * self.speed if moving else np.zeros(2))

    @property
    def moves(self) -> bool:
        return bool(np.any(np.asarray(self.velocity) != 0.0)) or (len(self.path) > 1 and self.speed > 0.0)


@dataclass(frozen=True)
class Obstacle:
    """One obstacle: shape, heading, motion and risk coefficient n of the danger map."""

    ident: int
    shape: Shape
    motion: Motion
    angle: float = 0.0
    risk: float = 2.0

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position (2,), velocity (2,), world vertices (V, 2); empty for a circle) at ``t``."""
        pos, vel = self.motion.state(t)
        if self.shape.kind == "circle":
            return pos, vel, np.zeros((0, 2))
        a = math.radians(self.angle)
        rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        return pos, vel, self.shape.vertices @ rot.T + pos

    def nearest(self, t: float, points: np.ndarray) -> Nearest:
        pos, _, verts = self.pose(t)
        return shape_nearest(points, self.shape.kind, pos, self.shape.radius, verts)


@dataclass
class SafetyStats:
    """Ground-truth safety over a stretch of plant steps (one control tick, or a run)."""

    collisions: int = 0
    """New robot-disc ↔ obstacle contacts (a contact counts once, when it begins)."""
    robot_collisions: int = 0
    """New robot ↔ robot contacts (discs overlap)."""
    min_clearance: float = math.inf
    """Smallest robot-disc ↔ obstacle gap (distance to the boundary − body radius), length."""
    min_robot_distance: float = math.inf
    """Smallest centre-to-centre robot distance, length."""
    forbidden_time: float = 0.0
    """Robot-seconds spent inside a static obstacle's forbidden zone (danger ≥ threshold)."""
    contact_time: float = 0.0
    """Robot-seconds spent in contact with an obstacle."""


class SafetyMonitor:
    """Watches robot discs against the obstacles and each other, step by step.

    ``forbidden`` (K,): per obstacle, the distance to its boundary within which the
    danger is at or above the threshold (nan: no forbidden zone, e.g. a moving one).
    """

    def __init__(self, obstacles: tuple[Obstacle, ...], body_radius: float, forbidden: np.ndarray,
                 n_robots: int) -> None:
        self.obstacles = obstacles
        self.body_radius = body_radius
        self.forbidden = np.asarray(forbidden, dtype=float).reshape(len(obstacles))
        self._reach = np.array([o.shape.radius if o.shape.kind == "circle"
                                else float(np.hypot(*o.shape.vertices.T).max()) for o in obstacles])
        """(K,) bounding radius of each shape about its reference point."""
        self._touch = np.zeros((n_robots, len(obstacles)), dtype=bool)
        self._pair = np.zeros((n_robots, n_robots), dtype=bool)
        self._iu = np.triu_indices(n_robots, 1)
        self.stats = SafetyStats()
        self.total = SafetyStats()

    def observe(self, t: float, p: np.ndarray, dt: float) -> None:
        """Account robot positions ``p`` (N, 2) at time ``t`` held for ``dt`` s."""
        n = len(p)
        b = self.body_radius
        st = self.stats
        if self.obstacles:
            # Exact distances only where they can matter: the bounding-circle lower bound
            # |p − c| − R already settles a pair that is neither touching, nor in the
            # forbidden zone, nor closer than the smallest gap seen in this stretch.
            zone = np.nan_to_num(self.forbidden, nan=-np.inf)
            limit = np.maximum(b + min(max(st.min_clearance, 0.0), 1.0), zone)
            dist = np.full((n, len(self.obstacles)), np.inf)
            for k, o in enumerate(self.obstacles):
                c = o.motion.state(t)[0]
                lower = np.hypot(p[:, 0] - c[0], p[:, 1] - c[1]) - self._reach[k]
                near = lower < limit[k]
                if near.any():
                    dist[near, k] = o.nearest(t, p[near]).distance
            gap = dist - b
            touch = gap < 0.0
            st.collisions += int(np.count_nonzero(touch & ~self._touch))
            self._touch = touch
            st.min_clearance = min(st.min_clearance, float(gap.min()))
            st.contact_time += dt * int(np.count_nonzero(touch.any(axis=1)))
            st.forbidden_time += dt * int(np.count_nonzero((dist < zone[None, :]).any(axis=1)))
        if n >= 2:
            i, j = self._iu
            d = np.hypot(p[i, 0] - p[j, 0], p[i, 1] - p[j, 1])
            st.min_robot_distance = min(st.min_robot_distance, float(d.min()))
            pair = d < 2.0 * b
            st.robot_collisions += int(np.count_nonzero(pair & ~self._pair[i, j]))
            self._pair[i, j] = pair

    def take(self) -> SafetyStats:
        """The stats since the last take (and fold them into :attr:`total`)."""
        st, tot = self.stats, self.total
        tot.collisions += st.collisions
        tot.robot_collisions += st.robot_collisions
        tot.min_clearance = min(tot.min_clearance, st.min_clearance)
        tot.min_robot_distance = min(tot.min_robot_distance, st.min_robot_distance)
        tot.forbidden_time += st.forbidden_time
        tot.contact_time += st.contact_time
        self.stats = SafetyStats()
        return st


def perceived(obstacles: tuple[Obstacle, ...], t: float, p: np.ndarray, sensing_range: float) -> np.ndarray:
    """(N, K) bool: robot i (at p (N, 2)) perceives obstacle k (boundary within the range)."""
    if not obstacles:
        return np.zeros((len(p), 0), dtype=bool)
    return np.stack([o.nearest(t, p).distance <= sensing_range for o in obstacles], axis=1)
