"""A warm, thread-free ``diffmas`` process that forks ``diffmas run`` commands on request.

A Dask worker is threaded, so it must not fork; starting a fresh ``diffmas run`` process
per run instead would pay the interpreter's start and the imports of numpy, scipy, zenoh
and matplotlib every time (seconds, many more on a loaded host). So each worker process
starts one of these servers -- a fresh process (``python -m diffmas.run_server
WORKER_PID``), with no threads and no Zenoh session of its own, like the local sweep's
parent -- which imports all that once and then forks one child per request; the child
runs the ``diffmas run`` command line (:func:`diffmas.cli.main.main.main`), the code path of
``diffmas run``, with its output in the request's log file.

Protocol: one JSON object per line. The client writes ``{"argv": [...], "log": PATH,
"cwd": PATH}``; the server answers ``{"pid": N}`` once the child is forked and
``{"status": S}`` when it has exited (its exit status; negative: killed by that signal).
The server starts with ``{"ready": true}`` once its imports are done. One run at a time.

The server ends when its stdin closes (the worker exited or died: it then interrupts its
run, SIGINT, and kills it after :data:`ORPHAN_GRACE_S`), or when the kernel tells it its
worker died (PR_SET_PDEATHSIG). Each child leads its own session (the worker signals
``pid`` or, to kill it, its group) and dies with the server likewise.
"""

from __future__ import annotations

import json
import os
import select
import signal
import sys
import time
from typing import Any, TextIO

from diffmas.exits import Exit

POLL_S = 0.05
"""How often the server looks for its child's exit and for its stdin closing (s)."""
ORPHAN_GRACE_S = 3.0
"""Once the worker is gone, how long a run gets to shut down in order before SIGKILL (s)."""


def _send(out: TextIO, msg: dict[str, Any]) -> None:
    out.write(json.dumps(msg) + "\n")
    out.flush()


def _child(req: dict[str, Any], server: int) -> Exit:
    """In the forked child: the request's ``diffmas`` command line, output to its log."""
    from diffmas.runs.procs import _die_with_parent

    os.setsid()
    _die_with_parent()
    if os.getppid() != server:
        return Exit.FAIL
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)  # never read the server's requests
    log = os.open(req["log"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(log, 1)
    os.dup2(log, 2)
    sys.stdout = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115 - the process's own stdout
    sys.stderr = open(2, "w", buffering=1, closefd=False)  # noqa: SIM115
    os.chdir(req["cwd"])
    from diffmas.cli.main import main

    return main(req["argv"])


def _run(req: dict[str, Any], stdin: TextIO, stdout: TextIO) -> bool:
    """Fork and wait for one request's child; False if stdin closed meanwhile (then stop)."""
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            code = int(_child(req, os.getppid()) or 0)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
        except BaseException:  # never return into the server's loop
            import traceback

            traceback.print_exc()
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
    _send(stdout, {"pid": pid})
    orphaned_at = None
    while True:
        done, raw = os.waitpid(pid, os.WNOHANG)
        if done:
            if orphaned_at is None:
                _send(stdout, {"status": os.waitstatus_to_exitcode(raw)})
            return orphaned_at is None
        if orphaned_at is None:
            ready, _, _ = select.select([stdin], [], [], POLL_S)
            if ready and not stdin.readline():  # the worker is gone: stop its run
                orphaned_at = time.monotonic()
                os.kill(pid, signal.SIGINT)
        else:
            time.sleep(POLL_S)
            if time.monotonic() - orphaned_at > ORPHAN_GRACE_S:
                os.killpg(pid, signal.SIGKILL)


def serve(parent: int) -> Exit:
    """The server's loop (see the module docstring); ``parent`` is the worker's pid."""
    from diffmas.runs.procs import _die_with_parent

    _die_with_parent()
    if os.getppid() != parent:  # the worker died before the kernel was asked
        return Exit.FAIL
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the worker interrupts runs, not the server
    # What a run imports, once: the local sweep's warm set (diffmas.sweep_local.run_local).
    from diffmas.report import plots  # noqa: F401

    plots.load_matplotlib()
    stdin, stdout = sys.stdin, sys.stdout
    _send(stdout, {"ready": True})
    while line := stdin.readline():  # readline, not iteration: no read-ahead past a request
        if not _run(json.loads(line), stdin, stdout):
            break
    return Exit.OK


if __name__ == "__main__":
    sys.exit(serve(int(sys.argv[1])))
