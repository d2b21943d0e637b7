"""Checks of a recorded MCAP file shared by the in-memory and the multi-process tests."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

UNTIMED = {"diffmas.Start", "diffmas.Shutdown", "diffmas.RunInfo", "diffmas.Rejected", "diffmas.Hello",
           "diffmas.Welcome"}
"""Bus message types with no simulated time of their own (publish_time: the latest seen)."""


def _own_time(msg: dict[str, Any]) -> float | None:
    """A message's simulated time from its decoded JSON (independent of recorder/stamps.py)."""
    t = msg.get("t")
    if isinstance(t, list):
        return float(t[-1]) if t else None
    return float(t) if isinstance(t, (int, float)) else None


def check_sim_times(path: Path) -> dict[str, int]:
    """Assert every bus message's publish_time is its simulated time, and every Command's
    ``t`` is the time of the tick it answers; return messages checked per schema name."""
    checked: dict[str, int] = {}
    tick_t: dict[int, float] = {}
    cmds: list[dict[str, Any]] = []
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if channel.metadata.get("diffmas.origin") != "bus":
                continue
            msg = json.loads(message.data)
            t = _own_time(msg)
            if t is None:
                assert schema.name in UNTIMED or (schema.name == "diffmas.Status" and msg["t"] == []), \
                    (channel.topic, schema.name, message.data[:80])
                continue
            assert message.publish_time == round(t * 1e9), (channel.topic, message.publish_time, t)
            checked[schema.name] = checked.get(schema.name, 0) + 1
            if schema.name == "diffmas.Tick":
                tick_t[msg["tick"]] = msg["t"]
            elif schema.name == "diffmas.Command":
                cmds.append(msg)
    assert cmds and all(c["t"] == tick_t[c["tick"]] for c in cmds)
    return checked
