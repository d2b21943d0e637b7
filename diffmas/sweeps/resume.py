"""Where a sweep's runs land, how a finished run is told from a half-written one, and ``--resume``.

Layout under the sweep's output directory ``DIR``:

* ``DIR/.partial/<name>/`` -- a run in progress writes here (its ``log.txt``, then
  ``metrics.json``, plots and ``run.mcap``); whatever an interrupted sweep leaves here is
  deleted when the next sweep on ``DIR`` starts.
* ``DIR/runs/<name>/`` -- a run's outputs, moved here by :func:`commit` with a rename once
  the run has finished (a rename within one file system is atomic, so a reader sees either
  no directory or a complete one). A finished run's directory holds ``run.json``, the
  record :func:`finished` checks: the hash of the run's resolved scenario and seed
  (:func:`run_hash`), where and how long it ran. A run that failed on every try is
  committed too, with its logs and no ``run.json``: it is never taken for a finished one.

``--resume`` skips a planned run whose ``DIR/runs/<name>/run.json`` names the planned
hash and whose ``metrics.json`` is there; a run whose scenario changed (another hash)
runs again.
"""

from __future__ import annotations

import hashlib
import json
import secrets
import shutil
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from diffmas.scenario.root import Scenario, scenario_to_dict

PARTIAL = ".partial"
"""Directory under DIR holding runs in progress."""

RECORD = "run.json"
"""A finished run's record, in its directory under DIR/runs/."""


def scenario_hash(resolved: Mapping[str, Any], seed: int | None) -> str:
    """SHA-256 (hex) of a resolved scenario (``metrics.json`` ``resolved_scenario``) and seed.

    The scenario is hashed as canonical JSON (sorted keys, no spaces), so the planned
    scenario and the one a run wrote back into its ``metrics.json`` hash alike.
    """
    text = json.dumps({"scenario": resolved, "seed": seed}, sort_keys=True, separators=(",", ":"),
                      allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def run_hash(s: Scenario) -> str:
    """The hash of a planned run: its resolved scenario (every key, defaults included) and seed."""
    return scenario_hash(json.loads(json.dumps(scenario_to_dict(s))), s.seed)


@dataclass(frozen=True)
class RunRecord:
    """``run.json``: what the sweep knows of a run beyond its ``metrics.json``."""

    name: str
    label: str
    hash: str
    status: str
    """"done" or "failed"."""
    attempts: int
    """How often the run was started (a worker lost mid-run counts)."""
    wall_s: float
    """Seconds from the start of the run's last attempt to its outputs being back (wall)."""
    host: str
    """Host name the run's last attempt ran on."""
    worker: str
    """"local" or the Dask worker's address."""
    sweep_id: str
    finished: str = ""
    """When the run was committed (ISO 8601, local time)."""
    error: str = ""
    """Why the run failed (empty for a finished run)."""

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def partial_dir(out: Path, name: str) -> Path:
    return out / PARTIAL / name


def final_dir(out: Path, name: str) -> Path:
    return out / "runs" / name


def clear_partials(out: Path) -> None:
    """Delete what an interrupted sweep left in progress (never a finished run)."""
    shutil.rmtree(out / PARTIAL, ignore_errors=True)


def fresh_partial(out: Path, name: str) -> Path:
    """An empty in-progress directory for run ``name``."""
    d = partial_dir(out, name)
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    return d


def commit(out: Path, record: RunRecord) -> Path:
    """Move run ``record.name`` from ``DIR/.partial/`` to ``DIR/runs/``, with its ``run.json``
    when it finished; an older directory of that run is replaced. Returns the final directory.

    Two renames: the old directory out of the way, the new one into place; between them
    the run has no directory (a reader, or ``--resume``, sees it as not run), never a
    mixed one.
    """
    src, dst = partial_dir(out, record.name), final_dir(out, record.name)
    if record.status == "done":
        rec = record.to_json() | {"finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        (src / RECORD).write_text(json.dumps(rec, indent=1) + "\n")
    dst.parent.mkdir(parents=True, exist_ok=True)
    old = None
    if dst.exists():
        old = out / PARTIAL / f".old-{record.name}-{secrets.token_hex(4)}"
        dst.rename(old)
    src.rename(dst)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return dst


def finished(out: Path, name: str, planned_hash: str) -> RunRecord | None:
    """The record of run ``name`` if it finished with the planned scenario and seed, else None."""
    d = final_dir(out, name)
    try:
        raw = json.loads((d / RECORD).read_text())
        rec = RunRecord(**{k: raw[k] for k in RunRecord.__dataclass_fields__ if k in raw})
    except (OSError, ValueError, TypeError):
        return None
    if rec.status != "done" or rec.hash != planned_hash or not (d / "metrics.json").is_file():
        return None
    return rec
