"""The comparison plots of a sweep (the paper's Figs. 2 and 4-8, and the table as bars).

* ``pollution*.png`` -- P(t) of several rows overlaid (Figs. 4, 5): mobile solid, static
  dashed, one colour per group size; the mean over seeds where a row has several.
* ``trajectories.png`` -- one panel per row: each robot's path over the final Voronoi
  cells (Figs. 3, 6-8).
* ``layout.png`` -- the initial layout: robots, the 29 x 29 sensor mesh, the sources (Fig. 2).
* ``[[plots.lines]]`` files -- metrics against a grid value or the group size, one line
  per family / series value, shaded mean ± std over seeds.
* ``table.png`` -- the table's four metrics per row in % of the baseline, beside the
  reference values, with error bars (one std over seeds) where a row has several seeds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from diffmas.plant.grid import Grid
from diffmas.report.plots import colormap, draw_trajectories, subplots
from diffmas.sweeps.plan import METRICS, LinePlot, PlannedRun, SweepPlan, line_points


def _colours(labels: Sequence[str], results: Mapping[str, Sequence[Mapping[str, Any]]]) -> dict[str, Any]:
    """One colour per robot count, shared by the static and mobile rows of a grouping."""
    counts = sorted({results[x][0]["n_agents"] for x in labels})
    cmap = colormap("tab10")
    by_n = {n: cmap(i % 10) for i, n in enumerate(counts)}
    return {x: by_n[results[x][0]["n_agents"]] for x in labels}


def mean_series(runs: Sequence[Mapping[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """(t, P) of a row: the mean P(t) over its seeds (they share the time grid)."""
    t = np.asarray(runs[0]["series"]["t"])
    P = np.mean([np.asarray(m["series"]["P"]) for m in runs], axis=0)
    return t, P


def plot_pollution(labels: Sequence[str], results: Mapping[str, Sequence[Mapping[str, Any]]], path: Path,
                   title: str = "") -> None:
    fig, ax = subplots(figsize=(7, 4.2), dpi=110)
    colour = _colours(labels, results)
    for label in labels:
        runs = results[label]
        t, P = mean_series(runs)
        mobile = bool(runs[0]["mobile"])
        ax.plot(t, P, lw=1.6 if mobile else 1.2, ls="-" if mobile else "--", color=colour[label], label=label)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("P(t) = Σ of the 841 sensor readings")
    ax.set_title(title or "P(t)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    fig.savefig(path)


def plot_trajectories(labels: Sequence[str], results: Mapping[str, Sequence[Mapping[str, Any]]],
                      sources: Mapping[str, Sequence[tuple[float, float]]], path: Path) -> None:
    n = len(labels)
    cols = min(n, 2) if n <= 4 else 3
    rows = math.ceil(n / cols)
    fig, axes = subplots(rows, cols, figsize=(4.2 * cols, 4.2 * rows), dpi=100, squeeze=False)
    for ax, label in zip(axes.flat, labels):
        draw_trajectories(ax, results[label][0], sources[label])
        ax.set_title(f"{label}: trajectories and final Voronoi cells", fontsize=9)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.suptitle("o start, □ end, ★ source", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)


def plot_layout(positions: Sequence[tuple[float, float]], intervals: int, sources: Sequence[tuple[float, float]],
                path: Path, title: str) -> None:
    fig, ax = subplots(figsize=(5, 5), dpi=110)
    s = Grid(intervals).nodes
    ax.plot(s[:, 0], s[:, 1], ".", ms=2, color="0.55", label=f"sensors ({len(s)})")
    p = np.asarray(positions, dtype=float).reshape(-1, 2)
    ax.plot(p[:, 0], p[:, 1], "o", ms=8, mfc="tab:blue", mec="k", label=f"actuators ({len(p)})")
    for x, y in sources:
        ax.plot(x, y, "*", ms=14, color="crimson", label="source")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=10)
    handles, names = ax.get_legend_handles_labels()
    seen = dict(zip(names, handles))
    ax.legend(seen.values(), seen.keys(), fontsize=8, loc="upper left", framealpha=0.9)
    fig.tight_layout()
    fig.savefig(path)


def plot_table(table: Mapping[str, Any], path: Path) -> None:
    rows = table["rows"]
    labels = [x for x in rows if x != table["baseline"]]
    if not labels:
        return
    fig, axes = subplots(len(METRICS), 1, figsize=(max(6.0, 0.75 * len(labels) + 2), 9), dpi=100, sharex=True)
    x = np.arange(len(labels))
    ref = any("paper" in rows[label] for label in labels)
    w = 0.38 if ref else 0.6
    for ax, k in zip(axes, METRICS):
        ours = [np.nan if rows[label][k] is None else rows[label][k] for label in labels]
        err = [rows[label].get("std", {}).get(k) or 0.0 for label in labels]
        colours = ["tab:blue" if rows[label].get("mobile") else "tab:gray" for label in labels]
        ax.bar(x - (w / 2 if ref else 0), ours, w, color=colours, yerr=err if any(err) else None, capsize=3,
               label="ours (blue: mobile, grey: static)")
        if ref:
            paper = [rows[label].get("paper", {}).get(k, np.nan) for label in labels]
            ax.bar(x + w / 2, paper, w, color="none", edgecolor="crimson", hatch="//", label="paper (Table III)")
        ax.set_ylabel(f"{k} (%)")
        ax.set_ylim(0, 1.3 * max([v for v in ours if np.isfinite(v)] + [1.0]))
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right", ncol=2)
    axes[0].set_title(f"{table['sweep']}: % of {table['baseline']}", fontsize=10)
    axes[-1].set_xticks(x)
    axes[-1].set_xticklabels(labels, rotation=30, ha="right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)


_AXIS = {"n_agents": "group size (robots)", "comm.loss.p": "beacon loss probability p",
         "comm.latency": "beacon latency (s)", "comm.range": "comm range"}
_UNIT = {"P_max": "ρ", "t_max": "s", "P_final": "ρ", "P_integ": "ρ·s", "drop_ratio": "", "cell_error": "area",
         "mean_neighbours": "", "mean_radius": "length", "certification_rate": ""}


def plot_lines(table: Mapping[str, Any], fig_cfg: LinePlot, path: Path) -> None:
    """One panel per metric: a line per family (and series value), shaded mean ± std over seeds."""
    n = len(fig_cfg.metrics)
    fig, axes = subplots(n, 1, figsize=(6.5, 2.8 * n + 0.6), dpi=100, sharex=True, squeeze=False)
    cmap = colormap("tab10")
    for ax, k in zip(axes[:, 0], fig_cfg.metrics):
        for i, (name, pts) in enumerate(line_points(table, fig_cfg, k).items()):
            x, m, sd = (np.array(v) for v in zip(*pts))
            ax.plot(x, m, "o-", ms=3.5, lw=1.5, color=cmap(i % 10), label=name)
            if fig_cfg.bands and np.any(sd > 0):
                ax.fill_between(x, m - sd, m + sd, color=cmap(i % 10), alpha=0.18, lw=0)
        rel = fig_cfg.relative and k in METRICS
        ax.set_ylabel(f"{k} (% of {table['baseline']})" if rel else f"{k}" + (f" ({_UNIT[k]})" if _UNIT[k] else ""),
                      fontsize=8)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=2)
    if fig_cfg.x == "n_agents":  # group sizes 1, 4, 9, ..., 81: a log axis, ticked at the sizes drawn
        xs = sorted({x for k in fig_cfg.metrics for pts in line_points(table, fig_cfg, k).values() for x, _, _ in pts})
        if xs and xs[0] > 0:
            axes[-1, 0].set_xscale("log")
            axes[-1, 0].set_xticks(xs)
            axes[-1, 0].set_xticklabels([f"{x:g}" for x in xs])
            axes[-1, 0].minorticks_off()
    axes[-1, 0].set_xlabel(_AXIS.get(fig_cfg.x, fig_cfg.x))
    axes[0, 0].set_title(fig_cfg.title or f"{table['sweep']}" + (" (bands: mean ± std over seeds)"
                                                               if fig_cfg.bands else ""), fontsize=10)
    fig.tight_layout()
    fig.savefig(path)


def write_plots(plan: SweepPlan, results: Mapping[str, Sequence[Mapping[str, Any]]], table: Mapping[str, Any],
                out: Path) -> list[Path]:
    """Every comparison plot the sweep file asks for; returns the files written."""
    cfg = plan.sweep.plots
    first: dict[str, PlannedRun] = {}
    for r in plan.runs:
        first.setdefault(r.label, r)
    sources = {label: [src.position for src in r.scenario.plant.sources] for label, r in first.items()}
    written: list[Path] = []
    for fig in cfg.pollution:
        labels = list(fig.rows) or plan.labels
        plot_pollution(labels, results, out / fig.file, fig.title)
        written.append(out / fig.file)
    traj = list(cfg.trajectories) if cfg.trajectories is not None else [
        x for x in plan.labels if results[x][0].get("mobile")]
    if traj:
        plot_trajectories(traj, results, sources, out / "trajectories.png")
        written.append(out / "trajectories.png")
    if cfg.layout is not None:
        r = first[cfg.layout]
        title = f"{cfg.layout}: initial layout of actuators, sensors and source"
        plot_layout(r.scenario.initial_positions, r.scenario.plant.intervals, sources[cfg.layout],
                    out / "layout.png", title)
        written.append(out / "layout.png")
    for line in cfg.lines:
        plot_lines(table, line, out / line.file)
        written.append(out / line.file)
    if cfg.bars:
        plot_table(table, out / "table.png")
        written.append(out / "table.png")
    return written
