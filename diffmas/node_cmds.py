"""Single-node verbs for multi-host runs and debugging: router, plant, agent, recorder.

    diffmas router   --listen tcp/HOST:7447                    (HOST: this host's address the others reach)
    diffmas plant    SCENARIO --connect tcp/HOST:7447 --run-id R [--out DIR] [--with-recorder]
    diffmas agent    SCENARIO --connect tcp/HOST:7447 --run-id R --id I [--id J ...]
    diffmas recorder --connect tcp/HOST:7447 --run-id R -o RUN.mcap

Each also takes ``--zenoh-config FILE.json5``: the user's own Zenoh settings (TLS,
access control, ...) laid over ours by ``bus/zconfig.py``; a bad file exits 2.
The plant starts tick 0 once every agent of the scenario (and the recorder, with
``--with-recorder``) holds its ``ready`` token; each agent exits when the run is done.
The recorder needs no scenario: the plant publishes the resolved one (``plant/scenario``)
and the recorder stores it in its file's metadata.
Defaults are loopback only: ``tcp/127.0.0.1:7447``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from bus.keys import Keys, check_run_id
from bus.zconfig import EndpointError, ZenohConfigError, check_endpoint, load_user_config
from recorder.writer import COMPRESSION

from .assembly import assemble
from .scenario import ScenarioError, load_scenario, scenario_to_dict

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DAY = 86400.0


def _common(p: argparse.ArgumentParser, connect: bool = True) -> None:
    if connect:
        p.add_argument("--connect", default=DEFAULT_ENDPOINT, metavar="ENDPOINT", help=f"router endpoint ({DEFAULT_ENDPOINT})")
    p.add_argument("--run-id", default="default", help="key prefix diffmas/<RUN_ID>/...")
    p.add_argument("--deadline", type=float, default=DAY, help="exit after this many wall seconds")
    p.add_argument("--zenoh-config", default=None, metavar="FILE.json5",
                   help="your own Zenoh configuration (TLS, access control, ...) laid over ours; "
                        "endpoints and mode stay --listen/--connect and the verb's")


def _scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")


def add_parsers(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser("router", help="a Zenoh router for a multi-host run")
    r.add_argument("--listen", default=DEFAULT_ENDPOINT, metavar="ENDPOINT", help=f"endpoint to listen on ({DEFAULT_ENDPOINT})")
    _common(r, connect=False)
    r.set_defaults(func=router)
    p = sub.add_parser("plant", help="the plant node alone")
    _scenario_args(p)
    _common(p)
    p.add_argument("--out", default=None, help="write metrics.json here when the run ends")
    p.add_argument("--with-recorder", action="store_true", help="also wait for the recorder before tick 0")
    p.set_defaults(func=plant)
    a = sub.add_parser("agent", help="agent node(s) alone")
    _scenario_args(a)
    _common(a)
    a.add_argument("--id", dest="ids", type=int, action="append", required=True, help="agent id (repeatable: one process each)")
    a.set_defaults(func=agent)
    c = sub.add_parser("recorder", aliases=["record"], help="the recorder node alone (alias: record, DESIGN §7)")
    _common(c)
    c.add_argument("-o", "--output", required=True, help="MCAP file to write")
    c.add_argument("--compression", choices=COMPRESSION, default="zstd", help="of the MCAP chunks (zstd)")
    c.set_defaults(func=recorder)


def _check(args: argparse.Namespace) -> tuple[Keys, dict[str, Any] | None]:
    """The run's keys and the user's Zenoh configuration (None without --zenoh-config)."""
    for name in ("connect", "listen"):
        ep = getattr(args, name, None)
        if ep is not None:
            try:
                check_endpoint(ep, allow_remote=True)
            except EndpointError as exc:
                raise _Bad(f"--{name}: {exc}") from None
    try:
        keys = Keys(check_run_id(args.run_id))
    except ValueError as exc:
        raise _Bad(f"--run-id: {exc}") from None
    try:
        user = load_user_config(args.zenoh_config) if args.zenoh_config else None
    except ZenohConfigError as exc:
        raise _Bad(f"--zenoh-config {exc}") from None
    return keys, user


class _Bad(Exception):
    pass


def _guard(fn):  # type: ignore[no-untyped-def]
    def wrapped(args: argparse.Namespace) -> int:
        try:
            return fn(args)
        except (ScenarioError, _Bad) as exc:
            print(f"diffmas {args.verb}: {exc}", file=sys.stderr)
            return 2
    return wrapped


@_guard
def router(args: argparse.Namespace) -> int:
    keys, user = _check(args)
    from .nodes import router_main

    return router_main(args.listen, keys, args.deadline, user)


@_guard
def plant(args: argparse.Namespace) -> int:
    keys, user = _check(args)
    s = load_scenario(args.scenario, args.overrides, args.seed)
    a = assemble(s)
    expect = {f"agent/{i}" for i in range(a.n_agents)} | ({"recorder/0"} if args.with_recorder else set())
    out = Path(args.out) if args.out else None
    t0 = time.monotonic()
    from .nodes import plant_main
    from .run_cmd import run_spec

    spec = run_spec(s)  # published for recorders, e.g. `diffmas recorder` started alone
    if out is None:
        return plant_main(a, keys, args.connect, args.deadline, expect=expect, exit_when_finished=True, user=user,
                          spec=spec)
    # Collect the plant's own status in-process to write metrics.json at the end.
    from bus.runner import install_stop_handlers, serve

    from .collector import Collector
    from .metrics import build_metrics
    from .nodes import client_config
    from .run_cmd import write_json

    install_stop_handlers()
    holder: list[_PlantAndCollector] = []

    def make(bus):  # type: ignore[no-untyped-def]
        holder.append(_PlantAndCollector(
            a.plant_node(bus, keys, expect, spec), Collector(bus, keys), a.n_agents))
        return holder[0]

    status = serve(client_config(args.connect, user), keys, "plant", 0, make,
                   expect_alive=[keys.alive("agent", i) for i in range(a.n_agents)],
                   deadline_s=args.deadline, exit_when_finished=True)
    result = holder[0].collector.result
    if not result.complete:
        print("diffmas plant: the run did not complete", file=sys.stderr)
        return 1
    out.mkdir(parents=True, exist_ok=True)
    pc = holder[0]
    wall = {"total": time.monotonic() - t0}
    if pc.t_start is not None and pc.t_end is not None:
        wall |= {"startup": pc.t_start - t0, "sim": pc.t_end - pc.t_start}
    write_json(out / "metrics.json", build_metrics(
        result, scenario=scenario_to_dict(s), seed=s.seed, n_agents=s.n_agents, mobile=s.agents.mobile,
        agent_processes=0, wall=wall))
    return status


class _PlantAndCollector:
    """The plant node plus a collector of its own reports; finished once Done is back
    with every status sample, and every live node's report of what it rejected (or
    ``REPORT_GRACE`` s after the run completed, whichever comes first).

    Notes the monotonic time (s) of the first poll after tick 0 began and of the first
    poll that saw the run complete: the ``startup`` and ``sim`` wall times of metrics.json.
    """

    REPORT_GRACE = 3.0

    def __init__(self, plant, collector, n_agents: int) -> None:  # type: ignore[no-untyped-def]
        self.plant, self.collector, self.n = plant, collector, n_agents
        self.t_start: float | None = None
        self.t_end: float | None = None
        self._now = 0.0

    @property
    def finished(self) -> bool:
        r = self.collector.result
        if not r.complete:
            return False
        return not r.unreported(self.n) or (self.t_end is not None and self._now - self.t_end > self.REPORT_GRACE)

    def poll(self, now: float) -> None:
        self.plant.poll(now)
        self._now = now
        if self.t_start is None and self.plant.started:
            self.t_start = now
        if self.t_end is None and self.collector.result.complete:
            self.t_end = now


@_guard
def agent(args: argparse.Namespace) -> int:
    keys, user = _check(args)
    s = load_scenario(args.scenario, args.overrides, args.seed)
    a = assemble(s)
    bad = [i for i in args.ids if not 0 <= i < a.n_agents]
    if bad:
        raise _Bad(f"--id {bad[0]}: the scenario has agents 0..{a.n_agents - 1}")
    from .nodes import agent_main

    if len(args.ids) == 1:
        return agent_main(a, keys, args.connect, args.ids[0], args.deadline, user)
    from .procs import Supervisor

    sup = Supervisor()
    kids = [sup.spawn(f"agent-{i}", lambda i=i: agent_main(a, keys, args.connect, i, args.deadline, user)) for i in args.ids]
    try:
        sup.wait(args.deadline)
    finally:
        sup.shutdown(grace=1.0)
    return max(abs(c.status or 0) for c in kids) and 1


@_guard
def recorder(args: argparse.Namespace) -> int:
    keys, user = _check(args)
    from .nodes import recorder_main

    return recorder_main(keys, args.connect, Path(args.output), {"run_id": args.run_id}, args.deadline,
                         exit_when_finished=True, user=user, compression=args.compression)
