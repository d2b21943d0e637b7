"""How a diffmas command ends: its exit statuses (a contract), the refusal of bad input,
and whether the program has been interrupted.

Defined here, beneath every room, so that the run, the sweeps and the verbs share one
enum; nothing here imports anything of the project.
"""

from __future__ import annotations

import enum
import sys


class Exit(enum.IntEnum):
    """Exit statuses of every verb."""

    OK = 0
    FAIL = 1
    """The verb ran and failed (a run that did not complete, a difference found, ...)."""
    BAD_INPUT = 2
    """Refused before anything started; the message names file, key and value."""
    LOST = 3
    """``recover`` only: the input was cut short, what it held was saved."""
    INTERRUPTED = 130
    """Ctrl-C or SIGTERM: shut down in order."""
    OUTPUT_CLOSED = 141
    """Standard output's reader went away (``diffmas info --json RUN | head``): the status a
    shell shows for a process that SIGPIPE ended, without a traceback."""


class BadInput(Exception):
    """Input a verb refuses; the message names the file or option, the key and the value."""


INTERRUPTS: list[int] = []
"""The signals (SIGINT, SIGTERM) the program has received, in order, appended by its handler.

The handler raises KeyboardInterrupt where the main thread happens to be; when that is a
finaliser (``__del__``, e.g. a Dask future's), Python prints "Exception ignored" and the
interrupt is lost.  A loop that must stop on Ctrl-C also checks :func:`interrupted`."""


def interrupted() -> bool:
    """Whether the program has received an interrupt (see :data:`INTERRUPTS`)."""
    return bool(INTERRUPTS)


def is_bad_input(exc: BaseException) -> bool:
    """Whether ``exc`` is bad input: BadInput, a configuration error, an unreadable recording.

    The two library error types are looked up in ``sys.modules`` rather than imported:
    an exception of a module that was never imported cannot have been raised, and
    importing the recording reader would load mcap into every verb.
    """
    if isinstance(exc, BadInput):
        return True
    for module, name in (("diffmas.scenario.config.errors", "ConfigError"), ("diffmas.recorder.reader", "BadRecording")):
        cls = getattr(sys.modules.get(module), name, None)
        if cls is not None and isinstance(exc, cls):
            return True
    return False
