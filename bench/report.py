"""Benchmark results as Markdown tables that say where they came from (not a test).

Every benchmark under ``bench/`` prints its results through :class:`Table` and
:func:`emit`: one Markdown block per run, headed by the facts a figure needs to be read
later — the UTC date and time, the commit (``git rev-parse --short HEAD``, ``+dirty``
when the work tree has changes, and its subject), the machine (CPU model from ``/proc/cpuinfo``, the
number of CPUs, the RAM), the load average when the benchmark started and when it
printed, and the exact command line.  ``docs/performance.md`` holds these blocks as the
benchmarks printed them; regenerate one by running the command it names.

    table = Table("End to end", ["scenario", "best s", "median s"])
    table.add("4x4 mobile", 1.58, 1.74)
    emit([table])
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import TextIO

ROOT = Path(__file__).resolve().parent.parent

_START_LOAD = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
"""1-minute load average when the benchmark imported this module (its start)."""


def _git(*args: str) -> str:
    try:
        out = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.strip()


def commit() -> str:
    """The short hash of HEAD, with ``+dirty`` when tracked files differ from it, and its
    subject line, which identifies the commit even after a rebase rewrites the hash
    ("unknown" outside git)."""
    head = _git("rev-parse", "--short", "HEAD")
    if not head:
        return "unknown"
    dirty = "+dirty" if _git("status", "--porcelain", "--untracked-files=no") else ""
    return f"`{head}{dirty}` ({_git('log', '-1', '--format=%s')})"


def machine() -> str:
    """CPU model, CPU count and RAM, e.g. ``AMD EPYC, 2 CPUs, 23.5 GiB RAM``."""
    model = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    ram = ""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                ram = f", {int(line.split()[1]) / 2 ** 20:.1f} GiB RAM"
                break
    except (OSError, ValueError, IndexError):
        pass
    return f"{model}, {os.cpu_count()} CPUs{ram}"


def command() -> str:
    """The command line that ran this benchmark, as a user would type it from the repository root."""
    argv = list(sys.argv)
    if argv and argv[0]:
        try:
            argv[0] = str(Path(argv[0]).resolve().relative_to(ROOT))
        except ValueError:
            pass
    return shlex.join(["python", *argv])


def _cell(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 1000 else f"{value:.0f}"
    return str(value).replace("|", "\\|")


@dataclass
class Table:
    """One result table: a title, column names and rows of cells.

    Floats are written to three significant figures (whole numbers from 1000 up); pass a
    string to choose the formatting yourself.  ``note``: one line under the table (what a
    column means, the unit, what the ratio is of)."""

    title: str
    columns: Sequence[str]
    note: str = ""
    rows: list[list[str]] = field(default_factory=list)

    def add(self, *cells: object) -> None:
        if len(cells) != len(self.columns):
            raise ValueError(f"{self.title}: {len(cells)} cells for {len(self.columns)} columns")
        self.rows.append([_cell(c) for c in cells])

    def markdown(self) -> str:
        lines = [f"#### {self.title}", "",
                 "| " + " | ".join(self.columns) + " |",
                 "|" + "---|" * len(self.columns)]
        lines += ["| " + " | ".join(r) + " |" for r in self.rows]
        if self.note:
            lines += ["", self.note]
        return "\n".join(lines)


def header() -> str:
    """The provenance lines of a block: date, commit, machine, load, command."""
    now = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return "\n".join([
        f"- date: {now}",
        f"- commit: {commit()}",
        f"- machine: {machine()}",
        f"- load average (1 min): {_START_LOAD:.1f} at the start, {load:.1f} at the end",
        f"- command: `{command()}`",
    ])


def emit(tables: Sequence[Table], out: TextIO | None = None) -> None:
    """Print the Markdown block of ``tables`` (after whatever the benchmark printed as it ran)."""
    out = out if out is not None else sys.stdout
    body = "\n\n".join(t.markdown() for t in tables)
    print(f"\n<!-- bench output: paste into docs/performance.md -->\n{header()}\n\n{body}\n", file=out, flush=True)
