"""The topics of a run: one table, the only place a key expression is spelled.

A run lives under its own prefix ``diffmas/<run>/`` so that concurrent runs on one router
never cross-talk.  Each :class:`Topic` of :data:`TOPICS` gives a key pattern relative to
that prefix (``agent/{agent}/cmd``: a chunk per ``/``, a ``{field}`` where a value goes),
the message type it carries (None: a liveliness token, a family of keys, or a key only old
recordings hold), who publishes it and who subscribes.  From the table come
:class:`diffmas.bus.keys.Keys` (the builders every node calls), :mod:`diffmas.bus.catalog`
(a concrete key → its topic and type: decoders, the recorder, replay, the fuzz tests) and
the recorder's channel schemas; ``tests/bus/test_bus_topics.py`` checks that nothing
else of the project spells a key and that docs/protocol.md lists every row.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cache

from diffmas.bus import messages as m

ROOT = "diffmas"
"""The first chunk of every key; the run id is the second."""

ID = "[0-9]{1,19}"
"""What a decimal id chunk matches (ASCII digits only)."""
_CHUNK = "[^/]*"

FIELDS: dict[str, tuple[str, str]] = {
    "agent": (ID, "<id>"),
    "cx": (ID, "<cx>"),
    "cy": (ID, "<cy>"),
    "pid": (ID, "<N>"),
    "role": (_CHUNK, "<role>"),
    "ident": (_CHUNK, "<id>"),
    "name": (_CHUNK, "<name>"),
}
"""Each ``{field}`` of a pattern: what a concrete key holds there (a regular expression),
and how docs/protocol.md writes it."""

_FIELD = re.compile(r"\{(\w+)\}")


@dataclass(frozen=True)
class Topic:
    """One row of the table: a key pattern of the run and what travels on it."""

    pattern: str
    """Relative to the run prefix; ``{field}`` (:data:`FIELDS`) where a value goes, ``**``
    (last chunk only) for every key below."""
    message: type[m.Message] | None
    sender: str
    receivers: str

    @property
    def head(self) -> str:
        """The pattern's first chunk (``agent``, ``clock``, ``beacon``, ...)."""
        return self.pattern.split("/", 1)[0]

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(_FIELD.findall(self.pattern))

    @property
    def spelled(self) -> str:
        """The pattern as docs/protocol.md writes it (``agent/<id>/cmd``)."""
        return _FIELD.sub(lambda f: FIELDS[f.group(1)][1], self.pattern)

    def key(self, **values: object) -> str:
        """The relative key with every field given."""
        return self.pattern.format_map(values)

    def wildcard(self, **values: object) -> str:
        """The relative key expression with the fields not given as ``*`` (``agent/*/cmd``)."""
        return self.pattern.format_map({f: values.get(f, "*") for f in self.fields})

    def subtree(self, **values: object) -> str:
        """Every key below the chunks up to the first field not given (``beacon/**``,
        ``ready/agent/**``)."""
        chunks: list[str] = []
        for chunk in self.pattern.split("/"):
            names = _FIELD.findall(chunk)
            if any(n not in values for n in names):
                break
            chunks.append(chunk.format_map(values) if names else chunk)
        return "/".join([*chunks, "**"])

    def match(self, rel: str) -> dict[str, str] | None:
        """The field values of relative key ``rel`` if it is one of this topic's, else None."""
        found = _regex(self.pattern).fullmatch(rel)
        return found.groupdict() if found is not None else None


@cache
def _regex(pattern: str) -> re.Pattern[str]:
    out = []
    for i, chunk in enumerate(pattern.split("/")):
        if chunk == "**":  # zero or more chunks below
            out.append(r"(?:/[\s\S]*)?" if i else r"[\s\S]*")
            continue
        pieces = _FIELD.split(chunk)  # literal, field, literal, ...
        text = "".join(re.escape(p) if j % 2 == 0 else f"(?P<{p}>{FIELDS[p][0]})" for j, p in enumerate(pieces))
        out.append(("/" if i else "") + text)
    return re.compile("".join(out))


# --- the table ---------------------------------------------------------------------
# control plane: clock and lifecycle
START = Topic("clock/start", m.Start, "launcher", "plant")
"""Every expected process is ready; begin tick 0."""
TICK = Topic("clock/tick", m.Tick, "plant", "observers (recorder, Foxglove view, launcher)")
"""A control tick: sensor samples, the manifest."""
DONE = Topic("clock/done", m.Done, "plant", "everyone")
"""The run has ended (the final summary)."""
SHUTDOWN = Topic("clock/shutdown", m.Shutdown, "launcher", "every node")
"""Exit now."""
# the plant's reports
STATUS = Topic("plant/status", m.Status, "plant", "launcher, recorder")
"""P(t) and the bodies since the previous tick."""
OBSTACLES = Topic("plant/obstacles", m.ObstacleFrame, "plant", "launcher, recorder")
"""Obstacle states and ground-truth safety per tick."""
SCENARIO = Topic("plant/scenario", m.RunSpec, "plant", "recorders")
"""The resolved scenario of the run."""
# per robot
ROBOT = Topic("agent/{agent}/**", None, "plant, agent", "plant, agent, launcher, recorder")
"""Every key of one robot (:meth:`diffmas.bus.keys.Keys.agent_of`)."""
AGENT_TICK = Topic("agent/{agent}/tick", m.AgentTick, "plant", "agent")
"""All the robot needs for a tick: readings, odometry, the beacons it heard."""
CMD = Topic("agent/{agent}/cmd", m.Command, "agent", "plant")
"""The command (acceleration, spray) for a tick."""
HELLO = Topic("agent/{agent}/hello", m.Hello, "agent", "plant")
"""Its protocol version, before ``ready``."""
WELCOME = Topic("agent/{agent}/welcome", m.Welcome, "plant", "agent, launcher")
"""Accepted or refused, with the plant's version."""
FAULT = Topic("agent/{agent}/fault", m.Fault, "agent", "plant")
"""Its controller failed; the run stops."""
NOTICE = Topic("agent/{agent}/notice", m.Notice, "plant", "agent, launcher, recorder")
"""Its command was refused, or it was dropped from the run, and why."""
STATE_V1 = Topic("agent/{agent}/state", None, "plant (protocol version 1)", "agent")
"""Odometry and beacons of protocol version 1: read from old recordings only
(:mod:`diffmas.recorder.legacy` has its type); nothing publishes it."""
# keyed beacon transport (comm.beacons = "keyed")
BEACON = Topic("beacon/{cx}/{cy}/{agent}", m.Beacon, "agent", "agents subscribed to cell (cx, cy)")
"""The robot's beacon, keyed by the spatial cell it is in."""
# diagnostics
DIAG = Topic("diag/{name}", None, "any node", "launcher, recorder")
"""Diagnostics by name (the named rows below are its members)."""
DIAG_COMM = Topic("diag/comm", m.CommDiag, "plant", "recorder")
"""Per-tick communication diagnostics."""
REJECTED = Topic("diag/rejected", m.Rejected, "every node", "launcher, recorder")
"""What a node refused, as its part of the run ends."""
RUN_INFO = Topic("diag/run", m.RunInfo, "launcher", "recorder")
"""What only the launcher knows, once the results are in; the recorder then finalises."""
# liveliness tokens
ALIVE = Topic("alive/{role}/{ident}", None, "every node", "launcher, plant, agents")
"""Held while the node's subscriptions are declared."""
READY = Topic("ready/{role}/{ident}/pid{pid}", None, "every node", "launcher, plant, agents")
"""Held once the node has also seen every peer it must hear; ``pid``: the OS process hosting it."""

TOPICS: tuple[Topic, ...] = (START, TICK, DONE, SHUTDOWN, STATUS, OBSTACLES, SCENARIO, AGENT_TICK, CMD, HELLO, WELCOME,
                             FAULT, NOTICE, STATE_V1, ROBOT, BEACON, DIAG_COMM, REJECTED, RUN_INFO, DIAG, ALIVE, READY)
"""Every row; where two match a key (a family and its member), the earlier is the more specific."""

PER_ROBOT: tuple[Topic, ...] = tuple(row for row in TOPICS
                                     if row.message is not None and row.pattern.startswith(ROBOT.head + "/"))
"""The messages of one robot's own keys (``agent/<id>/<chunk>``)."""
TOKENS: tuple[Topic, ...] = (ALIVE, READY)
