"""A validated run request, and what a run tells its recorders about itself.

:class:`RunRequest` is what ``diffmas run`` (and each run of ``diffmas sweep``) hands to
:func:`diffmas.execute.execute` once every input has been checked; :func:`run_spec` is
the resolved scenario and this host's facts the plant publishes for recorders, and
:func:`run_metadata` the MCAP metadata record built from it.
"""

from __future__ import annotations

import platform
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from diffmas.bus.messages import RunSpec
from diffmas.recorder.messages import spec_metadata
from diffmas.scenario.root import Scenario, scenario_to_dict

if TYPE_CHECKING:
    from diffmas.runs.assembly import Assembly
    from diffmas.view.address import Address


@dataclass(frozen=True)
class RunRequest:
    scenario: Scenario
    assembly: Assembly
    out: Path
    """Output directory (exists once the request is executed)."""
    run_id: str
    """Key prefix diffmas/<run_id>/... (checked)."""
    listen: str | None
    """The router's endpoint (checked; None: a free loopback port)."""
    foxglove: Address | None = None
    """Where the live Foxglove view serves (checked free), or None: no view."""
    foxglove_linger: float = 0.0
    """Wall seconds the view keeps serving after the run ends."""
    external: tuple[int, ...] = ()
    """Robots whose agents join from outside (``--external``), in increasing order."""
    external_timeout: float = 60.0
    """How long (wall s) the launcher waits for them."""
    agents_per_process: int = 1
    """How many robots' agents each agent process hosts (``--agents-per-process``, checked)."""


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
    """The recording's ``diffmas.run`` metadata: the spec, the run id, the start time."""
    spec = spec if spec is not None else run_spec(req.scenario)
    return {**spec_metadata(spec), "run_id": req.run_id, "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
