"""Foxglove views of a run, derived from the bus traffic as it is recorded.

Written beside the bus channels (channel metadata ``diffmas.origin = derived``) so a
recording opens usefully in Foxglove:

- ``foxglove/field``    ``foxglove.Grid``: the sensor mesh, float32, one cell per node
- ``foxglove/scene``    ``foxglove.SceneUpdate``: robots, their Voronoi cells, their
  centroids (the command targets), trails, the radio links of the last tick (each
  beacon delivered, sender → receiver; up to MAX_LINKS), the pollution sources, and
  (entity ``obstacles``, every tick of a run with obstacles) each obstacle's outline —
  red when it moves, orange when static — with its risk n
- ``foxglove/pollution`` JSON ``{t, P}`` every plant step
- ``foxglove/metrics``  JSON ``{t, sprayed, overdose}`` every tick (cumulative)
- ``foxglove/coverage`` JSON ``{t, coverage_cost}`` every tick (K(P, V) of docs/model.md, Metrics)
- ``foxglove/sprays``   JSON ``{t, tick, spray: [per robot], total}`` every tick

Timestamps inside the messages and publish_time are simulated time; log_time is the
receive time of the bus message each view was made from.  The JSON Schemas below are
written from the Foxglove schema reference (field names and enum values), covering
the fields these views use; every message validates against its schema.
"""

from __future__ import annotations

import base64
import json
import math
from functools import lru_cache
from typing import Any

import msgspec
import numpy as np

from diffmas.bus import topics
from diffmas.bus.catalog import topic_for_key
from diffmas.bus.keys import Keys
from diffmas.bus.messages import AgentTickView, CommandView, ObstacleFrame, Status, Tick, unpack_beacons
from diffmas.recorder.legacy import BodyState, is_state_key, upgrade
from diffmas.recorder.stamps import sim_ns
from diffmas.world.polygon import scene_cells
from diffmas.world.voronoi import nearest_owner

FRAME = "world"
TOPIC_FIELD = "foxglove/field"
TOPIC_SCENE = "foxglove/scene"
TOPIC_POLLUTION = "foxglove/pollution"
TOPIC_METRICS = "foxglove/metrics"
TOPIC_SPRAYS = "foxglove/sprays"
TOPIC_COVERAGE = "foxglove/coverage"
FLOAT32 = 7
LINE_STRIP, LINE_LOOP, LINE_LIST = 0, 1, 2

# --- JSON Schemas -----------------------------------------------------------------


def _obj(title: str | None, props: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "object", "properties": props, "required": list(props)}
    if title:
        out["title"] = title
    return out


def _num() -> dict[str, Any]:
    return {"type": "number"}


def _uint() -> dict[str, Any]:
    return {"type": "integer", "minimum": 0}


def _arr(item: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": item}


_TIME = _obj("time", {"sec": _uint(), "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}})
_DURATION = _obj("duration", {"sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}})
_VEC3 = _obj("foxglove.Vector3", {"x": _num(), "y": _num(), "z": _num()})
_POINT3 = _obj("foxglove.Point3", {"x": _num(), "y": _num(), "z": _num()})
_QUAT = _obj("foxglove.Quaternion", {"x": _num(), "y": _num(), "z": _num(), "w": _num()})
_POSE = _obj("foxglove.Pose", {"position": _VEC3, "orientation": _QUAT})
_COLOR = _obj("foxglove.Color", {"r": _num(), "g": _num(), "b": _num(), "a": _num()})
_FIELD = _obj("foxglove.PackedElementField", {
    "name": {"type": "string"}, "offset": _uint(),
    "type": {"title": "foxglove.NumericType", "type": "integer", "minimum": 0, "maximum": 8}})

GRID_SCHEMA = _obj("foxglove.Grid", {
    "timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE, "column_count": _uint(),
    "cell_size": _obj("foxglove.Vector2", {"x": _num(), "y": _num()}),
    "row_stride": _uint(), "cell_stride": _uint(), "fields": _arr(_FIELD),
    "data": {"type": "string", "contentEncoding": "base64"}})

_SPHERE = _obj("foxglove.SpherePrimitive", {"pose": _POSE, "size": _VEC3, "color": _COLOR})
_CUBE = _obj("foxglove.CubePrimitive", {"pose": _POSE, "size": _VEC3, "color": _COLOR})
_LINE = _obj("foxglove.LinePrimitive", {
    "type": {"title": "foxglove.LineType", "type": "integer", "minimum": 0, "maximum": 2},
    "pose": _POSE, "thickness": _num(), "scale_invariant": {"type": "boolean"}, "points": _arr(_POINT3),
    "color": _COLOR, "colors": _arr(_COLOR), "indices": _arr(_uint())})
_TEXT = _obj("foxglove.TextPrimitive", {
    "pose": _POSE, "billboard": {"type": "boolean"}, "font_size": _num(), "scale_invariant": {"type": "boolean"},
    "color": _COLOR, "text": {"type": "string"}})
_ANY_LIST = _arr({"type": "object"})
_ENTITY = _obj("foxglove.SceneEntity", {
    "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"}, "lifetime": _DURATION,
    "frame_locked": {"type": "boolean"},
    "metadata": _arr(_obj("foxglove.KeyValuePair", {"key": {"type": "string"}, "value": {"type": "string"}})),
    "arrows": _ANY_LIST, "cubes": _arr(_CUBE), "spheres": _arr(_SPHERE), "cylinders": _ANY_LIST,
    "lines": _arr(_LINE), "triangles": _ANY_LIST, "texts": _arr(_TEXT), "models": _ANY_LIST})
_DELETION = _obj("foxglove.SceneEntityDeletion", {
    "timestamp": _TIME, "type": {"title": "foxglove.SceneEntityDeletionType", "type": "integer", "minimum": 0, "maximum": 1},
    "id": {"type": "string"}})
SCENE_SCHEMA = _obj("foxglove.SceneUpdate", {"deletions": _arr(_DELETION), "entities": _arr(_ENTITY)})

POLLUTION_SCHEMA = _obj("diffmas.view.Pollution", {"t": _num(), "P": _num()})
METRICS_SCHEMA = _obj("diffmas.view.Metrics", {"t": _num(), "sprayed": _num(), "overdose": _num()})
COVERAGE_SCHEMA = _obj("diffmas.view.Coverage", {"t": _num(), "coverage_cost": _num()})
SPRAYS_SCHEMA = _obj("diffmas.view.Sprays", {"t": _num(), "tick": _uint(), "spray": _arr(_num()), "total": _num()})

VIEWS: dict[str, tuple[str, dict[str, Any]]] = {
    TOPIC_FIELD: ("foxglove.Grid", GRID_SCHEMA),
    TOPIC_SCENE: ("foxglove.SceneUpdate", SCENE_SCHEMA),
    TOPIC_POLLUTION: ("diffmas.view.Pollution", POLLUTION_SCHEMA),
    TOPIC_METRICS: ("diffmas.view.Metrics", METRICS_SCHEMA),
    TOPIC_COVERAGE: ("diffmas.view.Coverage", COVERAGE_SCHEMA),
    TOPIC_SPRAYS: ("diffmas.view.Sprays", SPRAYS_SCHEMA),
}
"""topic → (schema name, JSON Schema) of every derived channel."""


def schema_bytes(topic: str) -> tuple[str, bytes]:
    name, schema = VIEWS[topic]
    return name, json.dumps(schema, sort_keys=True).encode()


# --- geometry -------------------------------------------------------------------------


def coverage_cost(sensors_xy: np.ndarray, readings: np.ndarray, robots: np.ndarray) -> float:
    """K = Σ_i Σ_{j∈V_i} w_j |s_j − p_i|², V_i the discrete cells of robots (N, 2) by index
    (:func:`diffmas.world.voronoi.nearest_owner`: ties to the lower id), w_j = max(reading, 0)."""
    r = np.asarray(robots, dtype=float).reshape(-1, 2)
    if len(r) == 0:
        return 0.0
    d = sensors_xy - r[nearest_owner(sensors_xy, r, range(len(r)))]
    return float((np.maximum(readings, 0.0) * (d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])).sum())


# --- message builders -------------------------------------------------------------


def _time(t: float) -> dict[str, int]:
    ns = sim_ns(max(0.0, t))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> dict[str, Any]:
    return {"position": {"x": x, "y": y, "z": z}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def _color(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


@lru_cache(maxsize=4096)
def _palette(i: int) -> dict[str, float]:
    """A distinct colour per robot id (golden-ratio hues)."""
    hue = (i * 0.618033988749895) % 1.0
    r, g, b = (0.85 - 0.6 * min(max(min((k + hue * 6) % 6, 4 - (k + hue * 6) % 6), 0.0), 1.0) for k in (5.0, 3.0, 1.0))
    return _color(r, g, b)


def _entity(t: float, ident: str, **prims: list[dict[str, Any]]) -> dict[str, Any]:
    e: dict[str, Any] = {"timestamp": _time(t), "frame_id": FRAME, "id": ident, "lifetime": {"sec": 0, "nsec": 0},
                         "frame_locked": False, "metadata": []}
    for name in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"):
        e[name] = prims.get(name, [])
    return e


def _line(kind: int, pts: np.ndarray, color: dict[str, float], thickness: float = 0.004, z: float = 0.01) -> dict[str, Any]:
    return {"type": kind, "pose": _pose(), "thickness": thickness, "scale_invariant": False,
            "points": [{"x": x, "y": y, "z": z} for x, y in np.asarray(pts, dtype=float).tolist()], "color": color, "colors": [],
            "indices": []}


def grid_message(t: float, values: np.ndarray, m: int) -> dict[str, Any]:
    """The (m, m) mesh (entry i*m + j at ((i+1)h, (j+1)h)) as a Grid: columns x, rows y."""
    h = 1.0 / (m + 1)
    data = np.ascontiguousarray(values.reshape(m, m).T, dtype="<f4").tobytes()
    return {"timestamp": _time(t), "frame_id": FRAME, "pose": _pose(h / 2, h / 2, 0.0), "column_count": m,
            "cell_size": {"x": h, "y": h}, "row_stride": 4 * m, "cell_stride": 4,
            "fields": [{"name": "concentration", "offset": 0, "type": FLOAT32}],
            "data": base64.b64encode(data).decode()}


_dec_obstacles = msgspec.json.Decoder(ObstacleFrame)
_dec_tick = msgspec.json.Decoder(Tick)
_dec_status = msgspec.json.Decoder(Status)
_dec_cmd = msgspec.json.Decoder(CommandView)
_dec_agent_tick = msgspec.json.Decoder(AgentTickView)
_dec_state = msgspec.json.Decoder(BodyState)
MAX_LINKS = 2000
"""Radio links drawn per update at most (a dense broadcast graph says nothing and weighs MBs)."""
_enc = msgspec.json.Encoder()
HELD = (TOPIC_FIELD, TOPIC_SCENE)
"""The views whose every frame is the whole state (the field, the robots' scene): a
live view may draw only the latest (``FoxgloveViews(hold=True)``); the other views
are series (every frame a point of a plot), drawn as they come."""

Out = tuple[str, bytes, int, int]
"""(topic, JSON payload, log_time ns, publish_time ns)"""


class FoxgloveViews:
    """Turns recorded bus messages into the Foxglove channels (pure: no I/O)."""

    def __init__(self, keys: Keys, scenario: dict[str, Any] | None = None, hold: bool = False) -> None:
        self.keys = keys
        self.hold = hold
        """Hold the whole-state views (:data:`HELD`) undrawn until :meth:`draw` asks for
        them, each as its latest state (a live view draws only what it sends); False:
        every frame drawn as it comes (a recording)."""
        self._held: dict[str, tuple[float, Any]] = {}
        """Held topic → (simulated time s, its latest undrawn state)."""
        self.replaced: dict[str, int] = dict.fromkeys(HELD, 0)
        """Held topic → states replaced by a newer one before they were drawn."""
        self._wanted: dict[str, bool] = {}
        self._rows: dict[str, topics.Topic | None] = {}
        """Key → its row of the topic table, each key looked up once."""
        self.positions: np.ndarray | None = None
        self.targets: dict[int, tuple[float, float]] = {}
        self.sprays: dict[int, dict[int, float]] = {}
        self.tick_t: dict[int, float] = {}
        self.tick_live: dict[int, int] = {}
        self.trail_last: np.ndarray | None = None
        self.segments = 0
        self.errors = 0
        self.sources: list[tuple[float, float]] = []
        self.set_scenario(scenario)
        self._sources_sent = False
        self.links: dict[int, list[tuple[float, float, float, float]]] = {}
        """tick → (sender x, y, receiver x, y) of every beacon delivered at that tick."""
        self.dense: set[int] = set()
        """Ticks with more than MAX_LINKS links (none drawn)."""
        self._xy: tuple[int, np.ndarray] | None = None

    def set_scenario(self, scenario: dict[str, Any] | None) -> None:
        """Take the (resolved) scenario's sources, to draw them."""
        try:
            self.sources = [tuple(src["position"]) for src in (scenario or {}).get("plant", {}).get("sources", [])]
        except (TypeError, KeyError, AttributeError):
            self.sources = []

    def wants(self, key: str) -> bool:
        got = self._wanted.get(key)
        if got is None:  # a run has a few hundred keys: each one parsed once
            k = self.keys
            got = self._wanted[key] = key in (k.tick, k.status, k.obstacles) or is_state_key(k, key) or \
                self._row(key) in (topics.CMD, topics.AGENT_TICK)
        return got

    def _row(self, key: str) -> topics.Topic | None:
        if key not in self._rows:
            self._rows[key] = topic_for_key(self.keys, key)
        return self._rows[key]

    def feed(self, key: str, payload: bytes, log_ns: int) -> list[Out]:
        try:
            if key == self.keys.tick:
                return self._tick(_dec_tick.decode(payload), log_ns)
            if key == self.keys.status:
                return self._status(_dec_status.decode(upgrade(Status, payload)), log_ns)
            if key == self.keys.obstacles:
                return self._obstacles(_dec_obstacles.decode(payload), log_ns)
            row = self._row(key)
            if row is topics.CMD:
                return self._command(_dec_cmd.decode(payload), log_ns)
            if row is topics.AGENT_TICK or is_state_key(self.keys, key):
                if self._dense_tick(payload):
                    return []
                if row is topics.AGENT_TICK:
                    m: Any = _dec_agent_tick.decode(payload)  # an AgentTickView
                    b = unpack_beacons(m.heard_from, m.heard_seq, m.heard_t, m.heard_position)
                    self._heard(m.tick, m.agent, m.position, b.agent, b.position)
                else:  # a recording of protocol version 1 (recorder.legacy)
                    s = _dec_state.decode(payload)
                    self._heard(s.tick, s.agent, s.position, np.array([x.agent for x in s.heard], dtype=np.int64),
                                np.array([x.position for x in s.heard], dtype=float).reshape(-1, 2))
                return []
        # ArithmeticError: a valid message with absurd numbers (t = 1e308 s, positions
        # 1e200 away) overflows the views' arithmetic; it is counted, not drawn.
        except (msgspec.DecodeError, msgspec.ValidationError, ValueError, IndexError, ArithmeticError):
            self.errors += 1
        return []

    def _sensor_xy(self, n: int) -> tuple[int, np.ndarray] | None:
        m = math.isqrt(n)
        if m * m != n or m == 0:
            return None
        if self._xy is None or self._xy[0] != m:
            h = 1.0 / (m + 1)
            i, j = np.meshgrid(np.arange(1, m + 1), np.arange(1, m + 1), indexing="ij")
            self._xy = (m, np.column_stack([i.ravel() * h, j.ravel() * h]))
        return self._xy

    def _tick(self, msg: Tick, log_ns: int) -> list[Out]:
        self.tick_t[msg.tick] = msg.t
        self.tick_live[msg.tick] = len(msg.live)
        values = msg.readings()
        grid = self._sensor_xy(len(values))
        if grid is None:
            return []
        m, xy = grid
        ns = sim_ns(msg.t)
        out = self._keep(TOPIC_FIELD, msg.t, (values, m), log_ns)
        if self.positions is not None:
            cost = coverage_cost(xy, values, self.positions)
            out.append((TOPIC_COVERAGE, _enc.encode({"t": msg.t, "coverage_cost": cost}), log_ns, ns))
        return out

    def _status(self, msg: Status, log_ns: int) -> list[Out]:
        out: list[Out] = []
        for t, p in zip(msg.t, msg.P):
            out.append((TOPIC_POLLUTION, _enc.encode({"t": t, "P": p}), log_ns, sim_ns(t)))
        if not msg.t:
            return out
        t_now = msg.t[-1]
        ns = sim_ns(t_now)
        out.append((TOPIC_METRICS, _enc.encode({"t": t_now, "sprayed": msg.sprayed, "overdose": msg.overdose}),
                    log_ns, ns))
        if not msg.positions:
            return out
        traj = np.asarray(msg.positions, dtype=float)  # (K, N, 2)
        if traj.ndim != 3 or traj.shape[2] != 2:
            return out
        self.positions = traj[-1]
        held = self._held.get(TOPIC_SCENE)
        if held is not None and held[1].shape[1:] == traj.shape[1:]:  # an undrawn state's trail goes on
            traj = np.concatenate([held[1], traj])
        out.extend(self._keep(TOPIC_SCENE, t_now, traj, log_ns))
        return out

    def _keep(self, topic: str, t: float, state: Any, log_ns: int) -> list[Out]:
        """The view's latest state: drawn now, or held (counting the one it replaces)."""
        if topic in self._held:
            self.replaced[topic] += 1
        self._held[topic] = (t, state)
        return [] if self.hold else self.draw(topic, log_ns)

    def held(self) -> list[str]:
        """The topics whose latest state is held undrawn."""
        return list(self._held)

    def draw(self, topic: str, log_ns: int) -> list[Out]:
        """The frame of a held view's latest state (none held: none)."""
        got = self._held.pop(topic, None)
        if got is None:
            return []
        t, state = got
        if topic == TOPIC_FIELD:
            values, m = state
            return [(TOPIC_FIELD, _enc.encode(grid_message(t, values, m)), log_ns, sim_ns(t))]
        return [(TOPIC_SCENE, _enc.encode(self._scene(t, state)), log_ns, sim_ns(t))]

    def _scene(self, t: float, traj: np.ndarray) -> dict[str, Any]:
        now = traj[-1]
        n = len(now)
        now_xy = now.tolist()
        robots = [{"pose": _pose(x, y, 0.02), "size": {"x": 0.03, "y": 0.03, "z": 0.03},
                   "color": _palette(i)} for i, (x, y) in enumerate(now_xy)]
        labels = [{"pose": _pose(x, y + 0.03, 0.05), "billboard": True, "font_size": 12.0,
                   "scale_invariant": True, "color": _color(1, 1, 1), "text": str(i)} for i, (x, y) in enumerate(now_xy)]
        # A robot at a lower id's position has no cell (the tie rule): nothing to draw.
        cells = [_line(LINE_LOOP, ring, _color(0.8, 0.8, 0.8, 0.9), 0.003) for ring in scene_cells(now)
                 if len(ring) >= 3]
        centroids = [{"pose": _pose(x, y, 0.02), "size": {"x": 0.015, "y": 0.015, "z": 0.015}, "color": _color(1, 0.2, 0.2)}
                     for _, (x, y) in sorted(self.targets.items())]
        entities = [_entity(t, "robots", spheres=robots, texts=labels), _entity(t, "cells", lines=cells),
                    _entity(t, "centroids", cubes=centroids)]
        if self.links or self.dense:
            last = max([*self.links, *self.dense])
            latest = self.links.get(last, [])
            pts = np.array(latest, dtype=float).reshape(-1, 2) if 0 < len(latest) <= MAX_LINKS else np.zeros((0, 2))
            line = _line(LINE_LIST, pts, _color(0.3, 0.7, 1.0, 0.5), 0.002, 0.015)
            entities.append(_entity(t, "links", lines=[line] if len(pts) else []))
        prev = self.trail_last
        path = traj if prev is None or prev.shape != now.shape else np.concatenate([prev[None], traj])
        if len(path) >= 2:
            segs = [_line(LINE_STRIP, path[:, i, :], _palette(i), 0.003, 0.005) for i in range(n)]
            entities.append(_entity(t, f"trail/{self.segments}", lines=segs))
            self.segments += 1
        self.trail_last = now.copy()
        if not self._sources_sent and self.sources:
            self._sources_sent = True
            stars = [{"pose": _pose(float(x), float(y), 0.01), "size": {"x": 0.04, "y": 0.04, "z": 0.01},
                      "color": _color(0.9, 0.1, 0.4)} for x, y in self.sources]
            entities.append(_entity(t, "sources", cubes=stars))
        return {"deletions": [], "entities": entities}

    def _obstacles(self, msg: ObstacleFrame, log_ns: int) -> list[Out]:
        """The obstacles' outlines at the frame's time (a circle as a 48-gon)."""
        lines, labels = [], []
        k = np.arange(48) * (2 * np.pi / 48)
        for o in msg.obstacles:
            if o.kind == "circle" and len(o.center) == 2:
                ring = np.asarray(o.center) + o.radius * np.column_stack([np.cos(k), np.sin(k)])
            else:
                ring = np.asarray(o.vertices, dtype=float).reshape(-1, 2)
            if len(ring) < 2:
                continue
            color = _color(0.95, 0.15, 0.1) if o.moving else _color(1.0, 0.6, 0.1)
            lines.append(_line(LINE_LOOP, ring, color, 0.005, 0.012))
            x, y = (float(c) for c in ring.mean(axis=0))
            labels.append({"pose": _pose(x, y, 0.05), "billboard": True, "font_size": 11.0, "scale_invariant": True,
                           "color": color, "text": f"obstacle {o.id}" + ("" if o.moving else f" n={o.risk:g}")})
        scene = {"deletions": [], "entities": [_entity(msg.t, "obstacles", lines=lines, texts=labels)]}
        return [(TOPIC_SCENE, _enc.encode(scene), log_ns, int(round(msg.t * 1e9)))]

    def _dense_tick(self, payload: bytes) -> bool:
        """Whether this odometry belongs to a tick with more links than are drawn (skip it)."""
        if not self.dense or not payload.startswith(b'{"tick":'):
            return False
        end = payload.find(b",", 8, 32)
        try:
            return int(payload[8:end]) in self.dense
        except ValueError:
            return False

    def _heard(self, tick: int, agent: int, position: tuple[float, ...], senders: np.ndarray,
               where: np.ndarray) -> None:
        """Keep the links of the beacons robot ``agent`` (at ``position``) heard at ``tick``:
        (K,) ``senders``, (K, 2) their positions."""
        if len(position) != 2 or tick in self.dense:
            return
        box = self.links.setdefault(tick, [])
        if len(box) + len(senders) > MAX_LINKS:
            self.dense.add(tick)
            box.clear()
            return
        x, y = position
        box.extend((bx, by, x, y) for bx, by in where[senders != agent].tolist())
        for old in [k for k in self.links if k < tick - 1]:
            del self.links[old]
        self.dense = {k for k in self.dense if k >= tick - 1}

    def _command(self, msg: Any, log_ns: int) -> list[Out]:
        if len(msg.target) == 2:
            self.targets[msg.agent] = (float(msg.target[0]), float(msg.target[1]))
        box = self.sprays.setdefault(msg.tick, {})
        box[msg.agent] = msg.spray
        want = self.tick_live.get(msg.tick)
        if want is None or len(box) < want:
            return []
        del self.sprays[msg.tick]
        for old in [k for k in self.sprays if k < msg.tick]:
            del self.sprays[old]
        t = self.tick_t.get(msg.tick, 0.0)
        n = max(box) + 1
        spray = [box.get(i, 0.0) for i in range(n)]
        return [(TOPIC_SPRAYS, _enc.encode({"t": t, "tick": msg.tick, "spray": spray, "total": float(sum(spray))}),
                 log_ns, sim_ns(t))]
