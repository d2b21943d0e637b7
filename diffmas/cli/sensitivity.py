"""``diffmas sensitivity``: how much each modelling decision moves the grouping table.

The study itself is :mod:`diffmas.sweeps.sensitivity`: for every alternative to one of the
model's decisions it re-runs the sweep's rows in-process and prints the table's deviation
from the paper's Table III (docs/reproduction.md).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from diffmas.cli.verbs import guard
from diffmas.exits import BadInput, Exit

DEFAULT_SWEEP = "scenarios/paper/grouping.toml"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sweep", default=DEFAULT_SWEEP, metavar="SWEEP.toml",
                   help=f"the sweep whose rows are re-run (default {DEFAULT_SWEEP})")
    p.add_argument("--jobs", type=int, default=2, help="in-process runs at once (default 2)")
    p.add_argument("--only", nargs="*", default=None, metavar="NAME",
                   help="alternatives to run (default all; an unknown name is refused with the list)")
    p.add_argument("--json", default=None, metavar="FILE", help="also write the full result (every cell) to this file")
    p.set_defaults(func=main)


@guard
def main(args: argparse.Namespace) -> Exit:
    from diffmas.sweeps.sensitivity import ALTERNATIVES, markdown, sensitivity

    alts = list(ALTERNATIVES)
    if args.only:
        unknown = sorted(set(args.only) - {a.name for a in alts})
        if unknown:
            raise BadInput(f"--only: unknown alternative(s) {', '.join(unknown)} (known: "
                           f"{', '.join(a.name for a in alts)})")
        alts = [a for a in alts if a.name in args.only]
    if args.jobs < 1:
        raise BadInput(f"--jobs {args.jobs}: must be >= 1")
    res = sensitivity(args.sweep, alts, args.jobs, progress=lambda m: print(m, file=sys.stderr, flush=True))
    print(markdown(res), end="")
    if args.json:
        for r in res.values():
            for row in r["rows"].values():
                row.pop("absolute", None)
        Path(args.json).write_text(json.dumps(res, indent=1))
    return Exit.OK
