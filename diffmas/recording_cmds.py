"""Shared plumbing of the verbs that read a recording (info, replay, analyze, ...)."""

from __future__ import annotations

import argparse
import functools
import sys
from typing import Callable

from recorder.reader import BadRecording

EXIT_OK, EXIT_FAIL, EXIT_BAD_INPUT, EXIT_LOST = 0, 1, 2, 3


def guarded(fn: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """Bad input (BadRecording, or ValueError raised by validation) → message, exit 2."""

    @functools.wraps(fn)
    def wrapped(args: argparse.Namespace) -> int:
        try:
            return fn(args)
        except BadRecording as exc:
            print(f"diffmas {args.verb}: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        except BadArgs as exc:
            print(f"diffmas {args.verb}: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT

    return wrapped


class BadArgs(ValueError):
    pass
