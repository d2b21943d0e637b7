"""The comparison table of a sweep: ``table.json`` data, ``table.md``, line-plot points.

Pure: per-run metrics (``metrics.json`` contents) in, plain data and Markdown out.
Reference values: :data:`PAPER_TABLE_III`, :data:`PAPER_TABLE_I` (the paper's: Chao, Chen & Ren; docs/model.md, References).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

from diffmas.sweep.schema import LINE_METRICS, METRICS, LinePlot, Sweep, row_line, row_params, value_text

EXTRA_METRICS = LINE_METRICS[len(METRICS):]
"""The radio's measurements a row may carry besides Table III's four."""

# --------------------------------------------------------------------------
# Reference values (Chao, Chen & Ren, the grouping study; docs/model.md, References)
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
# The table
# --------------------------------------------------------------------------


def _mean_std(xs: Sequence[float]) -> tuple[float, float]:
    n = len(xs)
    mean = sum(xs) / n
    std = math.sqrt(sum((x - mean) ** 2 for x in xs) / (n - 1)) if n > 1 else 0.0
    return mean, std


def _pct(x: float, base: float) -> float | None:
    """x in % of base; None (undefined) when the baseline value is 0."""
    return 100.0 * x / base if base else None


def _pair_key(scenario: Mapping[str, Any]) -> str:
    """A scenario with name, seed and agents.mobile removed: equal keys = a static/mobile pair."""
    s = {k: v for k, v in scenario.items() if k not in ("name", "seed")}
    s["agents"] = {k: v for k, v in s.get("agents", {}).items() if k != "mobile"}
    return json.dumps(s, sort_keys=True)


def _comm_value(m: Mapping[str, Any], k: str) -> float | None:
    """A radio measurement of a run's metrics.json (None if the run has none)."""
    c = m.get("comm") or {}
    v = c.get(k)
    if k == "cell_error":
        v = v.get("mean") if isinstance(v, Mapping) else None
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def line_points(table: Mapping[str, Any], fig: LinePlot, metric: str) -> dict[str, list[tuple[float, float, float]]]:
    """The points of one panel of a line plot: {line name: [(x, mean, std), ...] sorted by x}.

    A line is a family (``runs[].line``, default the row's label) and, with ``series``, one
    value of that grid key; ``std`` is over the row's seeds (0 with one seed). Rows without
    the metric (e.g. cell_error without comm.diagnostics) are left out.
    """
    out: dict[str, list[tuple[float, float, float]]] = {}
    families = set(fig.rows)
    for _label, r in table["rows"].items():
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
                f"{short} = {value_text(v)}"
        out.setdefault(name, []).append((float(x), float(mean), float(std)))
    return {k: sorted(v) for k, v in out.items()}


def _several_families(table: Mapping[str, Any], fig: LinePlot) -> bool:
    fams = {r["line"] for r in table["rows"].values() if r.get("params")}
    return len(set(fig.rows) or fams) > 1


def build_table(
    sweep: Sweep,
    results: Mapping[str, Sequence[Mapping[str, Any]]],
    *,
    wall: Mapping[str, Any] | None = None,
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


def _num(x: float | None, spec: str = ".1f", sign: bool = False) -> str:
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

        for r in grid.values():
            a, sd = r["absolute"], r.get("std_absolute")
            pf = format(a["P_final"], ".4f") + (f" ± {sd['P_final']:.4f}" if sd else "")
            lines.append(f"| {r['line']} | " + " | ".join(value_text(r["params"][k]) if k in r["params"] else ""
                                                     for k in keys)
                         + f" | {r['n_agents']} | {_cell(r, 'P_final')} | {_cell(r, 'P_integ')} | {pf} | "
                         f"{pm(r, 'drop_ratio', '.3f')} | {pm(r, 'cell_error', '.4f')} |")
    lines += ["", "## Absolute values", "",
              "| row | agents | seeds | P_max | t_max (s) | P_final | P_integ | wall (s) |", "|---|---|---|---|---|---|---|---|"]

    def fmt(r: Mapping[str, Any], k: str, spec: str) -> str:
        a, sd = r["absolute"], r.get("std_absolute")
        return format(a[k], spec) + (f" ± {format(sd[k], spec)}" if sd else "")

    for label, r in rows.items():
        seeds = ", ".join(str(s) for s in r["seeds"])
        wall = f"{r['wall_s']:.1f}" if "wall_s" in r else ""
        lines.append(f"| {label} | {r['n_agents']} | {seeds} | {fmt(r, 'P_max', '.4f')} | {fmt(r, 't_max', '.3f')} | "
                     f"{fmt(r, 'P_final', '.4f')} | {fmt(r, 'P_integ', '.3f')} | {wall} |")
    if table.get("table_i"):
        lines += ["", "## Table I counterpart: wall time per grouping", "",
                  "| row | wall here (s) | paper (s) | P_final here | paper's 'remaining pollutants' |",
                  "|---|---|---|---|---|"]
        for label, v in table["table_i"].items():
            w = f"{v['wall_s']:.1f}" if v["wall_s"] is not None else ""
            p = f"{v['P_final']:.4f}" if v["P_final"] is not None else ""
            lines.append(f"| {label} | {w} | {v['paper_wall_s']:.0f} | {p} | {v['paper_P_final']:.4f} |")
    sw = table.get("wall")
    if sw:
        lines += ["", f"Sweep wall time: **{sw['total_s']:.1f} s** for {sw['runs']} runs ({sw['runner']}, "
                  f"{sw['jobs']} at once); per-row wall time is each run's own `wall_s.total` "
                  "(measured while other runs shared the machine)."]
    return "\n".join(lines) + "\n"
