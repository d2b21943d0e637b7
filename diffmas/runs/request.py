"""A validated run request, and what a run tells its recorders about itself.

:class:`RunRequest` is what ``diffmas run`` (and each run of ``diffmas sweep``, and the
Python API's :func:`diffmas.run`) hands to :func:`diffmas.execute.execute` once every
input has been checked by the one builder, :func:`build_request`; :func:`run_spec` is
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

from diffmas.bus.keys import DEFAULT_RUN_ID
from diffmas.bus.messages import RunSpec
from diffmas.exits import BadInput
from diffmas.recorder.messages import spec_metadata
from diffmas.scenario.root import Scenario, scenario_to_dict

if TYPE_CHECKING:
    from collections.abc import Iterable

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


def check_hosting(k: int, scenarios: Iterable[Scenario], *, inprocess: bool = False) -> int:
    """``--agents-per-process K`` against the runs it is for: K >= 1; with K > 1 no
    ``--inprocess`` and no ``faults.kill`` (a kill would end every robot its victim's
    process hosts)."""
    if k < 1:
        raise BadInput(f"--agents-per-process {k}: must be >= 1")
    if k == 1:
        return k
    if inprocess:
        raise BadInput(f"--agents-per-process {k}: hosts agents in agent processes; drop --inprocess")
    for s in scenarios:
        if s.faults.kill:
            kill = s.faults.kill[0]
            raise BadInput(f"--agents-per-process {k}: {s.name}: faults.kill[0] kills robot {kill.agent}'s "
                           "process, which would end every robot it hosts; use 1 with faults.kill")
    return k


def check_external(ids: tuple[int, ...], s: Scenario, *, inprocess: bool, timeout: float) -> tuple[int, ...]:
    """The ``--external`` ids, checked against the scenario, in increasing order."""
    if not ids:
        return ()
    if inprocess:
        raise BadInput("--external: an external agent needs real processes; drop --inprocess")
    if not timeout > 0:
        raise BadInput(f"--external-timeout {timeout}: must be > 0 (wall s)")
    for i in ids:
        if not 0 <= i < s.n_agents:
            raise BadInput(f"--external {i}: no such robot; the scenario has robots 0..{s.n_agents - 1}")
        if ids.count(i) > 1:
            raise BadInput(f"--external {i}: given twice")
    for k, kill in enumerate(s.faults.kill):
        if kill.agent in ids:
            raise BadInput(f"--external {kill.agent}: faults.kill[{k}] kills robot {kill.agent}, whose agent "
                           "runs outside this launcher")
    return tuple(sorted(ids))


def build_request(s: Scenario, source: str, *, out: Path, run_id: str = DEFAULT_RUN_ID, listen: str | None = None,
                  inprocess: bool = False, foxglove: str | None = None, foxglove_linger: float = 0.0,
                  external: tuple[int, ...] = (), external_timeout: float = 60.0,
                  agents_per_process: int = 1) -> RunRequest:
    """The one builder of a run request (``diffmas run``, each sweep run, the Python API):
    everything that can be refused is refused here, before any process starts.

    ``source`` names the scenario in messages (its file); ``run_id`` and ``listen`` are
    already checked (:func:`diffmas.cli.verbs.check_bus_arguments`). Raises
    :class:`diffmas.exits.BadInput` or :class:`diffmas.scenario.root.ScenarioError`.
    """
    from diffmas.runs.assembly import assemble
    from diffmas.scenario.controllers import check_controllers

    if s.clock.mode == "realtime" and inprocess:
        raise BadInput(f"{source}: clock.mode = \"realtime\" needs real processes; drop --inprocess")
    if out.exists() and not out.is_dir():
        raise BadInput(f"--out {out}: exists and is not a directory")
    address = None
    if foxglove is not None:
        from diffmas.view.address import AddressError, served_address

        if inprocess:
            raise BadInput("--foxglove serves a run over real processes; drop --inprocess")
        try:
            address = served_address(foxglove, foxglove_linger)
        except AddressError as exc:
            raise BadInput(str(exc)) from None
    a = assemble(s)
    check_controllers(a, source)  # every robot's controller imports and builds
    return RunRequest(s, a, out, run_id, listen, address, foxglove_linger,
                      check_external(external, s, inprocess=inprocess, timeout=external_timeout),
                      external_timeout, check_hosting(agents_per_process, [s], inprocess=inprocess))
