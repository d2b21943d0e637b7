"""``diffmas view``: watch a run somebody else launched, live, in Foxglove.

    diffmas view --connect tcp/HOST:7447 --run-id R --foxglove [HOST:]PORT [--linger S]

Joins the router of a run (one launched by ``diffmas run --listen``, or one split over
hosts with the single-node verbs), subscribes to its prefix like a recorder and serves
it on a Foxglove WebSocket server (:mod:`diffmas.view.node`).  It ends at the plant's Done plus
``--linger`` s, at the launcher's Shutdown, on Ctrl-C, or at ``--deadline``.  The run
never waits for it; it can join and leave at any time.
"""

from __future__ import annotations

import argparse

from diffmas.cli.nodes import _client
from diffmas.cli.verbs import as_exit, check_bus_arguments, guard
from diffmas.exits import BadInput, Exit


def add_arguments(p: argparse.ArgumentParser) -> None:
    _client(p)  # --connect, --run-id, --zenoh-config, --deadline: as the node verbs
    p.add_argument("--foxglove", required=True, metavar="[HOST:]PORT",
                   help="serve on ws://HOST:PORT (host default 127.0.0.1)")
    p.add_argument("--linger", type=float, default=0.0, metavar="S",
                   help="keep serving S s after the run ends (default 0)")
    p.set_defaults(func=main)


@guard
def main(args: argparse.Namespace) -> Exit:
    bus = check_bus_arguments(args)
    from diffmas.view.address import AddressError, served_address

    try:
        addr = served_address(args.foxglove, args.linger, "--linger")
    except AddressError as exc:
        raise BadInput(str(exc)) from None
    from diffmas.view.node import view_main

    return as_exit(view_main(bus.keys, bus.router, addr, args.deadline, linger=args.linger, until_done=True,
                             user=bus.user))
