"""Every key expression of a run, spelled in one place.

A run lives under its own prefix ``diffmas/<run>/`` so that concurrent runs on one
router never cross-talk.  Nothing outside this module writes a topic string.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

ROOT = "diffmas"
AGENT_KEYS = ("tick", "cmd", "hello", "welcome", "fault", "notice")
"""The last chunk of every per-robot key ``agent/<id>/<chunk>``."""
_RUN_ID = re.compile(r"[A-Za-z0-9_.-]{1,64}")
_DIGITS = re.compile(r"[0-9]{1,19}")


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


@dataclass(frozen=True)
class Keys:
    """Key expressions of one run (``diffmas/<run>/...``)."""

    run: str

    def __post_init__(self) -> None:
        check_run_id(self.run)

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.run}"

    @property
    def everything(self) -> str:
        """Every key of the run (what a recorder subscribes to)."""
        return f"{self.prefix}/**"

    # --- control plane: clock and lifecycle -------------------------------------
    @property
    def start(self) -> str:
        """Launcher → plant: every expected process is ready; begin tick 0."""
        return f"{self.prefix}/clock/start"

    @property
    def shutdown(self) -> str:
        """Launcher → every node: exit now."""
        return f"{self.prefix}/clock/shutdown"

    @property
    def status(self) -> str:
        """Plant → launcher/recorder: P(t) and bodies since the previous tick."""
        return f"{self.prefix}/plant/status"

    @property
    def obstacles(self) -> str:
        """Plant → recorder/launcher: obstacle states and ground-truth safety per tick
        (:class:`diffmas.bus.messages.ObstacleFrame`)."""
        return f"{self.prefix}/plant/obstacles"

    @property
    def scenario(self) -> str:
        """Plant → recorder: the resolved scenario of the run (:class:`diffmas.bus.messages.RunSpec`)."""
        return f"{self.prefix}/plant/scenario"

    @property
    def done(self) -> str:
        """Plant → everyone: the run has ended (carries the final summary)."""
        return f"{self.prefix}/clock/done"

    # --- plant → agents and observers ------------------------------------------
    @property
    def tick(self) -> str:
        """Plant → observers: a control tick (sensor samples, manifest: :class:`diffmas.bus.messages.Tick`)."""
        return f"{self.prefix}/clock/tick"

    def agent_tick(self, agent: int) -> str:
        """Plant → agent: all the robot needs for a tick — readings, odometry, the beacons
        it heard (:class:`diffmas.bus.messages.AgentTick`)."""
        return f"{self.prefix}/agent/{agent}/tick"

    @property
    def all_agent_ticks(self) -> str:
        """Every robot's :class:`diffmas.bus.messages.AgentTick` (what a tool watching the agents' inputs taps)."""
        return f"{self.prefix}/agent/*/tick"

    def state_v1(self, agent: int) -> str:
        """Protocol version 1's plant → agent odometry-and-beacons key: read from old
        recordings only (:mod:`diffmas.recorder.legacy`); nothing publishes it."""
        return f"{self.prefix}/agent/{agent}/state"

    # --- agents ------------------------------------------------------------------
    def cmd(self, agent: int) -> str:
        """Agent → plant: the command (acceleration, spray) for a tick."""
        return f"{self.prefix}/agent/{agent}/cmd"

    @property
    def all_cmds(self) -> str:
        return f"{self.prefix}/agent/*/cmd"

    # --- the handshake and faults (docs/protocol.md) ---------------------------------
    def hello(self, agent: int) -> str:
        """Agent → plant: its protocol version (:class:`diffmas.bus.messages.Hello`), before ``ready``."""
        return f"{self.prefix}/agent/{agent}/hello"

    @property
    def all_hellos(self) -> str:
        return f"{self.prefix}/agent/*/hello"

    def welcome(self, agent: int) -> str:
        """Plant → agent: accepted or refused, with the plant's version (:class:`diffmas.bus.messages.Welcome`)."""
        return f"{self.prefix}/agent/{agent}/welcome"

    @property
    def all_welcomes(self) -> str:
        return f"{self.prefix}/agent/*/welcome"

    def fault(self, agent: int) -> str:
        """Agent → plant: its controller failed; the run stops (:class:`diffmas.bus.messages.Fault`)."""
        return f"{self.prefix}/agent/{agent}/fault"

    @property
    def all_faults(self) -> str:
        return f"{self.prefix}/agent/*/fault"

    def notice(self, agent: int) -> str:
        """Plant → agent (and launcher, recorder): its command was refused, or it was dropped
        from the run, and why (:class:`diffmas.bus.messages.Notice`)."""
        return f"{self.prefix}/agent/{agent}/notice"

    @property
    def all_notices(self) -> str:
        return f"{self.prefix}/agent/*/notice"

    # --- keyed beacon transport (comm.beacons = "keyed") ---------------------------
    def beacon(self, cell: tuple[int, int], agent: int) -> str:
        """Agent → neighbours: the robot's beacon, keyed by the spatial cell it is in."""
        return f"{self.prefix}/beacon/{cell[0]}/{cell[1]}/{agent}"

    def beacon_cell(self, cell: tuple[int, int]) -> str:
        """Every beacon sent from one spatial cell (what a receiver subscribes to)."""
        return f"{self.prefix}/beacon/{cell[0]}/{cell[1]}/*"

    @property
    def all_beacons(self) -> str:
        """Every beacon of the run (broadcast mode: no range to limit the cells)."""
        return f"{self.prefix}/beacon/**"

    # --- liveliness tokens --------------------------------------------------------
    def alive(self, role: str, ident: int | str = 0) -> str:
        """Token a node holds while its subscriptions are declared."""
        return f"{self.prefix}/alive/{role}/{ident}"

    def ready(self, role: str, ident: int | str = 0, pid: int = 0) -> str:
        """Token a node holds once it has also seen every peer it must hear.

        The last chunk is the OS process id hosting the node (``pid<N>``).
        """
        return f"{self.prefix}/ready/{role}/{ident}/pid{pid}"

    @property
    def all_alive(self) -> str:
        return f"{self.prefix}/alive/**"

    @property
    def all_ready(self) -> str:
        return f"{self.prefix}/ready/**"

    @property
    def agents_ready(self) -> str:
        """The agents' ``ready`` tokens (one goes when its robot's process dies)."""
        return f"{self.prefix}/ready/agent/**"

    def diag(self, name: str) -> str:
        """Diagnostics (counters, rejected payloads)."""
        return f"{self.prefix}/diag/{name}"

    @property
    def rejected(self) -> str:
        """Every node → launcher/recorder: what it refused (:class:`diffmas.bus.messages.Rejected`)."""
        return self.diag("rejected")

    def kind(self, key: str) -> str:
        """``key`` relative to the run prefix with agent ids folded to ``*``
        (``agent/*/cmd``; beacons are ``beacon/**``; liveliness tokens ``ready/agent/*``);
        a key outside the run is ``other``."""
        head = self.prefix + "/"
        if not key.startswith(head):
            return "other"
        parts = key[len(head):].split("/")
        if len(parts) == 3 and parts[0] == "agent" and is_id(parts[1]) and parts[2] in AGENT_KEYS:
            return f"agent/*/{parts[2]}"
        if parts[0] == "beacon":  # beacon/<cx>/<cy>/<id>: cells and ids folded too
            return "beacon/**"
        if parts[0] in ("ready", "alive") and len(parts) >= 3:  # tokens: role kept, id and pid folded
            return f"{parts[0]}/{parts[1]}/*"
        rest = "/".join(parts)
        return rest if len(rest) <= 64 else rest[:64] + "..."

    @property
    def diag_comm(self) -> str:
        """Plant → recorder: per-tick communication diagnostics (:class:`diffmas.bus.messages.CommDiag`)."""
        return self.diag("comm")

    def parse_token(self, key: str) -> tuple[str, str, str, int] | None:
        """Split ``<prefix>/<kind>/<role>/<id>[/pid<N>]`` into (kind, role, id, pid)."""
        head = self.prefix + "/"
        if not key.startswith(head):
            return None
        parts = key[len(head):].split("/")
        if parts[0] == "alive" and len(parts) == 3:
            return parts[0], parts[1], parts[2], 0
        if parts[0] == "ready" and len(parts) == 4 and parts[3].startswith("pid") and is_id(parts[3][3:]):
            return parts[0], parts[1], parts[2], int(parts[3][3:])
        return None

    def agent_of(self, key: str) -> int | None:
        """The agent id in ``<prefix>/agent/<id>/...``, or None."""
        head = self.prefix + "/agent/"
        if not key.startswith(head):
            return None
        chunk = key[len(head):].split("/", 1)[0]
        return int(chunk) if is_id(chunk) else None
