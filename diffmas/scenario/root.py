"""The scenario: its root Struct, the rules across its fields, and its loader.

A *scenario* fully describes a run: the plant (diffusion field, sources), the
sensors, the actuator robots, their communication, the clock and the recorder.
It is read from a TOML file, optionally modified by ``--set KEY=VALUE``
overrides, and validated strictly (by :mod:`diffmas.scenario.config`, the machinery scenarios
and sweeps share):

* unknown keys are errors that name the key and suggest the nearest valid one;
* every value is type- and range-checked, the message gives key, value, bound
  and unit -- bounds and units come from the ``msgspec.Meta`` of the fields
  (:mod:`diffmas.scenario.sections`), never from a second table;
* cross-field rules (exactly one agent layout, times that are whole multiples
  of the plant step, a stable explicit time step) are checked once, here.

Units: lengths are in *domain lengths* (the domain is the unit square
Omega = [0, 1]^2), times in simulated seconds unless marked "wall", the field
rho in its own (arbitrary) concentration units.

Public API: the frozen Structs (:class:`Scenario` and its sections),
:class:`ScenarioError`, :func:`load_scenario`, :func:`scenario_from_dict`,
:func:`scenario_to_dict`, :func:`schema_rows` / :func:`schema_markdown`
(the key reference used by ``scenarios/README.md``).
"""

import contextvars
import copy
import math
import os
from collections.abc import Iterator, Mapping, Sequence
from typing import Annotated, Any

import msgspec

from diffmas.scenario.config import keys_table
from diffmas.scenario.config.errors import NOVALUE, ConfigError, KeyPath, fmt_num
from diffmas.scenario.config.overrides import apply_overrides, blame
from diffmas.scenario.config.strict import StrictSchema, read_toml
from diffmas.scenario.config.typeinfo import kind, meta
from diffmas.scenario.sections import (
    AgentConfig,
    AgentOverrideConfig,
    AvoidanceConfig,
    BlackoutConfig,
    ClockConfig,
    CommConfig,
    FaultsConfig,
    KillConfig,
    LinkOverrideConfig,
    LossConfig,
    ObstacleConfig,
    PlantConfig,
    RecorderConfig,
    SensorConfig,
    SensorLinkConfig,
    Source,
)
from diffmas.world.seeds import stream
from diffmas.world.shapes import polygon_area2

__all__ = [
    "AgentConfig",
    "AgentOverrideConfig",
    "AvoidanceConfig",
    "ObstacleConfig",
    "ClockConfig",
    "BlackoutConfig",
    "CommConfig",
    "FaultsConfig",
    "KillConfig",
    "LinkOverrideConfig",
    "LossConfig",
    "SensorLinkConfig",
    "PlantConfig",
    "RecorderConfig",
    "Scenario",
    "ScenarioError",
    "SensorConfig",
    "Source",
    "load_scenario",
    "scenario_from_dict",
    "scenario_to_dict",
    "schema_markdown",
    "schema_rows",
]


class ScenarioError(ConfigError, ValueError):
    """A scenario could not be read or is invalid (a ValueError, for callers that catch those).

    Attributes (of :class:`~diffmas.scenario.config.errors.ConfigError`):
        file: where the problem is: the scenario file as given, ``"--set"``
            (an override), ``"--seed"``, the ``source`` of
            :func:`scenario_from_dict`, or None (a Scenario built in Python).
        key: the dotted key at fault (``plant.sources[0].rate``), or None for
            file-level problems.
        value: the offending value, or None when there is none.
        detail: the message without the file prefix.
    """


_CONVERTING: contextvars.ContextVar[bool] = contextvars.ContextVar("diffmas_scenario_converting", default=False)


class Scenario(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A complete, validated run description.

    Constructing a Scenario directly (or with ``msgspec.structs.replace``)
    validates it exactly like the loader does and raises :class:`ScenarioError`
    (with ``file=None``) when it is invalid.
    """

    name: Annotated[str, meta("scenario name (used in outputs)", min_length=1)]
    seed: Annotated[int, meta("seed of every random choice of the run", ge=0)] = 0
    duration: Annotated[float, meta("simulated time of the run (a multiple of plant.dt)", "s", gt=0)] = 5.0
    clock: ClockConfig = msgspec.field(default_factory=ClockConfig)
    plant: PlantConfig = msgspec.field(default_factory=PlantConfig)
    sensors: SensorConfig = msgspec.field(default_factory=SensorConfig)
    agents: AgentConfig = msgspec.field(default_factory=AgentConfig)
    comm: CommConfig = msgspec.field(default_factory=CommConfig)
    faults: FaultsConfig = msgspec.field(default_factory=FaultsConfig)
    obstacles: Annotated[tuple[ObstacleConfig, ...], meta("obstacles ([[obstacles]] tables)")] = ()
    avoidance: AvoidanceConfig = msgspec.field(default_factory=AvoidanceConfig)
    recorder: RecorderConfig = msgspec.field(default_factory=RecorderConfig)

    def __post_init__(self) -> None:
        if _CONVERTING.get():
            # Built by msgspec.convert: field constraints already checked.
            _check_semantics(self)
        else:
            # Built directly in Python: revalidate everything via the loader.
            _revalidate(self)

    @property
    def n_agents(self) -> int:
        """Number of actuator robots."""
        if self.agents.grid is not None:
            return self.agents.grid**2
        return len(self.agents.positions or ())

    @property
    def initial_positions(self) -> list[tuple[float, float]]:
        """Initial robot positions (domain lengths), indexed by robot id.

        Grid layout: robot ``a*n + b`` starts at ((a+1)/(n+1), (b+1)/(n+1)).
        """
        n = self.agents.grid
        if n is not None:
            pts = [((a + 1) / (n + 1), (b + 1) / (n + 1)) for a in range(n) for b in range(n)]
        else:
            pts = [(float(x), float(y)) for x, y in self.agents.positions or ()]
        j = self.agents.start_jitter
        if j > 0.0:
            off = stream(self.seed, "start-jitter").uniform(-j, j, (len(pts), 2))
            pts = [(min(max(x + dx, 0.0), 1.0), min(max(y + dy, 0.0), 1.0)) for (x, y), (dx, dy) in zip(pts, off)]
        return pts

    @property
    def steps(self) -> int:
        """Number of plant steps of the run: duration / plant.dt."""
        return round(self.duration / self.plant.dt)

    @property
    def start_step(self) -> int:
        """Plant step at which robots start acting: agents.start_time / plant.dt."""
        return round(self.agents.start_time / self.plant.dt)

    @property
    def period_steps(self) -> int:
        """Plant steps per control period: agents.control_period / plant.dt."""
        return round(self.agents.control_period / self.plant.dt)


SCHEMA: StrictSchema["Scenario", ScenarioError] = StrictSchema(Scenario, ScenarioError)
"""The scenario file's schema, read strictly (errors with file=None until attributed)."""

# --------------------------------------------------------------------------
# Rules across fields
# --------------------------------------------------------------------------

RK4_STABILITY_LIMIT = 2.785293563405282 / 8
"""Largest stable k*dt/h^2 for classical RK4 on the 2-D 5-point Laplacian.

The Laplacian's spectrum reaches -8k/h^2; RK4's stability interval on the
negative real axis ends at -2.78529 (forward Euler's at -2, giving 1/4).
"""
EULER_STABILITY_LIMIT = 0.25
"""Largest stable k*dt/h^2 for forward Euler on the 2-D 5-point Laplacian."""

_MULTIPLE_RTOL = 1e-9


def _walk_floats(obj: Any, path: KeyPath) -> Iterator[tuple[KeyPath, float]]:
    """Every float in a validated struct tree, with its path."""
    if isinstance(obj, msgspec.Struct):
        for name in obj.__struct_fields__:
            yield from _walk_floats(getattr(obj, name), path + (name,))
    elif isinstance(obj, tuple):
        for i, x in enumerate(obj):
            yield from _walk_floats(x, path + (i,))
    elif isinstance(obj, float):
        yield path, obj


def _whole_steps(value: float, dt: float) -> int | None:
    """value / dt if it is a whole number (within 1e-9 relative), else None."""
    ratio = value / dt
    if not math.isfinite(ratio):
        return None
    n = round(ratio)
    return n if abs(value - n * dt) <= _MULTIPLE_RTOL * max(abs(value), dt) else None


def _check_semantics(s: Scenario) -> None:
    """Cross-field rules; raise ScenarioError (file=None) on the first broken one."""
    for path, x in _walk_floats(s, ()):
        if not math.isfinite(x):
            raise ScenarioError.at(path, x, "must be finite")

    a = s.agents
    if a.grid is None and a.positions is None:
        raise ScenarioError.at(
            ("agents", "grid"),
            NOVALUE,
            "not set; set exactly one of agents.grid (n for an n x n grid) or agents.positions ([[x, y], ...])",
        )
    if a.grid is not None and a.positions is not None:
        raise ScenarioError.at(
            ("agents", "grid"), a.grid, "agents.grid and agents.positions are both set; set exactly one"
        )

    dt = s.plant.dt
    for path, value, min_steps in (
        (("duration",), s.duration, 1),
        (("agents", "start_time"), a.start_time, 0),
        (("agents", "control_period"), a.control_period, 1),
    ):
        n = _whole_steps(value, dt)
        if n is None or n < min_steps:
            raise ScenarioError.at(path, value, f"must be a whole multiple of plant.dt = {fmt_num(dt)} s")

    _check_comm_and_faults(s)
    _check_obstacles(s)

    limit = EULER_STABILITY_LIMIT if s.plant.integrator == "euler" else RK4_STABILITY_LIMIT
    h = s.plant.h
    courant = s.plant.diffusivity * dt / (h * h)
    if not courant <= limit:
        dt_max = limit * h * h / s.plant.diffusivity
        raise ScenarioError.at(
            ("plant", "dt"),
            dt,
            f"unstable with integrator {s.plant.integrator!r}: diffusivity*dt/h^2 = {courant:.4g} "
            f"exceeds {limit:.4g}; need plant.dt <= {dt_max:.4g} s (h = 1/{s.plant.intervals})",
        )


def _check_agent_id(path: KeyPath, agent: int, n: int) -> None:
    if agent >= n:
        raise ScenarioError.at(path, agent, f"no such agent; agent ids are 0..{n - 1} (n_agents = {n})")


def _check_comm_and_faults(s: Scenario) -> None:
    """[comm] and [faults]: agent ids exist, windows are windows, kills are in the run."""
    n = s.n_agents
    for i, link in enumerate(s.comm.links):
        for name in ("sender", "receiver"):
            agent = getattr(link, name)
            if agent is not None:
                _check_agent_id(("comm", "links", i, name), agent, n)
        if link.sender is not None and link.sender == link.receiver:
            raise ScenarioError.at(("comm", "links", i, "receiver"), link.receiver,
                               "a robot does not hear its own beacon; receiver must differ from sender")
    owner: dict[int, int] = {}
    for i, o in enumerate(s.agents.overrides or ()):
        for j, agent in enumerate(o.ids):
            _check_agent_id(("agents", "overrides", i, "ids", j), agent, n)
            if agent in owner:
                raise ScenarioError.at(("agents", "overrides", i, "ids", j), agent,
                                   f"robot {agent} is already in agents.overrides[{owner[agent]}]")
            owner[agent] = i
        if o.controller is None and o.controller_params is None:
            raise ScenarioError.at(("agents", "overrides", i), NOVALUE, "sets neither controller nor controller_params")
    killed: dict[int, int] = {}
    for i, k in enumerate(s.faults.kill):
        _check_agent_id(("faults", "kill", i, "agent"), k.agent, n)
        if k.agent in killed:
            raise ScenarioError.at(("faults", "kill", i, "agent"), k.agent,
                               f"already killed by faults.kill[{killed[k.agent]}]")
        killed[k.agent] = i
        if not k.at < s.duration:
            raise ScenarioError.at(("faults", "kill", i, "at"), k.at,
                               f"must be < duration = {fmt_num(s.duration)} s (the kill would never happen)")
        if _whole_steps(k.at, s.plant.dt) is None:
            raise ScenarioError.at(("faults", "kill", i, "at"), k.at,
                                   f"must be a whole multiple of plant.dt = {fmt_num(s.plant.dt)} s")
    for i, b in enumerate(s.faults.blackout):
        _check_agent_id(("faults", "blackout", i, "agent"), b.agent, n)
        if not b.end > b.start:
            raise ScenarioError.at(("faults", "blackout", i, "end"), b.end,
                               f"must be > faults.blackout[{i}].start = {fmt_num(b.start)} s")


def _check_obstacles(s: Scenario) -> None:
    """[[obstacles]]: each shape has what it needs, one kind of motion; [avoidance] r_max > r_min."""
    for i, o in enumerate(s.obstacles):
        here = ("obstacles", i)
        if o.shape == "circle" and not o.radius > 0:
            raise ScenarioError.at(here + ("radius",), o.radius, "a circle needs radius > 0 (length)")
        if o.shape in ("rectangle", "chamfered") and o.size is None:
            raise ScenarioError.at(here + ("size",), NOVALUE, f"not set; a {o.shape} needs size = [width, height] (length)")
        if o.shape == "chamfered" and o.size is not None and not 0 < o.chamfer < min(o.size) / 2:
            raise ScenarioError.at(here + ("chamfer",), o.chamfer,
                               f"must be in (0, {fmt_num(min(o.size) / 2)}) (half the shorter side of size, length)")
        if o.shape == "polygon":
            if len(o.vertices) < 3:
                raise ScenarioError.at(here + ("vertices",), list(o.vertices), "a polygon needs at least 3 vertices")
            if abs(polygon_area2(o.vertices)) < 1e-12:
                raise ScenarioError.at(here + ("vertices",), list(o.vertices), "the polygon has no area")
        if o.shape != "circle" and o.radius:
            raise ScenarioError.at(here + ("radius",), o.radius, f"only a circle has a radius (shape = {o.shape!r})")
        if o.velocity is not None and o.waypoints:
            raise ScenarioError.at(here + ("velocity",), list(o.velocity),
                               "set either velocity (constant velocity) or waypoints, not both")
        if o.waypoints and not o.speed > 0:
            raise ScenarioError.at(here + ("speed",), o.speed, "waypoints need speed > 0 (length/s)")
        if o.loop and not o.waypoints:
            raise ScenarioError.at(here + ("loop",), True, "loop needs waypoints")
    a = s.avoidance
    if not a.r_max > a.r_min:
        raise ScenarioError.at(("avoidance", "r_max"), a.r_max, f"must be > avoidance.r_min = {fmt_num(a.r_min)} (grid spacings)")


# --------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------

_EXCLUSIVE: dict[KeyPath, KeyPath] = {("agents", "grid"): ("agents", "positions"),
                                      ("agents", "positions"): ("agents", "grid")}
"""Setting one of these keys by --set removes the other (one agent layout)."""


def _convert(raw: Any) -> Scenario:
    """Validate a raw dict into a Scenario; ScenarioError with file=None."""
    if not isinstance(raw, Mapping):
        raise ScenarioError(None, None, raw, f"expected a table of scenario keys, got {kind(raw)}")
    token = _CONVERTING.set(True)
    try:
        return SCHEMA.convert(raw)
    finally:
        _CONVERTING.reset(token)


def _revalidate(s: Scenario) -> None:
    """Validate a Scenario built in Python by passing it through the loader."""
    try:
        builtins = msgspec.to_builtins(s)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(None, None, NOVALUE, f"not a valid scenario: {exc}") from None
    _convert(builtins)


def _build(raw: Any, file: str | None, origins: Mapping[KeyPath, str]) -> Scenario:
    try:
        return _convert(raw)
    except ScenarioError as err:
        raise err.with_file(blame(err, origins, file)) from None


def load_scenario(
    path: "os.PathLike[str] | str", overrides: Sequence[str] = (), seed: int | None = None
) -> Scenario:
    """Read, override and validate a scenario file.

    Args:
        path: the TOML scenario file.
        overrides: ``--set`` strings ``dotted.key=TOMLVALUE`` applied in order,
            each replacing one key (``agents.grid=3``, ``clock.mode=realtime``,
            ``plant.sources=[{position=[0.3,0.6], rate=20.0, decay=1.0}]``,
            ``plant.sources[0].rate=10``). Setting ``agents.grid`` removes
            ``agents.positions`` and vice versa.
        seed: if given, replaces the scenario's ``seed``.

    Raises:
        ScenarioError: naming the file (or ``--set`` / ``--seed``), the key
            and the value.
    """
    file = os.fspath(path)
    raw = read_toml(file, ScenarioError, "scenario file")
    origins: dict[KeyPath, str] = {}
    apply_overrides(SCHEMA, raw, overrides, origins, _EXCLUSIVE)
    if seed is not None:
        raw["seed"] = seed
        origins[("seed",)] = "--seed"
    return _build(raw, file, origins)


def scenario_from_dict(raw: dict[str, Any], source: str, overrides: Sequence[str] = ()) -> Scenario:
    """Validate a plain dict (TOML/JSON data) into a Scenario, after ``--set`` overrides.

    ``source`` names where the data came from; it prefixes error messages (an error
    in a key an override set names ``--set``). ``raw`` itself is not changed.
    """
    origins: dict[KeyPath, str] = {}
    if overrides:
        raw = copy.deepcopy(raw)
        apply_overrides(SCHEMA, raw, overrides, origins, _EXCLUSIVE)
    return _build(raw, source, origins)


_USER_TABLES = frozenset({"controller_params"})
"""Keys whose tables are handed to a controller as the user wrote them: a null inside is
the user's value, not an unset key, and is kept."""


def _drop_none(obj: Any) -> Any:
    """``obj`` without its unset (None) keys, in every table but a :data:`_USER_TABLES` one."""
    if isinstance(obj, dict):
        return {k: v if k in _USER_TABLES else _drop_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list):
        return [_drop_none(v) for v in obj]
    return obj


def scenario_to_dict(s: Scenario) -> dict[str, Any]:
    """The fully resolved scenario (every key, defaults included) as JSON data.

    Arrays are lists; the unset one of agents.grid / agents.positions is
    omitted. ``scenario_from_dict(scenario_to_dict(s), ...) == s``.
    """
    return _drop_none(msgspec.json.decode(msgspec.json.encode(s)))


def schema_rows() -> list[dict[str, str]]:
    """One row per scenario key: key, type, default, range, unit, meaning
    (:func:`diffmas.scenario.config.keys_table.schema_rows`)."""
    return keys_table.schema_rows(SCHEMA.info)


def schema_markdown() -> str:
    """The scenario's key reference as a Markdown table (embedded in scenarios/README.md)."""
    return keys_table.schema_markdown(SCHEMA.info)


if __name__ == "__main__":  # python -m diffmas.scenario.root: print the key reference
    print(schema_markdown(), end="")
