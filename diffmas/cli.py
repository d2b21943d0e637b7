"""The ``diffmas`` command line (DESIGN §7, a contract).

Exit status: 0 success, 2 bad input (the message names file, key and value), 1 failure.
"""

from __future__ import annotations

import os

# Before numpy loads: one BLAS thread per process (agent processes are forked from
# this one, and an idle OpenBLAS pool per process costs start-up CPU on 2 cores).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import signal
import sys
from typing import Sequence

from . import node_cmds, run_cmd

EXIT_OK, EXIT_FAIL, EXIT_BAD_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse would exit 2 too; keep its wording
        self.print_usage(sys.stderr)
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="diffmas", description="Distributed simulator of mobile actuators neutralising a diffusing pollutant.")
    sub = p.add_subparsers(dest="verb", required=True, parser_class=_Parser)
    run_cmd.add_arguments(sub.add_parser("run", help="run a scenario end to end"))
    __import__("diffmas.sweep_cmd").sweep_cmd.add_arguments(sub.add_parser("sweep", help="run a sweep of scenarios, write the comparison table and plots"))
    node_cmds.add_parsers(sub)
    __import__("diffmas.info_cmd").info_cmd.add_arguments(sub.add_parser("info", help="what a recording holds (topics, counts, rates, gaps, scenario)"))
    __import__("diffmas.replay_cmd").replay_cmd.add_arguments(sub.add_parser("replay", help="publish a recording back onto Zenoh"))
    __import__("diffmas.analyze_cmd").analyze_cmd.add_arguments(sub.add_parser("analyze", help="metrics.json and plots from a recording alone"))
    __import__("diffmas.recover_cmd").recover_cmd.add_arguments(sub.add_parser("recover", help="save what a truncated recording holds into a valid file"))
    __import__("diffmas.openloop_cmd").openloop_cmd.add_arguments(sub.add_parser("openloop", aliases=["replay-agents"], help="re-run the agents on a recording and diff their commands"))
    return p


_interrupted: list[int] = []


def _interrupt(signum: int, frame: object) -> None:
    _interrupted.append(signum)
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    # A SIGTERM to the launcher shuts its run down in order, as Ctrl-C does.
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGINT, _interrupt)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        print("diffmas: interrupted", file=sys.stderr)
        return 130
    except Exception:
        # An interrupt inside a C extension (e.g. while matplotlib loads) can surface as
        # another exception (ImportError: initialization failed): still an interrupt.
        if _interrupted:
            print(f"diffmas: interrupted ({signal.Signals(_interrupted[0]).name})", file=sys.stderr)
            return 130
        raise


if __name__ == "__main__":
    sys.exit(main())
