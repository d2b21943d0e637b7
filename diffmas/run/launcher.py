"""The launcher: router, plant, agents and recorder as separate OS processes.

Everything is forked from this warm process before it opens any Zenoh session
(:mod:`diffmas.run.procs`); it then connects as a client, waits for every ``ready``
liveliness token (never on sleeps), starts the plant, collects the plant's status
into a run result and shuts every child down in order: nodes first (the recorder
finalises its file), the router last.
"""

from __future__ import annotations

import os
import random
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import zenoh

from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import RunSpec, Shutdown, Start, Tick
from diffmas.bus.runner import mark
from diffmas.bus.zconfig import loopback_endpoint
from diffmas.bus.zenoh_bus import ZenohBus
from diffmas.recorder.messages import RunInfo
from diffmas.run.assembly import Assembly, Kill
from diffmas.run.collector import Collector, RunResult
from diffmas.run.nodes import agent_main, client_config, host_name, hosted_groups, plant_main, recorder_main, router_main
from diffmas.run.procs import Child, Supervisor
from diffmas.run.watch import RobotWatch

if TYPE_CHECKING:
    from diffmas.view.address import Address


VIEW_GRACE = 10.0
"""Wall seconds the launcher waits for the Foxglove view once every node is ready."""


class LaunchError(RuntimeError):
    """The run failed (a process died, or a wait timed out)."""


@dataclass
class LaunchOptions:
    run_id: str
    listen: str | None = None
    """The router's endpoint; default a free loopback port."""
    record: Path | None = None
    """Where the recorder writes the MCAP file (None: no recorder)."""
    metadata: dict[str, Any] = field(default_factory=dict)
    shuffle: int | None = None
    """Fork agents in an order shuffled by this seed (the start order must not matter)."""
    ready_timeout: float = 60.0
    run_timeout: float = 3600.0
    progress: Callable[[float, float], None] | None = None
    """Called with (simulated t, duration) as status arrives."""
    recorder_timeout: float = 15.0
    """How long the recorder may take to finalise its file at the end of a run."""
    missing_grace: float = 10.0
    """Wall seconds to wait for status samples still missing once Done has arrived
    (status is sent reliably: past this, the run fails rather than hang on a lost one)."""
    report_grace: float = 2.0
    """Wall seconds to wait, once the result is complete, for the nodes' reports of what
    they refused (``diag/rejected``); a node that sends none by then is named, not waited for."""
    phase: Callable[[str], None] | None = None
    """Called with a line as the run enters each phase (forked, ready, done)."""
    spec: RunSpec | None = None
    """The resolved scenario the plant publishes for recorders (e.g. one started alone)."""
    view: Address | None = None
    """Serve the run live in Foxglove at this (checked) address: the view node (None: no view)."""
    view_linger: float = 0.0
    """Wall seconds the view keeps serving after the run ends."""
    external: tuple[int, ...] = ()
    """Robots whose agents are not forked here but join from outside (``--external``)."""
    external_timeout: float = 60.0
    """How long (wall s) to wait for the external agents to be ready."""
    agents_per_process: int = 1
    """How many robots' agents each agent process hosts, on one session (``--agents-per-process``;
    :func:`diffmas.run.nodes.hosted_groups`).  1: one process per robot, the default.  Checked by
    :func:`diffmas.cli.verbs.check_hosting` (no ``faults.kill`` with more than 1)."""
    on_complete: Callable[[RunResult], None] | None = None
    """Called once, on this thread, with a snapshot of the result as soon as it is complete
    (the plant's Done and every sample it counts), before the nodes' reports are all in and
    the run shuts down: what only needs the samples (the plots) can start while the nodes end."""


@dataclass
class Launched:
    result: RunResult
    agent_pids: dict[int, int]
    wall: dict[str, float]


def launch(a: Assembly, opts: LaunchOptions, duration: float) -> Launched:
    """Run one scenario over real processes; raise LaunchError on failure.

    Every child is forked inside the ``try``: an interrupt or a failure at any point —
    while forking, before readiness, mid-run, while shutting down — ends them all.
    """
    t0 = time.monotonic()
    keys = Keys(opts.run_id)
    endpoint = opts.listen or loopback_endpoint()
    deadline = opts.run_timeout + opts.ready_timeout
    sup = Supervisor()
    n = a.n_agents
    children: dict[str, Child] = {}
    agents: dict[int, Child] = {}
    """Robot → the process hosting its agent."""
    hosts: list[Child] = []
    bus: ZenohBus | None = None
    view: Child | None = None
    result: RunResult | None = None
    phase = opts.phase or (lambda msg: None)
    try:
        mark("launch.fork")
        children["router"] = sup.spawn("router", lambda: router_main(endpoint, keys, deadline))
        children["plant"] = sup.spawn("plant", lambda: plant_main(a, keys, endpoint, deadline, spec=opts.spec))
        order = list(range(n))
        if opts.shuffle is not None:
            random.Random(opts.shuffle).shuffle(order)
        # The router and the plant start at once; the agents and the recorder once the
        # last of them is forked, so that this loop has a core to itself (diffmas.procs).
        with sup.held():
            own = [i for i in order if i not in opts.external]
            for group in hosted_groups(own, opts.agents_per_process):
                host = sup.spawn(host_name(group), partial(agent_main, a, keys, endpoint, group, deadline))
                hosts.append(host)
                agents.update(dict.fromkeys(group, host))
            if opts.record is not None:
                rec_path = opts.record
                children["recorder"] = sup.spawn(
                    "recorder", lambda: recorder_main(keys, endpoint, rec_path, opts.metadata, deadline,
                                                      exit_when_finished=True, finish_on="runinfo"))
            mark("launch.forked")  # the held children start as the block ends
        if opts.view is not None:
            # Not a node of the run: on no barrier, never critical, shut down last.
            view_addr, scenario = opts.view, opts.spec.scenario if opts.spec is not None else None
            view = sup.spawn("view", lambda: _view_main(keys, endpoint, view_addr, deadline, opts.view_linger,
                                                        scenario))
        nodes = [c for name, c in children.items() if name != "router"] + hosts
        phase(f"forked {len(sup.children)} processes")
        bus = ZenohBus(zenoh.open(client_config(endpoint)))
        mark("launch.open")
        collector = Collector(bus, keys)
        result = collector.result
        ready: dict[str, int] = {}

        def on_ready(key: str, alive: bool) -> None:
            parsed = keys.parse_token(key)
            if parsed and alive:
                ready[f"{parsed[1]}/{parsed[2]}"] = parsed[3]

        bus.watch_tokens(keys.all_ready, on_ready)
        robots = RobotWatch(bus, keys, sup.log)
        began: list[bool] = []

        def on_first_tick(key: str, payload: bytes) -> None:
            began.append(True)

        bus.subscribe(keys.tick, on_first_tick)
        want = {"router/0", "plant/0", *(f"agent/{i}" for i in range(n))}
        if opts.record is not None:
            want.add("recorder/0")
        # The plant is ready only once it has seen every agent's alive token, the outside ones too.
        outside = {f"agent/{i}" for i in opts.external} | ({"plant/0"} if opts.external else set())
        watch = _Watch(sup, result, opts.record, agents)

        others_at: list[float] = []

        def all_ready() -> bool:
            # The view is waited for only so that it sees tick 0, and not for long: a view
            # that died, or is not up VIEW_GRACE s after every node, is not waited for.
            if not want - outside <= ready.keys():
                return False
            if view is None or view.status is not None or "view/0" in ready:
                return True
            now = time.monotonic()
            if not others_at:
                others_at.append(now)
            if now - others_at[0] > VIEW_GRACE:
                sup.log(f"diffmas: the Foxglove view (pid {view.pid}) is not up after {VIEW_GRACE:.0f} s; "
                        "starting without waiting for it")
                return True
            return False

        _wait(all_ready, bus, watch, nodes + [children["router"]], opts.ready_timeout,
              lambda: _not_ready(want - outside - ready.keys(), n, robots, ready, endpoint, keys))
        if outside:
            print(f"diffmas run: router {endpoint}\ndiffmas run: run id {keys.run}\ndiffmas run: waiting up to "
                  f"{opts.external_timeout:g} s for external agents {', '.join(map(str, opts.external))}", flush=True)
            _wait(lambda: want <= ready.keys(), bus, watch, nodes + [children["router"]], opts.external_timeout,
                  lambda: _missing_external(opts, ready, robots, endpoint, keys))
        t_ready = time.monotonic()
        mark("launch.ready")
        phase(f"all {len(want)} nodes ready after {t_ready - t0:.2f} s; running")
        expect = tuple(sorted(want - {"router/0", "plant/0"}))
        if a.kills:  # subscribed before Start, so no status is missed
            _kill_on_schedule(bus, keys, sup, agents, list(a.kills))
        bus.publish(keys.start, codec.encode(Start(expect=expect, wall_time=time.time())))
        crit = [children["plant"], children["router"]] + ([children["recorder"]] if "recorder" in children else [])
        # The plant begins once its own session has seen every ready token: a token that
        # reached the launcher but never the plant must not leave the run waiting for ever.
        _wait(lambda: bool(began) or result.done is not None, bus, watch, crit, opts.ready_timeout,
              lambda: f"the plant did not begin tick 0 after Start (router {endpoint}, run id {keys.run})")
        bus.unsubscribe(keys.tick, on_first_tick)  # one is enough: the rest would only cost

        done_at: list[float] = []
        complete_at: list[float] = []
        on_complete = [opts.on_complete] if opts.on_complete is not None else []

        def progress() -> bool:
            if opts.progress and result.t:
                opts.progress(result.t[-1], duration)
            if result.done is not None and not done_at:
                done_at.append(time.monotonic())
                mark("launch.done")
            if on_complete and result.complete:
                assert bus is not None
                with bus.locked():  # the handlers go on filling the result (reports)
                    snapshot = result.snapshot()
                on_complete.pop()(snapshot)
                mark("launch.complete")
            if result.complete and not complete_at:
                complete_at.append(time.monotonic())
            if result.complete and not result.unreported(n):
                return True
            done = result.done  # not None once done_at is set
            if complete_at and time.monotonic() - complete_at[0] > opts.report_grace:
                sup.log(f"diffmas: no report of rejected messages from {', '.join(result.unreported(n)[:8])} "
                        f"within {opts.report_grace:g} s of the run's end")
                return True
            if done_at and done is not None and not result.complete and time.monotonic() - done_at[0] > opts.missing_grace:
                # Status is sent reliably: waiting longer would only turn a lost message
                # into a hang.
                raise LaunchError(f"the plant finished but {done.samples - len(result.t)} of its "
                                  f"{done.samples} status samples never arrived")
            return False

        _wait(progress, bus, watch, crit, opts.run_timeout, lambda: "the run did not finish")
        t_sim = time.monotonic()
        mark("launch.reports")
        phase(f"the plant's run ended after {t_sim - t_ready:.2f} s; shutting down")
        pids = {i: ready[f"agent/{i}"] for i in range(n)}
        if "recorder" in children:
            # What only the launcher knows goes into the file; the recorder then
            # finalises and exits before anyone is told to shut down.
            info = RunInfo(agent_processes=len(set(pids.values())), agent_pids={str(i): p for i, p in pids.items()},
                           wall={"startup": t_ready - t0, "sim": t_sim - t_ready, "total": time.monotonic() - t0})
            bus.publish(keys.diag("run"), codec.encode(info))
            if not sup.wait(opts.recorder_timeout, [children["recorder"]]):
                sup.log(f"diffmas: the recorder did not finalise within {opts.recorder_timeout:.0f} s; shutting it down")
            mark("launch.recorded")
        bus.publish(keys.shutdown, codec.encode(Shutdown()))
        sup.shutdown(grace=10.0, children=nodes)
        mark("launch.reaped")
        bus.close()
        bus = None
        mark("launch.closed")
        sup.shutdown(grace=5.0, children=[children["router"]])
        mark("launch.router")
        if view is not None:  # it heard the Shutdown too; it serves its last state for the linger
            sup.shutdown(grace=opts.view_linger + 5.0, children=[view])
        return Launched(result=result, agent_pids=pids, wall={
            "startup": t_ready - t0, "sim": t_sim - t_ready, "total": time.monotonic() - t0})
    finally:
        if sup.running():
            # An abort: tell the nodes (the recorder finalises on Shutdown or SIGINT),
            # then signal them directly — that works even when the router is gone.
            if bus is not None:
                try:
                    bus.publish(keys.shutdown, codec.encode(Shutdown(reason="abort")))
                except zenoh.ZError:
                    pass
            sup.shutdown(grace=0.5, children=[c for c in sup.children if c is not children.get("router")],
                         escalation=Supervisor.ABORT)
            sup.shutdown(grace=0.2, escalation=Supervisor.ABORT)
        if bus is not None:
            bus.close()


def _not_ready(missing: set[str], n: int, robots: RobotWatch, ready: dict[str, int], endpoint: str,
               keys: Keys) -> str:
    """Which nodes are not ready and, for each robot among them (or not yet welcomed by a
    plant that waits for it), why."""
    waiting_plant = "plant/0" in missing
    unready = [i for i in range(n) if f"agent/{i}" in missing or (waiting_plant and i not in robots.accepted)]
    why = "".join(f"; robot {i}: {robots.why_not_ready(i, f'agent/{i}' in ready)}" for i in unready[:8])
    return f"not ready: {', '.join(sorted(missing)[:8])} (router {endpoint}, run id {keys.run}){why}"


def _missing_external(opts: LaunchOptions, ready: dict[str, int], robots: RobotWatch, endpoint: str,
                      keys: Keys) -> str:
    """The external robots that did not join (no ready token, or one the plant never
    welcomed), where to join and why each is missing."""
    missing = [i for i in opts.external if f"agent/{i}" not in ready or i not in robots.accepted]
    why = "".join(f"; robot {i}: {robots.why_not_ready(i, f'agent/{i}' in ready)}" for i in missing)
    return (f"external agent(s) {', '.join(map(str, missing))} did not join (router {endpoint}, run id {keys.run})"
            + why)


@dataclass
class _Watch:
    """What a failure message needs: who the children are and how far the run got."""

    sup: Supervisor
    result: RunResult | None
    record: Path | None
    agents: dict[int, Child]

    def died(self, c: Child) -> str:
        how = (f"died with signal {-c.status} ({signal.Signals(-c.status).name})" if c.status is not None
               and c.status < 0 and -c.status in signal.valid_signals() else f"exited with status {c.status}")
        r = self.result
        when = (f" at tick {r.tick} (t = {r.t[-1]:.3f} s)" if r is not None and r.t else " before the run started")
        msg = f"{c.name} process (pid {c.pid}) {how}{when}"
        if c.name == "view":
            msg += "; the Foxglove view stopped"
        if c.name == "recorder" and self.record is not None:
            msg += (f"; {self.record} is incomplete: `diffmas recover {self.record} -o FIXED.mcap` "
                    f"saves what it holds")
        return msg


def _view_main(keys: Keys, endpoint: str, addr: Address, deadline: float, linger: float,
               scenario: dict[str, Any] | None) -> int:
    """The view's process body, imported in the child: the Foxglove SDK and its threads
    must never exist in this warm parent, which forks every node."""
    from diffmas.view.node import view_main

    return view_main(keys, endpoint, addr, deadline, linger=linger, scenario=scenario)


def _kill_on_schedule(bus: ZenohBus, keys: Keys, sup: Supervisor, agents: dict[int, Child], kills: list[Kill]) -> None:
    """Fault injection (``[faults] kill``): SIGKILL each agent's process as soon as the
    plant publishes a tick at t >= its time.  The plant drops it when its liveliness goes."""
    lock = threading.Lock()

    def on_tick(key: str, payload: bytes) -> None:
        try:
            t = codec.decode(Tick, payload).t
        except codec.MessageError:
            return
        with lock:
            while kills and t >= kills[0].at - 1e-9:
                k = kills.pop(0)
                child = agents.get(k.agent)
                if child is None or child.status is not None:
                    continue
                try:
                    os.kill(child.pid, signal.SIGKILL)
                except ProcessLookupError:
                    continue
                sup.log(f"diffmas: faults.kill: SIGKILL {child.name} (pid {child.pid}) at t = {t:.3f} s")
                child.planned_kill = True

    bus.subscribe(keys.tick, on_tick)


def _wait(done: Callable[[], bool], bus: ZenohBus, watch: _Watch, critical: list[Child], timeout: float,
          what: Callable[[], str]) -> None:
    """Dispatch until ``done()``; fail if a critical child exits or time runs out.

    An agent that dies is not critical (the plant drops it from the barrier); it is logged.
    """
    end = time.monotonic() + timeout
    while not done():
        for c in watch.sup.reap():
            if c in critical:
                raise LaunchError(watch.died(c))
            if c.status != 0 and not c.planned_kill:
                watch.sup.log(f"diffmas: {watch.died(c)}; the run carries on without it")
        if time.monotonic() > end:
            raise LaunchError(f"timed out after {timeout:.0f} s: {what()}")
        bus.dispatch(timeout=0.05)
        if bus.error is not None:
            raise LaunchError(f"launcher: {bus.error}")
