"""How much each modelling decision moves the grouping table (docs/reproduction.md).

    diffmas sensitivity [--sweep scenarios/paper/grouping.toml] [--jobs 2] [--only NAME ...]
                        [--json FILE]

(the verb: :mod:`diffmas.cli.sensitivity`).

For every *alternative* to one of the model's decisions (boundary condition, sensor
clipping, nodal point terms, the held command, cell model, integrator) it re-runs the
sweep's rows in-process and prints the table's deviation from the paper's Table III:
mean absolute deviation, the largest cell, and whether the paper's findings still hold.

Alternatives that are scenario keys (``plant.boundary``, ``sensors.clip_negative``,
``agents.cell``, ``plant.integrator``) are plain ``--set`` overrides. The others are not
settings of the simulator -- the model fixes them (docs/model.md) -- and are evaluated here by
a *variant* of the in-process closed loop: the same plant and agent nodes over the
in-memory bus (as :func:`diffmas.runs.inprocess.run_inprocess`), with the plant's grid,
bodies or spray replaced after construction. With no variant the loop equals
``run_inprocess`` exactly (a test checks it), and ``run_inprocess`` equals the
multi-process run to 1e-9.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from diffmas.plant.bodies import Bodies
from diffmas.plant.grid import Grid
from diffmas.plant.node import PlantNode
from diffmas.report.metrics import pollution_metrics
from diffmas.runs.assembly import Assembly, assemble
from diffmas.runs.collector import RunResult
from diffmas.runs.inprocess import run_inprocess
from diffmas.scenario.root import Scenario, load_scenario, scenario_to_dict
from diffmas.sweeps.plan import METRICS, PlannedRun, build_table, load_sweep, plan_sweep
from diffmas.world.voronoi import assign_all

# --------------------------------------------------------------------------
# Variants of the closed loop (decisions that are not scenario keys)
# --------------------------------------------------------------------------


class HalvesToEvenGrid(Grid):
    """Nearest node with halves rounded to even (Python's / numpy's ``round``)."""

    def nearest(self, x: float, y: float) -> int:
        i, j = round(x * self.intervals), round(y * self.intervals)
        if not (1 <= i <= self.m and 1 <= j <= self.m):
            return -1
        return (i - 1) * self.m + (j - 1)

    def nearest_many(self, xy: np.ndarray) -> np.ndarray:
        ij = np.rint(np.asarray(xy, dtype=float) * self.intervals).astype(np.int64)
        ok = np.all((ij >= 1) & (ij <= self.m), axis=1)
        return np.where(ok, (ij[:, 0] - 1) * self.m + (ij[:, 1] - 1), -1)


class ContinuousDampingBodies(Bodies):
    """The attraction k_p (c − p_tick) is held; the damping −k_v v acts every plant step."""

    def __init__(self, positions: np.ndarray, kp: float, kv: float) -> None:
        super().__init__(positions)
        self.kp, self.kv = kp, kv
        self.attraction = np.zeros_like(self.p)

    def hold_many(self, ids: list[int], accelerations: list[tuple[float, float]], sprays: list[float]) -> None:
        super().hold_many(ids, accelerations, sprays)
        if ids:
            # The agent sent k_p (c − p) − k_v v with v the velocity at this tick.
            self.attraction[ids] = np.asarray(accelerations, dtype=float) + self.kv * self.v[ids]

    def halt(self, i: int) -> None:
        super().halt(i)
        self.attraction[i] = 0.0

    def step(self, dt: float) -> None:
        self.a = self.attraction - self.kv * self.v
        super().step(dt)


class ContinuousPDBodies(ContinuousDampingBodies):
    """The target c is held; a = k_p (c − p) − k_v v is evaluated every plant step."""

    def __init__(self, positions: np.ndarray, kp: float, kv: float) -> None:
        super().__init__(positions, kp, kv)
        self.target = self.p.copy()

    def hold_many(self, ids: list[int], accelerations: list[tuple[float, float]], sprays: list[float]) -> None:
        super().hold_many(ids, accelerations, sprays)
        if ids:
            self.target[ids] = self.p[ids] + self.attraction[ids] / self.kp if self.kp > 0 else self.p[ids]

    def halt(self, i: int) -> None:
        super().halt(i)
        self.target[i] = self.p[i]

    def step(self, dt: float) -> None:
        self.a = self.kp * (self.target - self.p) - self.kv * self.v
        Bodies.step(self, dt)


def _install(variant: str | None, plant: PlantNode, a: Assembly) -> None:
    core = plant.core
    if variant is None:
        return
    if variant == "halves-even":
        core.grid = HalvesToEvenGrid(core.grid.intervals)
        src = [(core.grid.nearest(s.x, s.y), s.rate, s.decay) for s in a.plant.sources]
        src = [s for s in src if s[0] >= 0]
        core._src_nodes = np.array([s[0] for s in src], dtype=np.int64)
        core._src_rate = np.array([s[1] for s in src])
        core._src_decay = np.array([s[2] for s in src])
    elif variant in ("continuous-damping", "continuous-pd"):
        if a.control.mobile:
            cls = ContinuousDampingBodies if variant == "continuous-damping" else ContinuousPDBodies
            core.bodies = cls(a.positions, a.control.kp, a.control.kv)
    elif variant == "continuous-spray":
        forcing, sensors, gain, start = core._forcing, a.sensors_xy, a.control.spray_gain, a.schedule.start
        cache: dict[bytes, np.ndarray] = {}

        def continuous() -> Any:
            if core.step >= start:
                p = core.bodies.p
                key = p.tobytes()
                owner = cache.get(key)
                if owner is None:
                    cache.clear()
                    owner = cache[key] = assign_all(sensors, p)
                r = core.readings()
                n = len(p)
                total = np.bincount(owner, weights=r, minlength=n)
                count = np.bincount(owner, minlength=n)
                mean = np.divide(total, count, out=np.zeros(n), where=count > 0)
                live = np.zeros(n, dtype=bool)
                live[plant.live] = True
                core.bodies.spray[:] = np.where(live, gain * np.maximum(mean, 0.0), 0.0)
            return forcing()

        core._forcing = continuous  # type: ignore[method-assign]
    else:
        raise ValueError(f"unknown variant {variant!r}")


def run_variant(a: Assembly, variant: str | None = None, run_id: str = "variant") -> RunResult:
    """The in-process closed loop with ``variant`` installed in the plant."""
    return run_inprocess(a, run_id, install_plant=lambda plant: _install(variant, plant, a))


# --------------------------------------------------------------------------
# The alternatives
# --------------------------------------------------------------------------


def _density(s: Scenario) -> list[str]:
    """Point terms as densities q / h²: every nodal rate (sources and sprays) times 1/h²."""
    f = s.plant.intervals ** 2
    src = ", ".join(f"{{position=[{x!r}, {y!r}], rate={r.rate * f!r}, decay={r.decay!r}}}"
                    for r in s.plant.sources for x, y in [r.position])
    return [f"agents.spray_gain={s.agents.spray_gain * f!r}", f"plant.sources=[{src}]"]


@dataclass(frozen=True)
class Alternative:
    name: str
    decision: str
    choice: str
    overrides: Callable[[Scenario], list[str]] = field(default=lambda s: [])
    variant: str | None = None


ALTERNATIVES: tuple[Alternative, ...] = (
    Alternative("model", "(none)", "the model of docs/model.md, every scenario default"),
    Alternative("dirichlet", "boundary condition", "Dirichlet ρ = 0 on the edge (the original code's)",
                lambda s: ['plant.boundary="dirichlet"']),
    Alternative("no-clip", "sensor clipping", "sensors read ρ, negative values included",
                lambda s: ["sensors.clip_negative=false"]),
    Alternative("halves-even", "nodal point terms", "nearest node rounds halves to even (Python's round)",
                variant="halves-even"),
    Alternative("density", "nodal point terms", "point terms as densities q/h² (a discretised delta)", _density),
    Alternative("continuous-damping", "held command", "k_p (c − p) held, damping −k_v v every plant step",
                variant="continuous-damping"),
    Alternative("continuous-pd", "held command", "target c held, a = k_p (c − p) − k_v v every plant step",
                variant="continuous-pd"),
    Alternative("continuous-spray", "held command", "spray recomputed every plant step (readings, current cell)",
                variant="continuous-spray"),
    Alternative("polygon", "cell model", "exact polygonal Voronoi cells, density-weighted centroids",
                lambda s: ['agents.cell="polygon"']),
    Alternative("euler", "integrator", "forward Euler instead of RK4", lambda s: ['plant.integrator="euler"']),
    # Calibration probes, not decisions: is the gap a matter of overall spray strength?
    Alternative("gains-x0.7", "(probe) spray gains", "every Table II gain × 0.7",
                lambda s: [f"agents.spray_gain={s.agents.spray_gain * 0.7!r}"]),
    Alternative("gains-x1.5", "(probe) spray gains", "every Table II gain × 1.5",
                lambda s: [f"agents.spray_gain={s.agents.spray_gain * 1.5!r}"]),
)


_WORK: list[tuple[Alternative, PlannedRun]] = []
"""The jobs of the current sensitivity() call (forked workers read them by index)."""


def _one(k: int) -> tuple[str, str, dict[str, Any]]:
    alt, run = _WORK[k]
    extra = alt.overrides(run.scenario)
    s = load_scenario(run.scenario_file, list(run.overrides) + extra, run.seed) if extra else run.scenario
    res = run_variant(assemble(s), alt.variant, run_id=f"sens-{alt.name}")
    m: dict[str, Any] = dict(pollution_metrics(res.t, res.P))
    m.update(n_agents=s.n_agents, mobile=s.agents.mobile, seed=s.seed, resolved_scenario=scenario_to_dict(s))
    return alt.name, run.label, m


def sensitivity(sweep_file: str, alternatives: Sequence[Alternative] = ALTERNATIVES, jobs: int = 2,
                progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Every alternative's table against the sweep's reference; {name: {table, summary...}}."""
    sw = load_sweep(sweep_file)
    plan = plan_sweep(sw, sweep_file)
    _WORK[:] = [(alt, r) for alt in alternatives for r in plan.runs]
    n = len(_WORK)
    if jobs > 1:
        import multiprocessing

        with multiprocessing.get_context("fork").Pool(jobs) as pool:
            rows = []
            for k, item in enumerate(pool.imap_unordered(_one, range(n)), 1):
                rows.append(item)
                if progress:
                    progress(f"  [{k}/{n}] {item[0]}: {item[1]}")
    else:
        rows = [_one(k) for k in range(n)]
    out: dict[str, Any] = {}
    for alt in alternatives:
        results: dict[str, list[dict[str, Any]]] = {label: [] for label in plan.labels}
        for name, label, m in rows:
            if name == alt.name:
                results[label].append(m)
        table = build_table(sw, results)
        for r in table["rows"].values():
            r.pop("seeds", None)
        out[alt.name] = {"decision": alt.decision, "choice": alt.choice, "summary": table.get("summary"),
                         "findings": table["findings"], "rows": table["rows"]}
    return out


def markdown(result: dict[str, Any]) -> str:
    lines = ["| decision | alternative | MAD (points) | max (cell) | cells > 12 | mobile beats static | "
             "best mobile (P_final) |", "|---|---|---|---|---|---|---|"]
    for name, r in result.items():
        s, f = r["summary"], r["findings"]
        cell = f"{s['max_abs_deviation']:.1f} ({s['max_cell'][0]}, {s['max_cell'][1]})"
        mad = f"{s['mad']:.2f}" + (f" ({s['undefined_cells']} cells undefined)" if s["undefined_cells"] else "")
        beats = "yes" if f["mobile_beats_static_everywhere"] else "**no**"
        best = f.get("best_mobile_P_final", "")
        lines.append(f"| {r['decision']} | `{name}`: {r['choice']} | {mad} | {cell} | {s['cells_over_12']} "
                     f"| {beats} | {best} |")
    return "\n".join(lines) + "\n"


__all__ = ["ALTERNATIVES", "Alternative", "markdown", "run_variant", "sensitivity", "METRICS"]
