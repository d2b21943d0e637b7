"""The key expressions of a run, built from its table of topics (:mod:`diffmas.bus.topics`).

A run lives under its own prefix ``diffmas/<run>/`` so that concurrent runs on one
router never cross-talk.  Each builder below reads its row of the table: nothing here,
or anywhere outside that table, spells a topic.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from diffmas.bus import topics as t
from diffmas.bus.topics import ROOT as ROOT

AGENT_KEYS = tuple(row.pattern.rsplit("/", 1)[1] for row in t.PER_ROBOT)
"""The last chunk of every per-robot key ``agent/<id>/<chunk>`` that carries a message."""
_RUN_ID = re.compile(r"[A-Za-z0-9_.-]{1,64}")
_DIGITS = re.compile(t.ID)


def is_id(chunk: str) -> bool:
    """Whether a key chunk is a decimal id (ASCII digits only)."""
    return _DIGITS.fullmatch(chunk) is not None


def check_run_id(run_id: str) -> str:
    """Return ``run_id`` if it is a valid single key chunk, else raise ValueError."""
    if not _RUN_ID.fullmatch(run_id):
        raise ValueError(
            f"run id {run_id!r} must be 1-64 characters of letters, digits, '_', '.', '-'"
        )
    return run_id


DEFAULT_RUN_ID = "default"
"""The run id (key prefix ``diffmas/<run id>/``) of a run whose launcher is not told another."""


@dataclass(frozen=True)
class Keys:
    """Key expressions of one run (``diffmas/<run>/...``); each builder's row of
    :mod:`diffmas.bus.topics` says its message type, sender and receivers."""

    run: str

    def __post_init__(self) -> None:
        check_run_id(self.run)

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.run}"

    def _at(self, rel: str) -> str:
        return f"{self.prefix}/{rel}"

    def relative(self, key: str) -> str | None:
        """``key`` without the run prefix, or None if it is not a key of this run."""
        head = self.prefix + "/"
        return key[len(head):] if key.startswith(head) else None

    @property
    def everything(self) -> str:
        """Every key of the run (what a recorder subscribes to)."""
        return self._at("**")

    # --- control plane: clock and lifecycle -------------------------------------
    @property
    def start(self) -> str:
        """Launcher → plant: every expected process is ready; begin tick 0."""
        return self._at(t.START.key())

    @property
    def shutdown(self) -> str:
        """Launcher → every node: exit now."""
        return self._at(t.SHUTDOWN.key())

    @property
    def status(self) -> str:
        """Plant → launcher/recorder: P(t) and bodies since the previous tick."""
        return self._at(t.STATUS.key())

    @property
    def obstacles(self) -> str:
        """Plant → recorder/launcher: obstacle states and ground-truth safety per tick
        (:class:`diffmas.bus.messages.ObstacleFrame`)."""
        return self._at(t.OBSTACLES.key())

    @property
    def scenario(self) -> str:
        """Plant → recorder: the resolved scenario of the run (:class:`diffmas.bus.messages.RunSpec`)."""
        return self._at(t.SCENARIO.key())

    @property
    def done(self) -> str:
        """Plant → everyone: the run has ended (carries the final summary)."""
        return self._at(t.DONE.key())

    # --- plant → agents and observers ------------------------------------------
    @property
    def tick(self) -> str:
        """Plant → observers: a control tick (sensor samples, manifest: :class:`diffmas.bus.messages.Tick`)."""
        return self._at(t.TICK.key())

    def agent_tick(self, agent: int) -> str:
        """Plant → agent: all the robot needs for a tick — readings, odometry, the beacons
        it heard (:class:`diffmas.bus.messages.AgentTick`)."""
        return self._at(t.AGENT_TICK.key(agent=agent))

    @property
    def all_agent_ticks(self) -> str:
        """Every robot's :class:`diffmas.bus.messages.AgentTick` (what a tool watching the agents' inputs taps)."""
        return self._at(t.AGENT_TICK.wildcard())

    def state_v1(self, agent: int) -> str:
        """Protocol version 1's plant → agent odometry-and-beacons key: read from old
        recordings only (:mod:`diffmas.recorder.legacy`); nothing publishes it."""
        return self._at(t.STATE_V1.key(agent=agent))

    # --- agents ------------------------------------------------------------------
    def cmd(self, agent: int) -> str:
        """Agent → plant: the command (acceleration, spray) for a tick."""
        return self._at(t.CMD.key(agent=agent))

    @property
    def all_cmds(self) -> str:
        return self._at(t.CMD.wildcard())

    # --- the handshake and faults (docs/protocol.md) ---------------------------------
    def hello(self, agent: int) -> str:
        """Agent → plant: its protocol version (:class:`diffmas.bus.messages.Hello`), before ``ready``."""
        return self._at(t.HELLO.key(agent=agent))

    @property
    def all_hellos(self) -> str:
        return self._at(t.HELLO.wildcard())

    def welcome(self, agent: int) -> str:
        """Plant → agent: accepted or refused, with the plant's version (:class:`diffmas.bus.messages.Welcome`)."""
        return self._at(t.WELCOME.key(agent=agent))

    @property
    def all_welcomes(self) -> str:
        return self._at(t.WELCOME.wildcard())

    def fault(self, agent: int) -> str:
        """Agent → plant: its controller failed; the run stops (:class:`diffmas.bus.messages.Fault`)."""
        return self._at(t.FAULT.key(agent=agent))

    @property
    def all_faults(self) -> str:
        return self._at(t.FAULT.wildcard())

    def notice(self, agent: int) -> str:
        """Plant → agent (and launcher, recorder): its command was refused, or it was dropped
        from the run, and why (:class:`diffmas.bus.messages.Notice`)."""
        return self._at(t.NOTICE.key(agent=agent))

    @property
    def all_notices(self) -> str:
        return self._at(t.NOTICE.wildcard())

    # --- keyed beacon transport (comm.beacons = "keyed") ---------------------------
    def beacon(self, cell: tuple[int, int], agent: int) -> str:
        """Agent → neighbours: the robot's beacon, keyed by the spatial cell it is in."""
        return self._at(t.BEACON.key(cx=cell[0], cy=cell[1], agent=agent))

    def beacon_cell(self, cell: tuple[int, int]) -> str:
        """Every beacon sent from one spatial cell (what a receiver subscribes to)."""
        return self._at(t.BEACON.wildcard(cx=cell[0], cy=cell[1]))

    @property
    def all_beacons(self) -> str:
        """Every beacon of the run (broadcast mode: no range to limit the cells)."""
        return self._at(t.BEACON.subtree())

    # --- liveliness tokens --------------------------------------------------------
    def alive(self, role: str, ident: int | str = 0) -> str:
        """Token a node holds while its subscriptions are declared."""
        return self._at(t.ALIVE.key(role=role, ident=ident))

    def ready(self, role: str, ident: int | str = 0, pid: int = 0) -> str:
        """Token a node holds once it has also seen every peer it must hear.

        The last chunk is the OS process id hosting the node (``pid<N>``).
        """
        return self._at(t.READY.key(role=role, ident=ident, pid=pid))

    @property
    def all_alive(self) -> str:
        return self._at(t.ALIVE.subtree())

    @property
    def all_ready(self) -> str:
        return self._at(t.READY.subtree())

    @property
    def agents_ready(self) -> str:
        """The agents' ``ready`` tokens (one goes when its robot's process dies)."""
        return self._at(t.READY.subtree(role="agent"))

    # --- diagnostics ----------------------------------------------------------------
    def diag(self, name: str) -> str:
        """Diagnostics (counters, rejected payloads) by name; the run's own have their
        builders: :attr:`diag_comm`, :attr:`rejected`, :attr:`run_info`."""
        return self._at(t.DIAG.key(name=name))

    @property
    def diag_comm(self) -> str:
        """Plant → recorder: per-tick communication diagnostics (:class:`diffmas.bus.messages.CommDiag`)."""
        return self._at(t.DIAG_COMM.key())

    @property
    def rejected(self) -> str:
        """Every node → launcher/recorder: what it refused (:class:`diffmas.bus.messages.Rejected`)."""
        return self._at(t.REJECTED.key())

    @property
    def run_info(self) -> str:
        """Launcher → recorder: the launcher's facts once the results are in
        (:class:`diffmas.bus.messages.RunInfo`); the recorder then finalises its file."""
        return self._at(t.RUN_INFO.key())

    # --- parsing --------------------------------------------------------------------
    def kind(self, key: str) -> str:
        """``key`` relative to the run prefix with agent ids folded to ``*``
        (``agent/*/cmd``; beacons are ``beacon/**``; liveliness tokens ``ready/agent/*``);
        a key outside the run is ``other``."""
        rel = self.relative(key)
        if rel is None:
            return "other"
        for row in t.PER_ROBOT:
            if row.match(rel) is not None:
                return row.wildcard()
        parts = rel.split("/")
        if parts[0] == t.BEACON.head:  # beacon/<cx>/<cy>/<id>: cells and ids folded too
            return t.BEACON.subtree()
        if parts[0] in (row.head for row in t.TOKENS) and len(parts) >= 3:  # tokens: role kept, id and pid folded
            return "/".join((*parts[:2], "*"))
        return rel if len(rel) <= 64 else rel[:64] + "..."

    def parse_token(self, key: str) -> tuple[str, str, str, int] | None:
        """Split ``<prefix>/<kind>/<role>/<id>[/pid<N>]`` into (kind, role, id, pid)."""
        rel = self.relative(key)
        if rel is None:
            return None
        for row in t.TOKENS:
            m = row.match(rel)
            if m is not None:
                return row.head, m["role"], m["ident"], int(m.get("pid", 0))
        return None

    def agent_of(self, key: str) -> int | None:
        """The agent id in ``<prefix>/agent/<id>/...``, or None."""
        rel = self.relative(key)
        m = t.ROBOT.match(rel) if rel is not None else None
        return int(m["agent"]) if m is not None else None
