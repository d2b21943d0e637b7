"""Replay of a recording onto a bus: selection, prefix remap, pacing, pause/step.

The bus messages of a recording (not its derived views) are published in order of
simulated time (publish_time; arrival order within a time), ``rate`` × real time
(0: as fast as possible), optionally looped.  Pacing reads a clock and waits through
an injectable ``Controls`` object, so the verb adds a keyboard and tests drive it
without one.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from dataclasses import dataclass

from diffmas.bus.keys import ROOT
from diffmas.recorder.reader import Recording


@dataclass(frozen=True)
class Item:
    t: float
    """Simulated time (s)."""
    key: str
    payload: bytes


class SelectionError(ValueError):
    pass


def prefix_of(spec: str) -> str:
    """A run id ``R`` means the prefix ``diffmas/R``; anything with a '/' is a prefix."""
    spec = spec.strip().rstrip("/")
    return spec if "/" in spec else f"{ROOT}/{spec}"


def plan(rec: Recording, *, topics: str | None = None, exclude: str | None = None, start: float | None = None,
         end: float | None = None, remap: tuple[str, str] | None = None) -> list[Item]:
    """The messages to publish, in order, with their keys remapped."""
    try:
        inc = re.compile(topics) if topics else None
        exc = re.compile(exclude) if exclude else None
    except re.error as e:
        raise SelectionError(f"bad regular expression: {e}") from None
    old = new = None
    if remap is not None:
        old, new = prefix_of(remap[0]), prefix_of(remap[1])
        if not any(ch.topic.startswith(old + "/") for ch in rec.channels.values()):
            raise SelectionError(f"--remap {remap[0]}={remap[1]}: the recording has no topics under {old}/ "
                                 f"(its run prefix is {prefix_of(rec.run_id)})")
    chosen = {ch.topic for ch in rec.channels.values()
              if rec.is_bus(ch) and (inc is None or inc.search(ch.topic)) and not (exc and exc.search(ch.topic))}
    if not chosen:
        raise SelectionError("no recorded bus topic is selected by --topics/--exclude")
    items: list[Item] = []
    for ch, msg in rec.messages(chosen):
        t = msg.publish_time / 1e9
        if (start is not None and t < start) or (end is not None and t > end):
            continue
        key = ch.topic
        if old is not None and key.startswith(old + "/"):
            key = new + key[len(old):]  # type: ignore[operator]
        items.append(Item(t, key, msg.data))
    items.sort(key=lambda it: it.t)  # stable: arrival order within one simulated time
    return items


class Controls:
    """No keyboard: never paused.  ``wait(s)`` sleeps; subclasses read keys meanwhile."""

    paused = False
    quit = False
    steps = 0

    def wait(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


def play(items: list[Item], publish: Callable[[str, bytes], None], *, rate: float = 1.0, loops: int | None = 1,
         controls: Controls | None = None, progress: Callable[[int, float], None] | None = None,
         clock: Callable[[], float] = time.monotonic) -> int:
    """Publish ``items``; ``loops`` None repeats until quit.  Returns messages published."""
    ctl = controls or Controls()
    sent = 0
    loop = 0
    while items and (loops is None or loop < loops):
        loop += 1
        t0 = items[0].t
        base = clock()
        for i, it in enumerate(items):
            while True:
                if ctl.quit:
                    return sent
                if ctl.paused:
                    if ctl.steps > 0:
                        ctl.steps -= 1
                        break
                    held = clock()
                    ctl.wait(0.05)
                    base += clock() - held
                    continue
                if rate <= 0:
                    if i % 256 == 0:
                        ctl.wait(0.0)
                    break
                ahead = base + (it.t - t0) / rate - clock()
                if ahead <= 0:
                    break
                ctl.wait(min(ahead, 0.05))
            publish(it.key, it.payload)
            sent += 1
            if progress is not None:
                progress(sent, it.t)
    return sent
