"""``diffmas run SCENARIO.toml``: one scenario end to end, writing metrics, MCAP and plots.

Shaped like a ros2cli verb: ``add_arguments``, a pure ``validate`` that rejects bad
input before any process starts, and ``main`` returning the exit status.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec

from bus.keys import check_run_id
from bus.messages import RunSpec
from recorder.messages import spec_metadata
from bus.zconfig import EndpointError, check_endpoint

from .assembly import Assembly, assemble
from .scenario import Scenario, ScenarioError, load_scenario, scenario_to_dict


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--out", default=None, help="output directory (default out/<scenario name>)")
    p.add_argument("--seed", type=int, default=None, help="override the scenario seed")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a dotted scenario key with a TOML value (repeatable)")
    p.add_argument("--listen", default=None, metavar="ENDPOINT",
                   help="the router's endpoint (default: a free loopback port, tcp/127.0.0.1:<port>)")
    p.add_argument("--run-id", default=None, help="key prefix diffmas/<RUN_ID>/... (default: derived from name, pid)")
    p.add_argument("--inprocess", action="store_true", help="all nodes in this process over the in-memory bus")
    p.add_argument("--shuffle-start", type=int, default=None, metavar="SEED",
                   help="fork agents in an order shuffled by SEED (for reproducibility checks)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(func=main)


@dataclass(frozen=True)
class RunRequest:
    scenario: Scenario
    assembly: Assembly
    out: Path
    run_id: str
    listen: str | None


class BadInput(Exception):
    pass


def validate(args: argparse.Namespace) -> RunRequest:
    """Everything that can be rejected is rejected here, before any process starts."""
    s = load_scenario(args.scenario, args.overrides, args.seed)
    if s.clock.mode == "realtime" and args.inprocess:
        raise BadInput(f"{args.scenario}: clock.mode = \"realtime\" needs real processes; drop --inprocess")
    if args.listen is not None:
        try:
            check_endpoint(args.listen, allow_remote=True)
        except EndpointError as exc:
            raise BadInput(f"--listen: {exc}") from None
    run_id = args.run_id or f"{_slug(s.name)}-{os.getpid()}"
    try:
        check_run_id(run_id)
    except ValueError as exc:
        raise BadInput(f"--run-id: {exc}") from None
    out = Path(args.out) if args.out else Path("out") / _slug(s.name)
    if out.exists() and not out.is_dir():
        raise BadInput(f"--out {out}: exists and is not a directory")
    return RunRequest(s, assemble(s), out, run_id, args.listen)


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() or c in "_.-" else "-" for c in name)[:48] or "run"


def main(args: argparse.Namespace) -> int:
    try:
        req = validate(args)
    except ScenarioError as exc:
        print(f"diffmas run: {exc}", file=sys.stderr)
        return 2
    except BadInput as exc:
        print(f"diffmas run: {exc}", file=sys.stderr)
        return 2
    try:
        req.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"diffmas run: --out {req.out}: {exc.strerror}", file=sys.stderr)
        return 2
    from .execute import execute  # heavy imports (zenoh, launcher) only once input is valid

    return execute(req, inprocess=args.inprocess, quiet=args.quiet, shuffle=args.shuffle_start,
                   plots=not args.no_plots)


def run_spec(s: Scenario) -> RunSpec:
    """The run as the plant tells recorders: resolved scenario, seed, this host's facts."""
    from importlib.metadata import PackageNotFoundError, version

    versions = {}
    for pkg in ("diffmas", "eclipse-zenoh", "numpy", "scipy", "mcap", "msgspec"):
        try:
            versions[pkg] = version(pkg)
        except PackageNotFoundError:
            versions[pkg] = "not installed"
    return RunSpec(t=0.0, scenario=scenario_to_dict(s), seed=s.seed, versions=versions, host=socket.gethostname(),
                   python=platform.python_version())


def run_metadata(req: RunRequest, spec: RunSpec | None = None) -> dict[str, Any]:
    spec = spec if spec is not None else run_spec(req.scenario)
    return {**spec_metadata(spec), "run_id": req.run_id, "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON, atomically (a temporary file, then a rename).

    Python's json encodes in C only without ``indent``: for a 400-robot run's metrics
    (600,000 trajectory numbers) indenting there took 2 s, so the compact C encoding is
    re-indented by msgspec; a value that is not finite JSON (NaN) takes the slow path.
    """
    tmp = path.with_suffix(path.suffix + ".tmp")
    try:
        text = msgspec.json.format(json.dumps(data, allow_nan=False).encode(), indent=1)
    except ValueError:
        text = json.dumps(data, indent=1).encode()
    tmp.write_bytes(text)
    tmp.replace(path)
