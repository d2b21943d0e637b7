"""Which message type travels on which key (for the recorder, replay and tools)."""

from __future__ import annotations

from diffmas.bus.keys import Keys, is_id
from diffmas.bus.messages import (
    AgentTick,
    Beacon,
    Command,
    CommDiag,
    Done,
    Fault,
    Hello,
    Message,
    Notice,
    ObstacleFrame,
    Rejected,
    RunSpec,
    Shutdown,
    Start,
    Status,
    Tick,
    Welcome,
)


def type_for_key(keys: Keys, key: str) -> type[Message] | None:
    """The message type published on concrete ``key`` of this run, or None."""
    head = keys.prefix + "/"
    if not key.startswith(head):
        return None
    rest = key[len(head):]
    fixed: dict[str, type[Message]] = {
        "clock/start": Start,
        "clock/done": Done,
        "clock/shutdown": Shutdown,
        "clock/tick": Tick,
        "plant/status": Status,
        "plant/obstacles": ObstacleFrame,
        "plant/scenario": RunSpec,
        "diag/comm": CommDiag,
        "diag/rejected": Rejected,
    }
    if rest in fixed:
        return fixed[rest]
    parts = rest.split("/")
    if len(parts) == 3 and parts[0] == "agent" and is_id(parts[1]):
        per_agent: dict[str, type[Message]] = {"tick": AgentTick, "cmd": Command, "hello": Hello, "welcome": Welcome,
                                               "fault": Fault, "notice": Notice}
        return per_agent.get(parts[2])
    if len(parts) == 4 and parts[0] == "beacon" and all(is_id(c) for c in parts[1:]):
        return Beacon
    return None
