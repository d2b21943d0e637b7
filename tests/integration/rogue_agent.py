"""An external agent that first misbehaves, then runs the standalone agent (for the tests).

    python tests/integration/rogue_agent.py ENDPOINT RUN ID [MODE]

Before it behaves it sends, on its own keys: a Hello that is not JSON, a Hello naming
protocol version 99 (and prints the plant's refusal, ``REFUSED <reason>``), and a
command that does not decode.  MODE:

- ``--only-wrong-version``: it stops there (exit 0);
- ``--refused-then-ready``: it then declares its ``alive`` and ``ready`` tokens anyway
  and holds them (at most HOLD_S s, or until the test ends it);
- ``--ready-without-hello``: it sends nothing, declares its ``alive`` and ``ready``
  tokens with no Hello at all, prints the plant's answer (``REFUSED <reason>``) and holds;
- ``--wrong-t``: no misbehaviour first; it runs the standalone agent, whose every
  command carries a ``t`` one nanosecond off its tick's time.
"""

from __future__ import annotations

import importlib.util
import json
import sys
import time
from pathlib import Path

import zenoh

# The reference agent, loaded from its file: it is an example, not a module of the project.
_SPEC = importlib.util.spec_from_file_location(
    "standalone_agent", Path(__file__).resolve().parents[2] / "examples" / "agents" / "standalone_agent.py")
assert _SPEC is not None and _SPEC.loader is not None
standalone_agent = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(standalone_agent)

HOLD_S = 120.0
"""The longest a rogue holds its tokens (the test ends it sooner, by its pid)."""


def _session(endpoint: str) -> zenoh.Session:
    # Retry the router for up to 20 s (a loaded machine may take that long to accept).
    config = {"mode": "client", "connect": {"endpoints": [endpoint], "timeout_ms": 20000, "exit_on_failure": True,
                                            "retry": {"period_init_ms": 50, "period_max_ms": 1000}},
              "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
              # No shared-memory transport (the router has none): its handshake draws on a
              # machine-wide pool, and a client can hang in it until its connect timeout.
              "transport": {"shared_memory": {"enabled": False}}}
    return zenoh.open(zenoh.Config.from_json5(json.dumps(config)))


def _tokens(session: zenoh.Session, prefix: str, me: int) -> list[zenoh.LivelinessToken]:
    """Robot ``me``'s alive and ready tokens, declared (held while the list is)."""
    return [session.liveliness().declare_token(f"{prefix}/{kind}/agent/{me}{tail}")
            for kind, tail in (("alive", ""), ("ready", "/pid0"))]


def ready_without_hello(endpoint: str, run: str, me: int) -> None:
    prefix = f"diffmas/{run}"
    session = _session(endpoint)
    welcome = session.declare_subscriber(f"{prefix}/agent/{me}/welcome")
    session.liveliness().declare_subscriber(f"{prefix}/alive/plant/0", history=True).recv()
    tokens = _tokens(session, prefix, me)
    answer = json.loads(welcome.recv().payload.to_bytes())
    print(f"REFUSED {answer['reason']}" if not answer["accepted"] else "ACCEPTED", flush=True)
    time.sleep(HOLD_S)
    del tokens


def misbehave(endpoint: str, run: str, me: int, then_ready: bool = False) -> None:
    prefix = f"diffmas/{run}"
    session = _session(endpoint)
    welcome = session.declare_subscriber(f"{prefix}/agent/{me}/welcome")
    session.liveliness().declare_subscriber(f"{prefix}/alive/plant/0", history=True).recv()
    hello = session.declare_publisher(f"{prefix}/agent/{me}/hello")
    matching = hello.declare_matching_listener()
    while not hello.matching_status.matching:  # until the plant's subscription is known here
        matching.recv()
    hello.put(b"\xffnot json")
    session.put(f"{prefix}/agent/{me}/cmd", b'{"tick": "zero"}')
    hello.put(json.dumps({"agent": me, "protocol": 99, "name": "rogue"}))
    answer = json.loads(welcome.recv().payload.to_bytes())
    print(f"REFUSED {answer['reason']}" if not answer["accepted"] else "ACCEPTED", flush=True)
    if then_ready:
        tokens = _tokens(session, prefix, me)
        print("TOKENS UP", flush=True)
        time.sleep(HOLD_S)
        del tokens
    session.close()


def _off_by_a_nanosecond() -> None:
    """Make the standalone agent's commands carry t + 1e-9 s: a recomputed tick time."""
    decide = standalone_agent.Robot.decide

    def wrong(self: standalone_agent.Robot, tick: dict) -> dict:
        cmd = decide(self, tick)
        cmd["t"] = cmd["t"] + 1e-9
        return cmd

    standalone_agent.Robot.decide = wrong  # type: ignore[method-assign]


if __name__ == "__main__":
    endpoint, run, me = sys.argv[1], sys.argv[2], int(sys.argv[3])
    mode = sys.argv[4] if len(sys.argv) > 4 else ""
    if mode == "--ready-without-hello":
        ready_without_hello(endpoint, run, me)
        sys.exit(0)
    if mode == "--wrong-t":
        _off_by_a_nanosecond()
        sys.exit(standalone_agent.main([endpoint, run, str(me)]))
    misbehave(endpoint, run, me, then_ready=mode == "--refused-then-ready")
    if mode in ("--only-wrong-version", "--refused-then-ready"):
        sys.exit(0)
    sys.exit(standalone_agent.main([endpoint, run, str(me)]))
