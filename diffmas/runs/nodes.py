"""The process body of each node kind, shared by the launcher and the single-node verbs.

Each function opens its own Zenoh session (after any fork), builds its node, and
serves until the launcher's Shutdown, SIGINT/SIGTERM or its deadline.  ``user`` is a
user's own Zenoh configuration (``--zenoh-config``, see :func:`diffmas.bus.zconfig.load_user_config`)
laid over ours: TLS, access control, authentication for runs across machines.
"""

from __future__ import annotations

import signal
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import zenoh

from diffmas.bus.keys import Keys
from diffmas.bus.messages import RunSpec
from diffmas.bus.runner import Stop, install_stop_handlers, serve, serve_group
from diffmas.bus.zconfig import zenoh_config
from diffmas.recorder.node import RecorderNode
from diffmas.runs.assembly import Assembly
from diffmas.runs.heap import keep_freed_memory

UserConfig = Mapping[str, Any] | None


def client_config(endpoint: str, user: UserConfig = None) -> zenoh.Config:
    # The endpoint was either chosen by us on loopback or given explicitly by the user.
    return zenoh_config("client", connect=[endpoint], allow_remote=True, user=user)


def router_main(endpoint: str, keys: Keys, deadline: float, user: UserConfig = None) -> int:
    install_stop_handlers()
    return serve(zenoh_config("router", listen=[endpoint], allow_remote=True, user=user), keys, "router", 0,
                 lambda bus: None, deadline_s=deadline)


def plant_main(a: Assembly, keys: Keys, endpoint: str, deadline: float, expect: set[str] | None = None,
               exit_when_finished: bool = False, user: UserConfig = None, spec: RunSpec | None = None) -> int:
    """``expect`` None: wait for the launcher's Start; else start once those nodes are ready.
    ``spec``: the resolved scenario the plant publishes for recorders."""
    install_stop_handlers()
    keep_freed_memory()  # the diagnostics' temporaries, tick after tick (diffmas.heap)
    agents_alive = [keys.alive("agent", i) for i in range(a.n_agents)]
    return serve(client_config(endpoint, user), keys, "plant", 0,
                 lambda bus: a.plant_node(bus, keys, expect, spec),
                 expect_alive=agents_alive, deadline_s=deadline, exit_when_finished=exit_when_finished)


def agent_main(a: Assembly, keys: Keys, endpoint: str, agents: Sequence[int], deadline: float,
               user: UserConfig = None) -> int:
    """The agents of the robots ``agents`` in this process, on one session (one robot each
    by default; several with ``--agents-per-process``, :func:`hosted_groups`)."""
    install_stop_handlers()
    # An agent publishes to the plant, and with the keyed transport to the other robots'
    # cell subscriptions; those are declared before each robot's tokens, which the plant
    # sees before tick 0, so the plant's subscriptions are all an agent must wait for.
    peers = [keys.alive("plant", 0)]
    return serve_group(client_config(endpoint, user), keys, "agent", list(agents),
                       lambda bus, agent: a.agent_node(bus, keys, int(agent)),
                       expect_alive=peers, deadline_s=deadline, exit_when_finished=True)


def hosted_groups(robots: Sequence[int], per_process: int) -> list[list[int]]:
    """``robots`` in the given order, cut into groups of ``per_process`` (the last may be
    shorter): the robots whose agents one process hosts.  ``per_process`` ≥ 1."""
    if per_process < 1:
        raise ValueError(f"agents per process: {per_process} (must be >= 1)")
    order = list(robots)
    return [order[k:k + per_process] for k in range(0, len(order), per_process)]


def host_name(group: list[int]) -> str:
    """A process's name from the robots it hosts: ``agent-3`` for robot 3 alone,
    ``agent-384+15`` for robot 384 and the 15 after it in fork order; short enough that
    ``dm-`` and the name fit the kernel's 15 bytes for robots below 1000."""
    return f"agent-{group[0]}" if len(group) == 1 else f"agent-{group[0]}+{len(group) - 1}"


def recorder_main(keys: Keys, endpoint: str, path: Path, metadata: dict[str, Any], deadline: float,
                  exit_when_finished: bool = False, finish_on: str = "done", user: UserConfig = None,
                  compression: str = "zstd") -> int:
    """The recorder; with ``exit_when_finished`` it exits once the recording is complete:
    ``finish_on="done"`` at the plant's Done (and every status sample it counts),
    ``"runinfo"`` at the launcher's RunInfo (``diffmas run``).  ``compression``: of
    the MCAP chunks (:data:`diffmas.recorder.writer.COMPRESSION`).

    The file is created before the session opens, with SIGINT/SIGTERM held back, so a
    stop at any moment — even while connecting — leaves a finalised MCAP file.
    """
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        install_stop_handlers()
        keep_freed_memory()  # a batch's megabytes, batch after batch (diffmas.heap)
        node = RecorderNode(None, keys, path, metadata, compression=compression,
                            finish_on=finish_on if exit_when_finished else "never")  # type: ignore[arg-type]
    except BaseException:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
        raise
    try:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)  # a stop held back is raised here
        return serve(client_config(endpoint, user), keys, "recorder", 0, node.attach, deadline_s=deadline,
                     exit_when_finished=exit_when_finished, on_exit=node.close)
    except Stop:  # landed before serve's own handling
        return 0
    finally:
        node.close()
