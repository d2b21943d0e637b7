"""``diffmas run SCENARIO.toml``: one scenario end to end, writing metrics, MCAP and plots.

Shaped like every verb (:mod:`diffmas.cli.verbs`): ``add_arguments``, a pure ``validate``
that rejects bad input before any process starts, and ``main`` returning the exit status.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from diffmas.cli.verbs import (
    as_exit,
    bus_arguments,
    check_bus_arguments,
    check_hosting,
    guard,
    hosting_argument,
    out_dir,
    scenario_arguments,
)
from diffmas.exits import BadInput, Exit

if TYPE_CHECKING:
    from diffmas.runs.request import RunRequest
    from diffmas.scenario.root import Scenario


def add_arguments(p: argparse.ArgumentParser) -> None:
    scenario_arguments(p)
    p.add_argument("--out", default=None, help="output directory (default out/<scenario name>)")
    bus_arguments(p, listen="the router's endpoint (default: a free loopback port, tcp/127.0.0.1:<port>)",
                  zenoh_config=False)
    p.add_argument("--inprocess", action="store_true", help="all nodes in this process over the in-memory bus")
    p.add_argument("--shuffle-start", type=int, default=None, metavar="SEED",
                   help="fork agents in an order shuffled by SEED (for reproducibility checks)")
    p.add_argument("--external", dest="external", type=int, action="append", default=[], metavar="ID",
                   help="leave robot ID to an agent started from outside (repeatable; docs/protocol.md): the "
                        "router endpoint and run id are printed, the run starts once it is ready")
    p.add_argument("--external-timeout", type=float, default=60.0, metavar="SECONDS",
                   help="how long to wait for the --external agents to be ready (default 60 wall s)")
    hosting_argument(p)
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.add_argument("--foxglove", default=None, metavar="[HOST:]PORT",
                   help="watch the run live in Foxglove: serve it on ws://HOST:PORT (host default 127.0.0.1)")
    p.add_argument("--foxglove-linger", type=float, default=0.0, metavar="S",
                   help="keep serving the Foxglove view S s after the run ends (default 0)")
    p.set_defaults(func=main)


def slug(name: str) -> str:
    """A scenario name as a directory name: out/<slug>."""
    return "".join(c if c.isalnum() or c in "_.-" else "-" for c in name)[:48] or "run"


def validate(args: argparse.Namespace) -> RunRequest:
    """Everything that can be rejected is rejected here, before any process starts."""
    from diffmas.runs.assembly import assemble
    from diffmas.runs.request import RunRequest
    from diffmas.scenario.controllers import check_controllers
    from diffmas.scenario.root import load_scenario

    s = load_scenario(args.scenario, args.overrides, args.seed)
    if s.clock.mode == "realtime" and args.inprocess:
        raise BadInput(f"{args.scenario}: clock.mode = \"realtime\" needs real processes; drop --inprocess")
    bus = check_bus_arguments(args)
    assert bus.run_id is not None
    out = Path(args.out) if args.out else Path("out") / slug(s.name)
    if out.exists() and not out.is_dir():
        raise BadInput(f"--out {out}: exists and is not a directory")
    foxglove = None
    if args.foxglove is not None:
        from diffmas.view.address import AddressError, served_address

        if args.inprocess:
            raise BadInput("--foxglove serves a run over real processes; drop --inprocess")
        try:
            foxglove = served_address(args.foxglove, args.foxglove_linger)
        except AddressError as exc:
            raise BadInput(str(exc)) from None
    a = assemble(s)
    check_controllers(a, args.scenario)  # every robot's controller imports and builds
    return RunRequest(s, a, out, bus.run_id, bus.listen, foxglove, args.foxglove_linger, _external(args, s),
                      args.external_timeout, check_hosting(args.agents_per_process, [s], inprocess=args.inprocess))


def _external(args: argparse.Namespace, s: Scenario) -> tuple[int, ...]:
    """The ``--external`` ids, checked against the scenario."""
    ids = tuple(args.external)
    if not ids:
        return ()
    if args.inprocess:
        raise BadInput("--external: an external agent needs real processes; drop --inprocess")
    if not args.external_timeout > 0:
        raise BadInput(f"--external-timeout {args.external_timeout}: must be > 0 (wall s)")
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


@guard
def main(args: argparse.Namespace) -> Exit:
    req = validate(args)
    out_dir(req.out)
    from diffmas.execute import execute  # heavy imports (zenoh, launcher) only once input is valid

    return as_exit(execute(req, inprocess=args.inprocess, quiet=args.quiet, shuffle=args.shuffle_start,
                           plots=not args.no_plots))
