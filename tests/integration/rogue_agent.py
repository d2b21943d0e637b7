"""An external agent that first misbehaves, then runs the standalone agent (for the tests).

    python tests/integration/rogue_agent.py ENDPOINT RUN ID [--only-wrong-version]

Before it behaves it sends, on its own keys: a Hello that is not JSON, a Hello naming
protocol version 99 (and prints the plant's refusal, ``REFUSED <reason>``), and a
command that does not decode.  With ``--only-wrong-version`` it stops there (exit 0).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "examples" / "agents"))
import standalone_agent  # noqa: E402


def misbehave(endpoint: str, run: str, me: int) -> None:
    prefix = f"diffmas/{run}"
    # Retry the router for up to 20 s (a loaded machine may take that long to accept).
    config = {"mode": "client", "connect": {"endpoints": [endpoint], "timeout_ms": 20000, "exit_on_failure": True,
                                            "retry": {"period_init_ms": 50, "period_max_ms": 1000}},
              "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
              # No shared-memory transport (the router has none): its handshake draws on a
              # machine-wide pool, and a client can hang in it until its connect timeout.
              "transport": {"shared_memory": {"enabled": False}}}
    session = zenoh.open(zenoh.Config.from_json5(json.dumps(config)))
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
    session.close()


if __name__ == "__main__":
    endpoint, run, me = sys.argv[1], sys.argv[2], int(sys.argv[3])
    misbehave(endpoint, run, me)
    if "--only-wrong-version" in sys.argv:
        sys.exit(0)
    sys.exit(standalone_agent.main([endpoint, run, str(me)]))
