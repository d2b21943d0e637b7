"""``diffmas openloop RUN.mcap``: re-run the agents on a recording, open loop, and diff.

Each robot's recorded ticks (sensor mesh, odometry, the beacons it heard: its
``AgentTick``s; in a recording of protocol version 1, its tick and state joined by
:mod:`diffmas.recorder.legacy`) are fed, in tick order, to fresh :class:`diffmas.agents.node.AgentNode`
instances — this version's agent code — over an in-memory bus; the commands they
publish are compared field by field with the recorded ones.  The same code gives
zero differences; a controller change shows where and how much its decisions move
(a regression check).  ``--set KEY=VALUE`` changes the scenario's agent settings
for the re-run (e.g. ``--set agents.kp=4``).  Exit 0 when nothing differs beyond
``--tol``, 1 when something does, 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from diffmas.cli.verbs import guard, set_argument
from diffmas.exits import BadInput, Exit

if TYPE_CHECKING:
    from diffmas.bus.keys import Keys
    from diffmas.bus.messages import AgentTick, Command
    from diffmas.recorder.reader import Recording
    from diffmas.runs.assembly import Assembly


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording", help="the MCAP file of a run")
    set_argument(p, help="change a scenario key for the re-run (repeatable), e.g. agents.kp=4")
    p.add_argument("--tol", type=float, default=0.0, help="absolute tolerance on float fields (default 0: exact)")
    p.add_argument("--show", type=int, default=10, metavar="N", help="list the first N differences (default 10)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=main)


def _numeric(v: Any) -> tuple[float, ...] | None:
    """A float field (or a tuple of numbers holding at least one float) as numbers, else None."""
    if isinstance(v, float):
        return (v,)
    if isinstance(v, tuple) and v and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v) \
            and any(isinstance(x, float) for x in v):
        return tuple(float(x) for x in v)
    return None


@dataclass
class Report:
    ticks: int = 0
    agents: int = 0
    compared: int = 0
    differing: int = 0
    missing: int = 0
    """Recorded commands the re-run did not produce (or the other way round)."""
    max_abs: dict[str, float] = field(default_factory=dict)
    """Largest absolute difference of each float field of Command; other fields compare exactly."""
    first: list[dict[str, Any]] = field(default_factory=list)


def compare(recorded: dict[tuple[int, int], Command], rerun: dict[tuple[int, int], Command], tol: float,
            show: int) -> Report:
    rep = Report()
    rep.ticks = len({t for t, _ in recorded})
    rep.agents = len({a for _, a in recorded})
    for k in sorted(set(recorded) | set(rerun)):
        a, b = recorded.get(k), rerun.get(k)
        if a is None or b is None:
            rep.missing += 1
            if len(rep.first) < show:
                rep.first.append({"tick": k[0], "agent": k[1], "field": "(command)",
                                  "recorded": a is not None, "rerun": b is not None})
            continue
        rep.compared += 1
        when = {"tick": k[0], "t": a.t, "agent": k[1]}  # t: the simulated time the command answers
        diffs = []
        for name in a.__struct_fields__:
            x, y = getattr(a, name), getattr(b, name)
            nx, ny = _numeric(x), _numeric(y)
            if nx is not None and ny is not None and len(nx) == len(ny):
                d = max((abs(p - q) for p, q in zip(nx, ny)), default=0.0)
                rep.max_abs[name] = max(rep.max_abs.get(name, 0.0), d)
                if d > tol:
                    diffs.append((name, x, y))
            elif x != y:
                diffs.append((name, x, y))
        if diffs:
            rep.differing += 1
            for name, x, y in diffs:
                if len(rep.first) < show:
                    rep.first.append({**when, "field": name, "recorded": x, "rerun": y})
    return rep


def _readable(*unpack: Callable[[], object]) -> bool:
    """Whether every packed column unpacks (an agent refuses a tick where one does not)."""
    try:
        for f in unpack:
            f()
    except ValueError:
        return False
    return True


def _takes(msg: AgentTick) -> bool:
    """Whether an agent would take ``msg`` (its packed columns whole and finite)."""
    return _readable(msg.readings, msg.heard, msg.expected)


def openloop(path: str, overrides: list[str], tol: float = 0.0, show: int = 10) -> Report:
    """Re-run the agents on the recording at ``path`` (with ``--set`` ``overrides``) and compare."""
    from diffmas.recorder.reader import open_recording

    rec = open_recording(path)
    a = _assembly(rec, overrides)
    recorded, ticks = _read(rec, a.n_agents)
    return compare(recorded, _rerun(a, rec.keys, ticks), tol, show)


def _assembly(rec: Recording, overrides: list[str]) -> Assembly:
    """The recorded scenario's assembly (with ``--set`` ``overrides``), its controllers checked."""
    from diffmas.report.analysis import recorded_scenario
    from diffmas.runs.assembly import assemble
    from diffmas.scenario.controllers import check_controllers
    from diffmas.scenario.root import scenario_from_dict

    source = f"{rec.path} (diffmas.run metadata)"
    s, raw = recorded_scenario(rec)
    if overrides:
        s = scenario_from_dict(raw, source, overrides)
    a = assemble(s)
    # The re-run builds the recorded controllers: one that does not import here (its module
    # not on this machine's path) is bad input naming the file, key, module and error.
    check_controllers(a, source)
    return a


def _read(rec: Recording, n_agents: int) -> tuple[dict[tuple[int, int], Command], dict[int, dict[int, bytes]]]:
    """The recorded commands, (tick, agent) → Command, and what the agents are fed: tick →
    agent → its AgentTick payload (in a recording of protocol version 1, its tick and state joined)."""
    from diffmas.bus import codec
    from diffmas.bus.messages import AgentTick, Command, Tick
    from diffmas.recorder.legacy import BodyState, agent_tick

    keys = rec.keys
    ticks: dict[int, dict[int, bytes]] = {}
    old_ticks: dict[int, Tick] = {}
    old_states: dict[int, dict[int, BodyState]] = {}
    recorded: dict[tuple[int, int], Command] = {}
    cmd_topics = {keys.cmd(i) for i in range(n_agents)}
    tick_topics = {keys.agent_tick(i) for i in range(n_agents)}
    state_topics = {keys.state_v1(i) for i in range(n_agents)}  # protocol version 1
    skipped: dict[str, str] = {}
    for ch, msg in rec.messages({keys.tick} | cmd_topics | tick_topics | state_topics):
        # A payload that is not its key's message was refused by the run's nodes too
        # (a malformed message is recorded like any other): skip it, say so.
        try:
            if ch.topic in tick_topics:
                at = codec.decode(AgentTick, msg.data)
                # The first of a tick the agent would take (it refuses a repeat, and an
                # AgentTick whose packed readings or beacons are not whole and finite).
                if keys.agent_tick(at.agent) == ch.topic and at.agent not in ticks.get(at.tick, {}) and _takes(at):
                    ticks.setdefault(at.tick, {})[at.agent] = msg.data
            elif ch.topic == keys.tick:
                tk = codec.decode(Tick, msg.data)
                if tk.tick not in old_ticks and _readable(tk.readings):
                    old_ticks[tk.tick] = tk
            elif ch.topic in state_topics:
                state = codec.decode(BodyState, msg.data)
                if keys.state_v1(state.agent) == ch.topic:
                    old_states.setdefault(state.tick, {}).setdefault(state.agent, state)
            else:
                c = codec.decode(Command, msg.data)
                if keys.cmd(c.agent) == ch.topic:
                    recorded[(c.tick, c.agent)] = c
        except codec.MessageError as exc:
            skipped.setdefault(ch.topic, str(exc))
    for k, states in old_states.items():  # a recording of protocol version 1: join tick and state
        if k in old_ticks and k not in ticks:
            ticks[k] = {i: codec.encode(agent_tick(old_ticks[k], st)) for i, st in states.items()}
    _check_read(rec, ticks, skipped)
    return recorded, ticks


def _check_read(rec: Recording, ticks: dict[int, dict[int, bytes]], skipped: dict[str, str]) -> None:
    """Say which topics had messages that do not decode (``skipped``: topic → why); a
    recording with no tick to feed the agents is bad input."""
    from diffmas.recorder.reader import BadRecording

    if skipped:
        topic, why = next(iter(skipped.items()))
        print(f"diffmas openloop: {rec.path}: skipped messages that do not decode on {len(skipped)} topic(s), "
              f"e.g. {topic}: {why}", file=sys.stderr)
    if not ticks:
        raise BadRecording(f"{rec.path}: holds no ticks ({rec.keys.prefix}/agent/<id>/tick)"
                           + (" that decode (recorded by an incompatible version?)" if skipped else ""))


def _rerun(a: Assembly, keys: Keys, ticks: dict[int, dict[int, bytes]]) -> dict[tuple[int, int], Command]:
    """Fresh agent nodes of this version fed ``ticks`` in order over an in-memory bus: the
    commands they publish, (tick, agent) → Command."""
    from diffmas.bus import codec
    from diffmas.bus.messages import Command
    from diffmas.bus.transport import MemoryBus, MemoryHub

    hub = MemoryHub()
    nodes = [a.agent_node(MemoryBus(hub), keys, i) for i in range(a.n_agents)]
    rerun: dict[tuple[int, int], Command] = {}

    def capture(key: str, payload: bytes) -> None:
        c = codec.decode(Command, payload)
        rerun[(c.tick, c.agent)] = c

    feed = MemoryBus(hub)
    feed.subscribe(keys.all_cmds, capture)
    for tick in sorted(ticks):
        for agent, payload in sorted(ticks[tick].items()):
            feed.publish(keys.agent_tick(agent), payload)
        hub.run()
    del nodes
    return rerun


@guard
def main(args: argparse.Namespace) -> Exit:
    if args.tol < 0:
        raise BadInput(f"--tol {args.tol}: must be ≥ 0")
    rep = openloop(args.recording, args.overrides, args.tol, args.show)
    if args.json:
        print(json.dumps(rep.__dict__, indent=1, default=str))
    else:
        print(f"{args.recording}: {rep.compared} commands compared ({rep.ticks} ticks × {rep.agents} agents); "
              f"{rep.differing} differ, {rep.missing} missing; max |Δ| " +
              ", ".join(f"{k} {v:.3g}" for k, v in rep.max_abs.items()))
        for d in rep.first:
            when = f" (t = {d['t']:g} s)" if "t" in d else ""
            print(f"  tick {d['tick']}{when} agent {d['agent']}: {d['field']}: recorded {d['recorded']} → now {d['rerun']}")
    if rep.compared == 0:
        print("diffmas openloop: no command was compared", file=sys.stderr)
        return Exit.FAIL
    return Exit.OK if rep.differing == 0 and rep.missing == 0 else Exit.FAIL
