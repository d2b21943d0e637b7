"""Obstacle avoidance, the agent's pure core (docs/model.md, Obstacles; Wang 2005).

- Moving obstacles (and the robot's known neighbours, taken as discs at rest): the
  dynamic potential field of Ge & Cui (2002).  With n_RO the unit vector robot →
  closest boundary point, v_RO = (v − v_obs)·n_RO the approach speed, ρ_s the gap
  (robot disc to the boundary), ρ_m = v_RO²/(2 a_max) the braking distance, ρ_0 the
  influence range and η the gain, the potential is
  U_rep = η (1/(ρ_s − ρ_m) − 1/ρ_0) for 0 < ρ_s − ρ_m < ρ_0 and v_RO > 0, else 0, and
  F_rep = −∇_p U_rep − ∇_v U_rep = F_rep1 + F_rep2 (:func:`ge_cui_force`).
  ρ_s ≤ ρ_m while approaching: the collision is unavoidable; the robot brakes at a_max
  away from the obstacle and the event is counted.
  Ge & Cui write F_rep2 with ρ_s in its denominator, the point-obstacle case; for a shape,
  the exact gradient has ρ_c, the distance from the robot to the centre of curvature of
  the boundary at the closest point (circle: centre distance; vertex: ρ_s + body; edge:
  ∞, so F_rep2 = 0 — the direction to an edge does not turn as the robot slides along it).
- Static obstacles: the fractional danger map of Poty, Melchior & Oustaloup,
  U_n(r) = (r^(n−2) − r_max^(n−2)) / (r_min^(n−2) − r_max^(n−2)) (n ≠ 2),
  U_2(r) = ln(r/r_max) / ln(r_min/r_max), clipped to [0, 1]; r the distance to the
  boundary, n the obstacle's risk; several obstacles combine by max.  A threshold cuts
  the map into forbidden and safe zones: robots are pushed down the danger gradient
  and their centroid targets are moved out of forbidden zones.

Units: lengths in domain lengths, speeds in lengths/s, accelerations (forces on a unit
mass) in lengths/s², danger dimensionless.  Pure numpy; time does not enter.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from diffmas.world.shapes import Nearest, shape_nearest

_TINY = 1e-12


@dataclass(frozen=True)
class AvoidParams:
    """Avoidance settings (scenario ``[avoidance]``; ``enabled`` False: none of it)."""

    enabled: bool = True
    body_radius: float = 0.015
    a_max: float = 4.0
    """Robot's maximum acceleration (braking capability); commands are clipped to it."""
    rho0: float = 0.12
    """Ge & Cui influence range ρ_0, length."""
    eta: float = 0.002
    """Ge & Cui gain η, length³/s² (F = η/ρ²)."""
    r_min: float = 1.0 / 30.0
    r_max: float = 20.0 / 30.0
    threshold: float = 0.8
    """Danger level at and above which a zone is forbidden."""
    danger_gain: float = 0.3
    """F = −danger_gain · ∇U, length²/s² (∇U in 1/length)."""
    margin: float = 0.02
    """Extra distance a moved target keeps from a forbidden zone or an obstacle's body, length."""
    keep_clear: bool = True
    """Treat known neighbours as discs (radius body_radius) in the Ge & Cui field."""
    sensing_range: float = 0.3
    """Boundary distance within which obstacles (and neighbours, for keep-clear) are perceived."""
    lookahead: float = 1.0
    """Seconds of a moving obstacle's path (at its current velocity) kept free of targets."""


@dataclass(frozen=True)
class Sensed:
    """An obstacle as a robot perceives it (one :class:`diffmas.bus.messages.ObstacleState`)."""

    kind: str
    center: np.ndarray
    radius: float = 0.0
    vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))
    risk: float = 2.0
    moving: bool = False

    def nearest(self, points: np.ndarray) -> Nearest:
        return shape_nearest(points, self.kind, self.center, self.radius, self.vertices)


# --- the fractional danger map ------------------------------------------------------


def fractional_potential(r: np.ndarray, n: float, r_min: float, r_max: float) -> np.ndarray:
    """U_n(r) (same shape as r): 1 for r ≤ r_min, 0 for r ≥ r_max, the log form at n = 2."""
    rr = np.clip(np.asarray(r, dtype=float), r_min, r_max)
    if abs(n - 2.0) < 1e-9:
        return np.log(rr / r_max) / np.log(r_min / r_max)
    k = n - 2.0
    return (rr ** k - r_max ** k) / (r_min ** k - r_max ** k)


def fractional_slope(r: np.ndarray, n: float, r_min: float, r_max: float) -> np.ndarray:
    """dU_n/dr (1/length), 0 outside (r_min, r_max)."""
    r = np.asarray(r, dtype=float)
    rr = np.clip(r, r_min, r_max)
    if abs(n - 2.0) < 1e-9:
        slope = 1.0 / (rr * np.log(r_min / r_max))
    else:
        k = n - 2.0
        slope = k * rr ** (k - 1.0) / (r_min ** k - r_max ** k)
    return np.where((r > r_min) & (r < r_max), slope, 0.0)


def threshold_distance(n: float, threshold: float, r_min: float, r_max: float) -> float:
    """The boundary distance at which U_n equals ``threshold`` in (0, 1]: the forbidden zone's reach."""
    if abs(n - 2.0) < 1e-9:
        return float(r_max * (r_min / r_max) ** threshold)
    k = n - 2.0
    return float((threshold * (r_min ** k - r_max ** k) + r_max ** k) ** (1.0 / k))


def danger(points: np.ndarray, obstacles: Sequence[Sensed], r_min: float, r_max: float
           ) -> tuple[np.ndarray, np.ndarray]:
    """(U (P,), ∇U (P, 2)) of the static obstacles' danger map at points (P, 2); max over obstacles."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    u = np.zeros(len(p))
    grad = np.zeros((len(p), 2))
    for o in obstacles:
        if o.moving:
            continue
        near = o.nearest(p)
        uk = fractional_potential(near.distance, o.risk, r_min, r_max)
        # d r / d p is the outward normal outside the body
        gk = fractional_slope(near.distance, o.risk, r_min, r_max)[:, None] * near.normal
        better = uk > u
        u = np.where(better, uk, u)
        grad = np.where(better[:, None], gk, grad)
    return u, grad


def forbidden_reach(o: Sensed, params: AvoidParams) -> float:
    """Boundary distance a target must keep from ``o``: the threshold distance of a
    static obstacle, the robot's body otherwise."""
    reach = params.body_radius
    if not o.moving:
        reach = max(reach, threshold_distance(o.risk, params.threshold, params.r_min, params.r_max))
    return reach


def swept(o: Sensed, horizon: float, sides: int = 24) -> Sensed:
    """The region ``o`` covers over the next ``horizon`` s at its current velocity, as a
    static convex polygon (the hull of the shape now and then; a circle by a
    circumscribed ``sides``-gon).  A target kept out of it is moved off the obstacle's
    path — sideways for a robot ahead of it — rather than straight ahead of it."""
    if o.kind == "circle":
        k = np.arange(sides) * (2.0 * np.pi / sides)
        shape = o.center + (o.radius / np.cos(np.pi / sides)) * np.stack([np.cos(k), np.sin(k)], axis=1)
    else:
        shape = o.vertices
    pts = np.vstack([shape, shape + horizon * o.velocity])
    # Imported here: scipy.spatial adds to every process's start-up time, and only runs
    # with moving obstacles ever get here.
    from scipy.spatial import ConvexHull

    hull = ConvexHull(pts)
    return Sensed("polygon", o.center, vertices=pts[hull.vertices], risk=o.risk)


def safe_target(target: np.ndarray, obstacles: Sequence[Sensed], params: AvoidParams,
                fallback: np.ndarray, passes: int = 4) -> np.ndarray:
    """``target`` (2,) moved out of every forbidden zone (and moving obstacle's path + margin).

    Each pass moves it along the outward normal of any zone it is in, to the zone's edge
    plus ``margin``; a target still inside after ``passes`` (zones overlapping) is
    replaced by ``fallback`` (the robot's own position)."""
    x = np.asarray(target, dtype=float).copy()
    zones = [(swept(o, params.lookahead) if o.moving and np.any(o.velocity != 0.0) else o, forbidden_reach(o, params))
             for o in obstacles]
    for _ in range(passes):
        moved = False
        for o, reach in zones:
            near = o.nearest(x)
            if near.distance[0] < reach:
                x = np.clip(near.closest[0] + near.normal[0] * (reach + params.margin), 0.0, 1.0)
                moved = True
        if not moved:
            return x
    return np.asarray(fallback, dtype=float).copy()


# --- Ge & Cui ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _Relative:
    gap: float
    """ρ_s: robot disc to the boundary."""
    n_ro: np.ndarray
    v_ro: float
    v_perp: np.ndarray
    """(v − v_obs) − v_RO n_RO."""
    rho_c: float
    """Robot to the centre of curvature of the boundary at the closest point (inf on an edge)."""


def _relative(p: np.ndarray, v: np.ndarray, o: Sensed, body: float) -> _Relative:
    near = o.nearest(p)
    dist = float(near.distance[0])
    n_ro = -near.normal[0]
    rel = np.asarray(v, dtype=float) - o.velocity
    v_ro = float(rel @ n_ro)
    return _Relative(gap=dist - body, n_ro=n_ro, v_ro=v_ro, v_perp=rel - v_ro * n_ro,
                     rho_c=dist + float(near.curvature[0]))


def ge_cui_potential(p: np.ndarray, v: np.ndarray, o: Sensed, params: AvoidParams) -> float:
    """U_rep(p, v) (length²/s²): 0 outside the influence or when not approaching; inf when unavoidable."""
    r = _relative(p, v, o, params.body_radius)
    if r.v_ro <= 0.0:
        return 0.0
    d = r.gap - r.v_ro ** 2 / (2.0 * params.a_max)
    if d >= params.rho0:
        return 0.0
    return np.inf if d <= 0.0 else params.eta * (1.0 / d - 1.0 / params.rho0)


def ge_cui_force(p: np.ndarray, v: np.ndarray, o: Sensed, params: AvoidParams) -> tuple[np.ndarray, bool]:
    """(F_rep (2,), unavoidable) for robot at p (2,) with velocity v (2,) against ``o``.

    Unavoidable (ρ_s ≤ ρ_m while approaching, or already touching): F is a_max away
    from the obstacle, the braking command."""
    r = _relative(p, v, o, params.body_radius)
    if r.gap <= 0.0:
        return -params.a_max * r.n_ro, True
    if r.v_ro <= 0.0:
        return np.zeros(2), False
    a_max, eta = params.a_max, params.eta
    d = r.gap - r.v_ro ** 2 / (2.0 * a_max)
    if d >= params.rho0:
        return np.zeros(2), False
    if d <= 0.0:
        return -a_max * r.n_ro, True
    f1 = -eta / d ** 2 * (1.0 + r.v_ro / a_max) * r.n_ro
    f2 = eta * r.v_ro / (r.rho_c * a_max * d ** 2) * r.v_perp if np.isfinite(r.rho_c) else np.zeros(2)
    return f1 + f2, False


# --- the command ------------------------------------------------------------------------


@dataclass(frozen=True)
class Avoidance:
    """What avoidance adds to one control update."""

    force: np.ndarray
    """(2,) F_rep: Ge & Cui (moving obstacles, neighbours) + danger repulsion (static), lengths/s²."""
    brake: np.ndarray | None
    """(2,) unit direction to brake in when a collision is unavoidable, else None."""
    unavoidable: int


def neighbour_discs(p: np.ndarray, v: np.ndarray, neighbours: np.ndarray, params: AvoidParams) -> list[Sensed]:
    """Known neighbours (K, 2) that can repel, as discs of the body radius at rest.

    A disc at rest repels only if gap − v_RO²/(2 a_max) < ρ_0 with v_RO ≤ |v|, so
    neighbours beyond ρ_0 + |v|²/(2 a_max) (or the sensing range) are left out unseen."""
    q = np.asarray(neighbours, dtype=float).reshape(-1, 2)
    gap = np.hypot(q[:, 0] - p[0], q[:, 1] - p[1]) - 2.0 * params.body_radius
    reach = min(params.sensing_range, params.rho0 + float(v @ v) / (2.0 * params.a_max))
    return [Sensed("circle", c, radius=params.body_radius, moving=True) for c in q[gap < reach]]


def _sidestep(p: np.ndarray, o: Sensed, f: np.ndarray, params: AvoidParams) -> np.ndarray:
    """A robot on a moving obstacle's path also gets pushed, as hard as F_rep, out of
    that path (the outward normal of :func:`swept` at p).

    Why: ahead of a wide obstacle the Ge & Cui force points straight along the
    obstacle's motion (F_rep2 vanishes along an edge), so alone it drives the robot in
    front of the obstacle until a wall stops it — measured in the vessel-crossing
    scenario.  The sidestep turns that into a diagonal escape."""
    norm = float(np.hypot(*f))
    if norm == 0.0 or not np.any(o.velocity != 0.0):
        return np.zeros(2)
    near = swept(o, params.lookahead).nearest(p)
    return norm * near.normal[0] if near.distance[0] == 0.0 else np.zeros(2)


def avoid(p: np.ndarray, v: np.ndarray, obstacles: Sequence[Sensed], neighbours: np.ndarray,
          params: AvoidParams) -> Avoidance:
    """Repulsion on robot at p (2,), velocity v (2,), from perceived obstacles and neighbours (K, 2)."""
    p = np.asarray(p, dtype=float)
    force = np.zeros(2)
    brake = np.zeros(2)
    unavoidable = 0
    dynamic = [o for o in obstacles if o.moving]
    if params.keep_clear:
        dynamic += neighbour_discs(p, np.asarray(v, dtype=float), neighbours, params)
    for o in dynamic:
        f, hit = ge_cui_force(p, v, o, params)
        if hit:
            unavoidable += 1
            brake += f
        else:
            force += f + _sidestep(p, o, f, params)
    static = [o for o in obstacles if not o.moving]
    if static:
        near_r = np.array([o.nearest(p).distance[0] for o in static])
        _, grad = danger(p, static, params.r_min, params.r_max)
        # Inside r_min the map is flat (U = 1); push with the slope at r_min there so a
        # robot deep in danger is still driven out rather than left on the plateau.
        if float(near_r.min()) <= params.r_min:
            k = int(np.argmin(near_r))
            near = static[k].nearest(p)
            grad = fractional_slope(np.array([params.r_min * (1 + 1e-9)]), static[k].risk, params.r_min,
                                    params.r_max)[:, None] * near.normal
        force -= params.danger_gain * grad[0]
    norm = float(np.hypot(*brake))
    return Avoidance(force=force, brake=brake / norm if unavoidable and norm > _TINY else None,
                     unavoidable=unavoidable)


def command(base: np.ndarray, av: Avoidance, params: AvoidParams) -> np.ndarray:
    """The held acceleration: a = base + F_rep (base = k_p (c − p) − k_v v), or a_max along
    the brake direction when a collision is unavoidable; clipped to |a| ≤ a_max."""
    a = params.a_max * av.brake if av.brake is not None else np.asarray(base, dtype=float) + av.force
    norm = float(np.hypot(*a))
    return a * (params.a_max / norm) if norm > params.a_max else a


def compose(base: np.ndarray, p: np.ndarray, v: np.ndarray, obstacles: Sequence[Sensed], neighbours: np.ndarray,
            params: AvoidParams) -> tuple[np.ndarray, int]:
    """The avoidance layer over any controller's acceleration ``base`` (2,): the repulsion
    of :func:`avoid` on the robot at p (2,) with velocity v (2,) added (or the brake when a
    collision is unavoidable), clipped to a_max (:func:`command`); with the number of
    unavoidable cases."""
    rep = avoid(p, v, obstacles, neighbours, params)
    return command(base, rep, params), rep.unavoidable
