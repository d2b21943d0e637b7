"""Sweeps: many scenario runs, one comparison table (the pure parts of ``diffmas sweep``).

A *sweep file* (TOML) lists runs -- a scenario file, ``--set`` overrides, seeds -- and
names the baseline row the table is relative to, the reference values it is compared
against (the paper's Table III) and the comparison plots. It is validated as strictly as
a scenario (:mod:`diffmas.scenario`, whose machinery it reuses): unknown keys are errors
that suggest the nearest valid key, every value is type- and range-checked, and every run's
scenario is loaded through :func:`~diffmas.scenario.load_scenario` with its overrides, so
a bad ``set`` entry is reported against the sweep file, the run and the key.

Pure: no processes, no plots. :func:`load_sweep` reads files; :func:`build_table` turns
per-run metrics into the ``table.json`` data; :func:`table_markdown` renders ``table.md``.
Reference values: :data:`PAPER_TABLE_III`, :data:`PAPER_TABLE_I` (seed 001).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, Optional

import msgspec
import msgspec.inspect as mi
import msgspec.structs
from msgspec import Meta

from .scenario import (
    _NOVALUE,
    KeyPath,
    Scenario,
    ScenarioError,
    _fields,
    _fmt,
    _key,
    _m,
    _non_none,
    _read_toml,
    _translate as _translate_with,
    _unwrap,
    load_scenario,
)

__all__ = [
    "METRICS",
    "PAPER_TABLE_I",
    "PAPER_TABLE_III",
    "GridAxis",
    "GridRow",
    "LINE_METRICS",
    "LinePlot",
    "expand_grid",
    "line_points",
    "row_line",
    "row_params",
    "PlannedRun",
    "Sweep",
    "SweepError",
    "SweepPlan",
    "build_table",
    "load_sweep",
    "plan_sweep",
    "run_name",
    "sweep_schema_markdown",
    "table_markdown",
]

METRICS = ("P_max", "t_max", "P_final", "P_integ")
"""The four metrics of Table III, in its column order."""

# --------------------------------------------------------------------------
# Reference values (seed 001: Chao, Chen & Ren, the grouping study)
# --------------------------------------------------------------------------

PAPER_TABLE_III: dict[str, dict[str, float]] = {
    label: dict(zip(METRICS, values))
    for label, values in {
        "1x1 static": (100.0, 100.0, 100.0, 100.0),
        "2x2 static": (77.4, 74.9, 44.4, 68.5),
        "2x2 mobile": (71.0, 59.8, 32.0, 57.4),
        "3x3 static": (77.8, 74.3, 44.3, 68.5),
        "3x3 mobile": (71.1, 58.4, 23.5, 50.1),
        "4x4 static": (75.3, 72.3, 41.6, 65.9),
        "4x4 mobile": (68.2, 57.6, 16.7, 46.3),
        "9x9 static": (74.8, 73.1, 41.2, 65.5),
        "9x9 mobile": (72.3, 63.7, 30.2, 58.7),
    }.items()
}
"""Table III: P_max, t_max, P_final, P_integ in % of the 1x1 static run."""

PAPER_TABLE_I: dict[str, dict[str, float]] = {
    "2x2 mobile": {"wall_s": 510.0, "P_final": 3.3994},
    "3x3 mobile": {"wall_s": 582.0, "P_final": 0.7046},
    "4x4 mobile": {"wall_s": 615.0, "P_final": 0.3372},
}
"""Table I: 'time for simulation' (s, MATLAB/Simulink on a P4 2.6 GHz, 256 MB) and
'remaining pollutants' (absolute P(5 s)) of the CVT runs of Fig. 4."""

REFERENCES = {"table-iii": (PAPER_TABLE_III, PAPER_TABLE_I)}

# --------------------------------------------------------------------------
# Schema
# --------------------------------------------------------------------------

_Label = Annotated[str, Meta(min_length=1, max_length=64)]
_File = Annotated[str, Meta(min_length=1)]
_Seed = Annotated[int, Meta(ge=0)]


class GridAxis(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """One axis of a row's parameter grid: a scenario key and the values it takes."""

    key: Annotated[str, _m("scenario key set on this axis (as in --set, e.g. \"comm.loss.p\")",
                           pattern=r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")]
    values: Annotated[
        Annotated[tuple[float | int | bool | str, ...], Meta(min_length=1, max_length=64)],
        _m("the values, in order; the row is run once per value (per combination of its axes)"),
    ]
    name: Annotated[
        Optional[_Label], _m("short name in the expanded labels (default: the key's last part)")
    ] = None


class SweepRun(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """One row of the table: a scenario, its overrides, and the seeds it runs with."""

    label: Annotated[_Label, _m("row label in table.json / table.md (e.g. \"4x4 mobile\")")]
    scenario: Annotated[
        Optional[_File], _m("scenario file, relative to the sweep file (default: the sweep's scenario)")
    ] = None
    overrides: Annotated[
        tuple[str, ...], _m("--set overrides KEY=VALUE applied to the scenario, in order"),
    ] = msgspec.field(default=(), name="set")
    seeds: Annotated[
        Optional[Annotated[tuple[_Seed, ...], Meta(min_length=1, max_length=64)]],
        _m("run once per seed; the table gives mean and std (default: the scenario's seed)"),
    ] = None
    line: Annotated[
        Optional[_Label], _m("family of rows drawn as one line in line plots (default: the label)")
    ] = None
    grid: Annotated[
        tuple[GridAxis, ...],
        _m("parameter grid ([[runs.grid]] tables): the row becomes one row per combination, "
           "labelled \"LABEL NAME=VALUE ...\", its set followed by KEY=VALUE"),
    ] = ()


class GridRow(SweepRun, frozen=True, kw_only=True):
    """A row expanded from a grid (not a sweep-file table): its grid values."""

    params: tuple[tuple[str, Any], ...] = ()


def row_params(r: SweepRun) -> dict[str, Any]:
    """The grid values of a row (empty for a row without a grid)."""
    return dict(r.params) if isinstance(r, GridRow) else {}


def row_line(r: SweepRun) -> str:
    """The line-plot family of a row."""
    return r.line or r.label


class PollutionPlot(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """One P(t) figure: the series of some rows overlaid."""

    file: Annotated[str, _m("PNG file name in the output directory", pattern=r"^[A-Za-z0-9_.-]+\.png$")]
    rows: Annotated[tuple[_Label, ...], _m("row labels to overlay (empty: every row)")] = ()
    title: Annotated[str, _m("figure title")] = ""


LINE_METRICS = METRICS + ("drop_ratio", "cell_error", "mean_neighbours", "mean_radius", "certification_rate")
"""What a line plot can draw: Table III's four and the radio's measurements (metrics.json comm)."""

EXTRA_METRICS = LINE_METRICS[len(METRICS):]


class LinePlot(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Metrics against a grid value or the group size: one line per family, bands = mean +- std over seeds."""

    file: Annotated[str, _m("PNG file name in the output directory", pattern=r"^[A-Za-z0-9_.-]+\.png$")]
    x: Annotated[str, _m("x axis: a grid key of the rows, or \"n_agents\" (the group size)", min_length=1)]
    series: Annotated[
        Optional[str], _m("one line per value of this grid key (and per line family); default: per family")
    ] = None
    metrics: Annotated[
        Annotated[tuple[Literal[LINE_METRICS], ...], Meta(min_length=1, max_length=9)],  # type: ignore[valid-type]
        _m("one panel per metric: P_max, t_max, P_final, P_integ, drop_ratio, cell_error, mean_neighbours, "
           "mean_radius, certification_rate"),
    ] = ("P_final",)
    relative: Annotated[bool, _m("Table III metrics in % of the baseline (false: absolute)")] = True
    bands: Annotated[bool, _m("shade mean +- std over seeds")] = True
    rows: Annotated[tuple[_Label, ...], _m("line families (runs[].line or label) to draw (empty: every grid row)")] = ()
    title: Annotated[str, _m("figure title")] = ""


class PlotConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """The comparison plots."""

    enabled: Annotated[bool, _m("write the comparison plots")] = True
    pollution: Annotated[
        tuple[PollutionPlot, ...], _m("P(t) figures ([[plots.pollution]] tables)")
    ] = (PollutionPlot(file="pollution.png"),)
    trajectories: Annotated[
        Optional[tuple[_Label, ...]],
        _m("rows whose trajectories are drawn over their final Voronoi cells (default: every mobile row)"),
    ] = None
    layout: Annotated[
        Optional[_Label], _m("row whose initial layout (robots, sensors, sources) is drawn (default: none)")
    ] = None
    bars: Annotated[bool, _m("bar chart of the table (ours, the reference, error bars over seeds)")] = True
    lines: Annotated[
        tuple[LinePlot, ...], _m("metric-against-parameter figures ([[plots.lines]] tables)")
    ] = ()


class Sweep(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A validated sweep description."""

    name: Annotated[str, _m("sweep name (default output directory out/<name>)", min_length=1)]
    description: Annotated[str, _m("what the sweep studies")] = ""
    baseline: Annotated[_Label, _m("label of the row the table is relative to (its values are 100 %)")]
    reference: Annotated[
        Literal["none", "table-iii"],
        _m("reference values to compare with: table-iii = the paper's Table III (and Table I)"),
    ] = "none"
    scenario: Annotated[
        Optional[_File], _m("default scenario file of every run, relative to the sweep file")
    ] = None
    runner: Annotated[
        Literal["processes", "inprocess"],
        _m("processes: each run over real processes (as diffmas run); inprocess: the in-memory bus"),
    ] = "processes"
    jobs: Annotated[int, _m("how many runs execute at once", ge=1, le=16)] = 2
    run_timeout: Annotated[
        float, _m("wall time a run may take before it is interrupted (and retried)", "wall s", gt=0)
    ] = 300.0
    retries: Annotated[int, _m("how often a failed or timed-out run is started again", ge=0, le=5)] = 1
    plots: PlotConfig = msgspec.field(default_factory=PlotConfig)
    runs: Annotated[tuple[SweepRun, ...], _m("the rows ([[runs]] tables)", min_length=1)]


_SCHEMA: mi.StructType = mi.type_info(Sweep)  # type: ignore[assignment]
_SCENARIO_KEYS = frozenset(Scenario.__struct_fields__) - {"name"}

# --------------------------------------------------------------------------
# Errors (the scenario loader's, so messages read the same way)
# --------------------------------------------------------------------------


class SweepError(ScenarioError):
    """A sweep file could not be read or is invalid (file, key and value named)."""


def _error(file: str, path: KeyPath, value: Any, problem: str) -> SweepError:
    key = _key(path)
    head = key if value is _NOVALUE else f"{key} = {_fmt(value)}"
    return SweepError(file, key, value, f"{head}: {problem}", path)


def _explain(value: Any, reason: str) -> Optional[str]:
    if isinstance(value, str) and "regex" in reason:
        return "must be a plain file name ending in .png (letters, digits, _ . -)"
    return None


def _translate(exc: msgspec.ValidationError, raw: Any, file: str) -> SweepError:
    """The scenario loader's translation of a msgspec error, over the sweep schema."""
    err = _translate_with(exc, raw, schema=_SCHEMA, error=lambda p, v, problem: _error(file, p, v, problem),
                          explain=_explain)
    assert isinstance(err, SweepError)
    return err


def _check_unknown(raw: Mapping[Any, Any], t: mi.StructType, prefix: KeyPath, file: str) -> None:
    """Unknown keys are errors suggesting the nearest key of the same table."""
    import difflib

    fields = _fields(t)
    for k, v in raw.items():
        if not isinstance(k, str) or k not in fields:
            match = difflib.get_close_matches(str(k), list(fields), n=1, cutoff=0.6)
            near = difflib.get_close_matches(str(k), list(fields), n=1, cutoff=0.8)
            if near:
                hint = f"did you mean {_key(prefix + (near[0],))}?"
            elif str(k) in _SCENARIO_KEYS and (prefix == () or prefix[:1] == ("runs",)):
                example = f"{k}=VALUE" if str(k) in ("seed", "duration") else f"{k}.KEY=VALUE"
                hint = f"{k} is a scenario key; set it per run: set = [\"{example}\"]"
            elif match:
                hint = f"did you mean {_key(prefix + (match[0],))}?"
            else:
                hint = "valid keys here: " + ", ".join(fields)
            path = prefix + (str(k),)
            raise SweepError(file, _key(path), v, f"unknown key {_key(path)}; {hint}", path)
        for m in _non_none(fields[k].type):
            m = _unwrap(m)[0]
            if isinstance(m, mi.StructType) and isinstance(v, Mapping):
                _check_unknown(v, m, prefix + (k,), file)
            elif isinstance(m, mi.VarTupleType) and isinstance(v, (list, tuple)):
                item = _unwrap(m.item_type)[0]
                if isinstance(item, mi.StructType):
                    for i, x in enumerate(v):
                        if isinstance(x, Mapping):
                            _check_unknown(x, item, prefix + (k, i), file)


# --------------------------------------------------------------------------
# Loading and planning
# --------------------------------------------------------------------------


def run_name(label: str) -> str:
    """Directory name of a row under DIR/runs/: '4x4 mobile' -> '4x4-mobile'."""
    slug = re.sub(r"[^A-Za-z0-9_.-]+", "-", label).strip("-.")
    return slug or "run"


def _read(file: str) -> dict[str, Any]:
    return _read_toml(file, SweepError, "sweep file")


def _value_text(v: Any) -> str:
    """A grid value as --set text (and in labels): true/false, repr of numbers, strings as they are."""
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v) if isinstance(v, float) else str(v)


def expand_grid(sw: Sweep, file: str) -> Sweep:
    """Each row with a grid becomes one :class:`GridRow` per combination of its axes (first axis outermost)."""
    import itertools

    if not any(r.grid for r in sw.runs):
        return sw
    runs: list[SweepRun] = []
    for i, r in enumerate(sw.runs):
        if not r.grid:
            runs.append(r)
            continue
        keys = [a.key for a in r.grid]
        for j, a in enumerate(r.grid):
            if a.key in keys[:j]:
                raise _error(file, ("runs", i, "grid", j, "key"), a.key, "key already on another axis of this row")
            if len(set(map(_value_text, a.values))) != len(a.values):
                raise _error(file, ("runs", i, "grid", j, "values"), list(a.values), "values must be distinct")
        names = [a.name or a.key.rsplit(".", 1)[-1] for a in r.grid]
        for combo in itertools.product(*(a.values for a in r.grid)):
            label = r.label + " " + " ".join(f"{n}={_value_text(v)}" for n, v in zip(names, combo))
            sets = r.overrides + tuple(f"{k}={_value_text(v)}" for k, v in zip(keys, combo))
            runs.append(GridRow(label=label, scenario=r.scenario, overrides=sets, seeds=r.seeds,
                                line=r.line or r.label, params=tuple(zip(keys, combo))))
    if len(runs) > 1024:
        raise _error(file, ("runs",), _NOVALUE, f"the grids expand to {len(runs)} rows (at most 1024)")
    return msgspec.structs.replace(sw, runs=tuple(runs))


def _check_semantics(sw: Sweep, file: str) -> None:
    labels: dict[str, int] = {}
    names: dict[str, int] = {}
    for i, r in enumerate(sw.runs):
        path = ("runs", i, "label")
        if r.label in labels:
            raise _error(file, path, r.label, f"duplicate label (also runs[{labels[r.label]}].label)")
        n = run_name(r.label)
        if n in names:
            other = sw.runs[names[n]].label
            raise _error(file, path, r.label, f"names the same run directory runs/{n} as {other!r}")
        labels[r.label], names[n] = i, i
        if r.scenario is None and sw.scenario is None:
            raise _error(file, ("runs", i, "scenario"), _NOVALUE,
                         "not set, and the sweep has no default scenario; set runs[].scenario or scenario")
        if r.seeds is not None and len(set(r.seeds)) != len(r.seeds):
            raise _error(file, ("runs", i, "seeds"), list(r.seeds), "seeds must be distinct")
    known = ", ".join(repr(x) for x in labels)

    def need(path: KeyPath, label: str) -> None:
        if label not in labels:
            raise _error(file, path, label, f"not a row label; the rows are {known}")

    need(("baseline",), sw.baseline)
    p = sw.plots
    files: dict[str, int] = {}
    for j, fig in enumerate(p.pollution):
        if fig.file in files or fig.file in _RESERVED_PNG:
            raise _error(file, ("plots", "pollution", j, "file"), fig.file, "file name already used by another plot")
        files[fig.file] = j
        for k, label in enumerate(fig.rows):
            need(("plots", "pollution", j, "rows", k), label)
    for k, label in enumerate(p.trajectories or ()):
        need(("plots", "trajectories", k), label)
    if p.layout is not None:
        need(("plots", "layout"), p.layout)
    grid_keys = {k for r in sw.runs for k in row_params(r)}
    families = {row_line(r) for r in sw.runs if row_params(r)}
    for j, fig in enumerate(p.lines):
        where = ("plots", "lines", j)
        if fig.file in files or fig.file in _RESERVED_PNG:
            raise _error(file, where + ("file",), fig.file, "file name already used by another plot")
        files[fig.file] = j
        for key, what in (("x", fig.x), ("series", fig.series)):
            if what is None or what in grid_keys or (key == "x" and what == "n_agents"):
                continue
            have = ", ".join(repr(k) for k in sorted(grid_keys)) or "none"
            raise _error(file, where + (key,), what, f"not a grid key of the rows (grid keys: {have}"
                         + (', or "n_agents")' if key == "x" else ")"))
        if fig.series is not None and fig.series == fig.x:
            raise _error(file, where + ("series",), fig.series, "the same key as x")
        for k, fam in enumerate(fig.rows):
            if fam not in families:
                raise _error(file, where + ("rows", k), fam, "not the line (or label) of a grid row; they are "
                             + ", ".join(repr(x) for x in sorted(families)))


_RESERVED_PNG = ("table.png", "trajectories.png", "layout.png")
"""Plot files the sweep writes itself (pollution plots may not take these names)."""


def load_sweep(path: "os.PathLike[str] | str") -> Sweep:
    """Read and validate a sweep file (its runs' scenarios are loaded by :func:`plan_sweep`)."""
    file = os.fspath(path)
    raw = _read(file)
    _check_unknown(raw, _SCHEMA, (), file)
    try:
        sw = msgspec.convert(raw, Sweep)
    except msgspec.ValidationError as exc:
        raise _translate(exc, raw, file) from None
    sw = expand_grid(sw, file)
    _check_semantics(sw, file)
    return sw


@dataclass(frozen=True)
class PlannedRun:
    """One scenario run of a sweep (a row has one per seed)."""

    label: str
    index: int
    """Position of the row in the sweep file."""
    name: str
    """Directory under DIR/runs/."""
    scenario: Scenario
    scenario_file: str
    overrides: tuple[str, ...]
    seed: Optional[int]


@dataclass(frozen=True)
class SweepPlan:
    sweep: Sweep
    file: str
    runs: tuple[PlannedRun, ...]

    @property
    def labels(self) -> list[str]:
        return [r.label for r in self.sweep.runs]


def plan_sweep(sweep: Sweep, file: "os.PathLike[str] | str") -> SweepPlan:
    """Load every run's scenario (with its overrides and seed); errors name sweep file and run.

    A scenario error is reported as ``SWEEP: runs[i] ("label"): <the scenario loader's
    message>``, which names the scenario file (or ``set``) and the key and value.
    """
    file = os.fspath(file)
    base = Path(file).parent
    out: list[PlannedRun] = []
    for i, r in enumerate(sweep.runs):
        scen = r.scenario or sweep.scenario
        assert scen is not None  # checked by load_sweep
        where = ("runs", i, "scenario") if r.scenario else ("scenario",)
        scen_path = base / scen
        if not scen_path.is_file():
            raise _error(file, where, scen, f"no such scenario file ({scen_path})")
        seeds: Sequence[Optional[int]] = r.seeds if r.seeds is not None else (None,)
        for seed in seeds:
            try:
                s = load_scenario(scen_path, r.overrides, seed)
            except ScenarioError as exc:
                origin = f"runs[{i}].set" if exc.file == "--set" else (exc.file or str(scen_path))
                detail = f"runs[{i}] ({r.label!r}): {origin}: {exc.detail}"
                raise SweepError(file, exc.key, exc.value, detail) from None
            if s.clock.mode != "lockstep":
                raise SweepError(file, "clock.mode", s.clock.mode,
                                 f"runs[{i}] ({r.label!r}): clock.mode = {s.clock.mode!r}: "
                                 "a sweep runs lockstep scenarios only")
            name = run_name(r.label) + (f"-seed{seed}" if r.seeds is not None and len(r.seeds) > 1 else "")
            out.append(PlannedRun(r.label, i, name, s, str(scen_path), r.overrides, seed))
    return SweepPlan(sweep, file, tuple(out))


# --------------------------------------------------------------------------
# The table
# --------------------------------------------------------------------------


def _mean_std(xs: Sequence[float]) -> tuple[float, float]:
    n = len(xs)
    mean = sum(xs) / n
    std = math.sqrt(sum((x - mean) ** 2 for x in xs) / (n - 1)) if n > 1 else 0.0
    return mean, std


def _pct(x: float, base: float) -> Optional[float]:
    """x in % of base; None (undefined) when the baseline value is 0."""
    return 100.0 * x / base if base else None


def _pair_key(scenario: Mapping[str, Any]) -> str:
    """A scenario with name, seed and agents.mobile removed: equal keys = a static/mobile pair."""
    import json

    s = {k: v for k, v in scenario.items() if k not in ("name", "seed")}
    s["agents"] = {k: v for k, v in s.get("agents", {}).items() if k != "mobile"}
    return json.dumps(s, sort_keys=True)


def _comm_value(m: Mapping[str, Any], k: str) -> Optional[float]:
    """A radio measurement of a run's metrics.json (None if the run has none)."""
    c = m.get("comm") or {}
    v = c.get(k)
    if k == "cell_error":
        v = v.get("mean") if isinstance(v, Mapping) else None
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def line_points(table: Mapping[str, Any], fig: "LinePlot", metric: str) -> dict[str, list[tuple[float, float, float]]]:
    """The points of one panel of a line plot: {line name: [(x, mean, std), ...] sorted by x}.

    A line is a family (``runs[].line``, default the row's label) and, with ``series``, one
    value of that grid key; ``std`` is over the row's seeds (0 with one seed). Rows without
    the metric (e.g. cell_error without comm.diagnostics) are left out.
    """
    out: dict[str, list[tuple[float, float, float]]] = {}
    families = set(fig.rows)
    for label, r in table["rows"].items():
        params = r.get("params")
        if not params or (families and r["line"] not in families):
            continue
        x = r["n_agents"] if fig.x == "n_agents" else params.get(fig.x)
        if x is None or (fig.series is not None and fig.series not in params):
            continue
        if metric in METRICS:
            mean = r[metric] if fig.relative else r["absolute"][metric]
            std = (r.get("std") if fig.relative else r.get("std_absolute") or {})
            std = (std or {}).get(metric) or 0.0
        else:
            mean = r.get("comm", {}).get(metric)
            std = r.get("comm_std", {}).get(metric, 0.0)
        if mean is None:
            continue
        name = r["line"]
        if fig.series is not None:
            short = fig.series.rsplit(".", 1)[-1]
            v = params[fig.series]
            name = (f"{name}, " if len(families) != 1 and _several_families(table, fig) else "") + \
                f"{short} = {_value_text(v)}"
        out.setdefault(name, []).append((float(x), float(mean), float(std)))
    return {k: sorted(v) for k, v in out.items()}


def _several_families(table: Mapping[str, Any], fig: "LinePlot") -> bool:
    fams = {r["line"] for r in table["rows"].values() if r.get("params")}
    return len(set(fig.rows) or fams) > 1


def build_table(
    sweep: Sweep,
    results: Mapping[str, Sequence[Mapping[str, Any]]],
    *,
    wall: Optional[Mapping[str, Any]] = None,
) -> dict[str, Any]:
    """The ``table.json`` data from each row's metrics (one metrics dict per seed).

    ``results[label]`` is a list of metrics (``metrics.json`` contents: P_max, t_max,
    P_final, P_integ, n_agents, mobile, seed, resolved_scenario, wall_s). Each row gets
    its metrics in % of the baseline row's (mean over seeds), the absolute values, and
    -- with more than one seed -- the standard deviations; with a reference, the
    reference values and our deviation from them (percentage points).
    """
    base_runs = results[sweep.baseline]
    base = {k: _mean_std([m[k] for m in base_runs])[0] for k in METRICS}
    ref3, ref1 = REFERENCES.get(sweep.reference, ({}, {}))
    rows: dict[str, Any] = {}
    devs: list[tuple[float, str, str]] = []
    cells: list[tuple[str, str]] = []
    for r in sweep.runs:
        ms = results[r.label]
        row: dict[str, Any] = {}
        absolute: dict[str, float] = {}
        std_abs: dict[str, float] = {}
        for k in METRICS:
            mean, std = _mean_std([float(m[k]) for m in ms])
            absolute[k], std_abs[k] = mean, std
            row[k] = _pct(mean, base[k])
        row["absolute"] = absolute
        if len(ms) > 1:
            row["std"] = {k: _pct(std_abs[k], base[k]) for k in METRICS}
            row["std_absolute"] = std_abs
        row["seeds"] = [m.get("seed") for m in ms]
        row["n_agents"] = ms[0].get("n_agents")
        row["mobile"] = ms[0].get("mobile")
        params = row_params(r)
        if params:
            row["params"] = params
            row["line"] = row_line(r)
        extra: dict[str, float] = {}
        extra_std: dict[str, float] = {}
        for k in EXTRA_METRICS:
            xs = [v for v in (_comm_value(m, k) for m in ms) if v is not None]
            if xs:
                extra[k], extra_std[k] = _mean_std(xs)
        if extra:
            row["comm"] = extra
            if len(ms) > 1:
                row["comm_std"] = extra_std
        walls = [m["wall_s"]["total"] for m in ms if "wall_s" in m]
        if walls:
            row["wall_s"] = _mean_std(walls)[0]
        ref = ref3.get(r.label)
        if ref is not None:
            row["paper"] = dict(ref)
            row["deviation"] = {k: None if row[k] is None else row[k] - ref[k] for k in METRICS}
            if r.label != sweep.baseline:
                cells += [(r.label, k) for k in METRICS]
                devs += [(abs(d), r.label, k) for k, d in row["deviation"].items() if d is not None]
        rows[r.label] = row
    out: dict[str, Any] = {
        "sweep": sweep.name,
        "description": sweep.description,
        "baseline": sweep.baseline,
        "reference": sweep.reference,
        "metrics": list(METRICS),
        "units": {"rows": "% of the baseline row (mean over seeds)", "absolute": "P in rho (sum of readings), "
                  "t_max in s, P_integ in rho s", "deviation": "percentage points (ours - paper)"},
        "rows": rows,
        "findings": findings(sweep, results, rows),
    }
    if cells:
        worst = max(devs) if devs else (None, None, None)
        out["summary"] = {
            "cells": len(devs),
            "undefined_cells": len(cells) - len(devs),
            "mad": sum(d for d, _, _ in devs) / len(devs) if devs else None,
            "max_abs_deviation": worst[0],
            "max_cell": [worst[1], worst[2]],
            "cells_over_12": sum(d > 12.0 for d, _, _ in devs),
        }
    if ref1:
        out["table_i"] = {
            label: {"paper_wall_s": v["wall_s"], "wall_s": rows.get(label, {}).get("wall_s"),
                    "paper_P_final": v["P_final"], "P_final": rows.get(label, {}).get("absolute", {}).get("P_final")}
            for label, v in ref1.items() if label in rows
        }
    if wall is not None:
        out["wall"] = dict(wall)
    return out


def findings(sweep: Sweep, results: Mapping[str, Sequence[Mapping[str, Any]]],
             rows: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The paper's two findings, checked on this table.

    * mobile beats static: for each mobile row whose scenario equals a static row's but
      for ``agents.mobile``, lower P_final and P_integ;
    * the best mobile row (lowest P_final) is not the one with the most robots.
    """
    static: dict[str, str] = {}
    for r in sweep.runs:
        m = results[r.label][0]
        if not m.get("mobile") and "resolved_scenario" in m:
            static.setdefault(_pair_key(m["resolved_scenario"]), r.label)
    pairs = []
    for r in sweep.runs:
        m = results[r.label][0]
        if m.get("mobile") and "resolved_scenario" in m:
            other = static.get(_pair_key(m["resolved_scenario"]))
            if other is not None:
                mob, sta = rows[r.label]["absolute"], rows[other]["absolute"]
                pairs.append({"mobile": r.label, "static": other,
                              "P_final": mob["P_final"] < sta["P_final"], "P_integ": mob["P_integ"] < sta["P_integ"]})
    out: dict[str, Any] = {
        "mobile_beats_static": pairs,
        "mobile_beats_static_everywhere": bool(pairs) and all(p["P_final"] and p["P_integ"] for p in pairs),
    }
    mobile = [r.label for r in sweep.runs if rows[r.label].get("mobile")]
    if mobile:
        best = min(mobile, key=lambda x: rows[x]["absolute"]["P_final"])
        best_integ = min(mobile, key=lambda x: rows[x]["absolute"]["P_integ"])
        most = max(rows[x]["n_agents"] or 0 for x in mobile)
        out.update({
            "best_mobile_P_final": best,
            "best_mobile_P_integ": best_integ,
            "largest_mobile_agents": most,
            "best_mobile_is_largest": rows[best]["n_agents"] == most,
        })
    return out


def _num(x: Optional[float], spec: str = ".1f", sign: bool = False) -> str:
    if x is None:
        return "n/a"
    return format(x, ("+" if sign else "") + spec)


def _cell(row: Mapping[str, Any], k: str) -> str:
    v = _num(row[k])
    if "std" in row and row["std"][k] is not None:
        v += f" ± {row['std'][k]:.1f}"
    return v


def table_markdown(table: Mapping[str, Any]) -> str:
    """``table.md``: ours, the paper's and the deviation, cell by cell; then absolutes and wall times."""
    rows = table["rows"]
    ref = table["reference"] != "none"
    lines = [f"# {table['sweep']}", ""]
    if table.get("description"):
        lines += [table["description"].strip(), ""]
    lines += [f"Values in % of **{table['baseline']}**" + (" (mean ± std over seeds where a row has several)"
              if any("std" in r for r in rows.values()) else "") + "."]
    if ref:
        lines += ["Each cell: ours / paper (Table III) / deviation in percentage points.", ""]
        lines += ["| row | " + " | ".join(METRICS) + " |", "|---|" + "---|" * len(METRICS)]
        for label, r in rows.items():
            cells = []
            for k in METRICS:
                if "paper" in r:
                    cells.append(f"{_cell(r, k)} / {r['paper'][k]:.1f} / {_num(r['deviation'][k], sign=True)}")
                else:
                    cells.append(_cell(r, k))
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        s = table.get("summary")
        if s and s["mad"] is not None:
            lines += ["", f"Mean absolute deviation over {s['cells']} cells: **{s['mad']:.2f}** points; "
                      f"largest: **{s['max_abs_deviation']:.2f}** ({s['max_cell'][0]}, {s['max_cell'][1]}); "
                      f"cells over 12 points: {s['cells_over_12']}."
                      + (f" Undefined (baseline value 0): {s['undefined_cells']}." if s["undefined_cells"] else "")]
    else:
        lines += ["", "| row | agents | " + " | ".join(METRICS) + " |", "|---|---|" + "---|" * len(METRICS)]
        for label, r in rows.items():
            lines.append(f"| {label} | {r['n_agents']} | " + " | ".join(_cell(r, k) for k in METRICS) + " |")
    f = table["findings"]
    lines += ["", "## Findings", ""]
    if f["mobile_beats_static"]:
        ok = f["mobile_beats_static_everywhere"]
        lines.append(f"- Mobile beats static in P_final and P_integ for every pair: **{'yes' if ok else 'no'}**"
                     + ("" if ok else " (" + ", ".join(
                         p["mobile"] for p in f["mobile_beats_static"] if not (p["P_final"] and p["P_integ"])) + ")"))
    if "best_mobile_P_final" in f:
        lines.append(f"- Best mobile row by P_final: **{f['best_mobile_P_final']}** (by P_integ: "
                     f"{f['best_mobile_P_integ']}); the largest group ({f['largest_mobile_agents']} robots) is "
                     f"{'the best' if f['best_mobile_is_largest'] else '**not** the best'}.")
    grid = {label: r for label, r in rows.items() if r.get("params")}
    if grid:
        keys = list(dict.fromkeys(k for r in grid.values() for k in r["params"]))
        lines += ["", "## Grid", "", f"P in % of **{table['baseline']}**, mean ± std over seeds; drop ratio and "
                  "cell error (believed Δ true Voronoi cell, domain area; with comm.diagnostics) from metrics.json "
                  "`comm`.", "",
                  "| line | " + " | ".join(f"`{k}`" for k in keys) + " | agents | P_final (%) | P_integ (%) | "
                  "P_final | drop ratio | cell error |", "|---|" + "---|" * len(keys) + "---|---|---|---|---|---|"]

        def pm(r: Mapping[str, Any], k: str, spec: str) -> str:
            c, sd = r.get("comm", {}), r.get("comm_std", {})
            if k not in c:
                return ""
            return format(c[k], spec) + (f" ± {format(sd[k], spec)}" if k in sd else "")

        for label, r in grid.items():
            a, sd = r["absolute"], r.get("std_absolute")
            pf = format(a["P_final"], ".4f") + (f" ± {sd['P_final']:.4f}" if sd else "")
            lines.append(f"| {r['line']} | " + " | ".join(_value_text(r["params"][k]) if k in r["params"] else ""
                                                     for k in keys)
                         + f" | {r['n_agents']} | {_cell(r, 'P_final')} | {_cell(r, 'P_integ')} | {pf} | "
                         f"{pm(r, 'drop_ratio', '.3f')} | {pm(r, 'cell_error', '.4f')} |")
    lines += ["", "## Absolute values", "",
              "| row | agents | seeds | P_max | t_max (s) | P_final | P_integ | wall (s) |", "|---|---|---|---|---|---|---|---|"]
    for label, r in rows.items():
        a = r["absolute"]
        sd = r.get("std_absolute")

        def fmt(k: str, spec: str) -> str:
            return format(a[k], spec) + (f" ± {format(sd[k], spec)}" if sd else "")

        seeds = ", ".join(str(s) for s in r["seeds"])
        wall = f"{r['wall_s']:.1f}" if "wall_s" in r else ""
        lines.append(f"| {label} | {r['n_agents']} | {seeds} | {fmt('P_max', '.4f')} | {fmt('t_max', '.3f')} | "
                     f"{fmt('P_final', '.4f')} | {fmt('P_integ', '.3f')} | {wall} |")
    if table.get("table_i"):
        lines += ["", "## Table I counterpart: wall time per grouping", "",
                  "| row | wall here (s) | paper (s) | P_final here | paper's 'remaining pollutants' |",
                  "|---|---|---|---|---|"]
        for label, v in table["table_i"].items():
            w = f"{v['wall_s']:.1f}" if v["wall_s"] is not None else ""
            p = f"{v['P_final']:.4f}" if v["P_final"] is not None else ""
            lines.append(f"| {label} | {w} | {v['paper_wall_s']:.0f} | {p} | {v['paper_P_final']:.4f} |")
    w = table.get("wall")
    if w:
        lines += ["", f"Sweep wall time: **{w['total_s']:.1f} s** for {w['runs']} runs ({w['runner']}, "
                  f"{w['jobs']} at once); per-row wall time is each run's own `wall_s.total` "
                  "(measured while other runs shared the machine)."]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------
# Key reference (docs/reproduction.md embeds it)
# --------------------------------------------------------------------------


def sweep_schema_markdown() -> str:
    """The sweep file's keys as a Markdown table (the scenario reference's builder)."""
    from .scenario import schema_markdown

    return schema_markdown(_SCHEMA)


if __name__ == "__main__":  # python -m diffmas.sweep: print the sweep key reference
    print(sweep_schema_markdown(), end="")
