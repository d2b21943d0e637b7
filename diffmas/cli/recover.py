"""``diffmas recover BROKEN.mcap -o FIXED.mcap``: save what a truncated recording holds.

Reads up to the last complete record, writes a valid indexed file, and says how many
messages it saved.  Exit 0 when nothing was lost (the input was a finalised file), 3
when some was (the input was cut short), 2 on bad input.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from diffmas.cli.verbs import guard
from diffmas.exits import BadInput, Exit


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording", help="the (possibly truncated) MCAP file")
    p.add_argument("-o", "--output", required=True, help="where to write the recovered file")
    p.add_argument("--quiet", action="store_true", help="no report on stdout")
    p.set_defaults(func=main)


@guard
def main(args: argparse.Namespace) -> Exit:
    from diffmas.recorder.recover import recover

    src, dst = Path(args.recording), Path(args.output)
    if dst.exists() and src.exists() and dst.resolve() == src.resolve():
        raise BadInput(f"-o {dst}: the output must not be the input file")
    try:
        res = recover(src, dst)
    except OSError as exc:
        print(f"diffmas recover: {dst}: {exc.strerror or exc}", file=sys.stderr)
        return Exit.FAIL
    s = res.scan
    if not args.quiet:
        state = ("complete (nothing lost)" if not res.lost else
                 f"truncated: {s.size - s.whole_end} trailing bytes of an incomplete record dropped"
                 + (f"; reading stopped at: {s.error}" if s.error else ""))
        print(f"{src}: {s.size} bytes, {state}")
        print(f"saved {res.messages} messages on {res.channels} channels, {res.metadata} metadata records → {dst}")
    return Exit.LOST if res.lost else Exit.OK
