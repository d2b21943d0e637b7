"""Bus messages in, Foxglove channels out: the view node's work, live or replayed.

Each batch of bus messages (as they arrived) is

1. stamped with simulated time exactly as the recorder stamps it (the timed
   attachment's time, else the payload's: :class:`diffmas.recorder.stamps.Stamper`), so a raw
   channel's log times here are a recording's publish times;
2. handed to the server raw, on the channel of its key;
3. fed to the recorder's own views (:class:`diffmas.recorder.foxglove.FoxgloveViews`: one
   definition of each view, the recording's and the live one), whose frames go out
   on the ``foxglove/*`` channels.

Only what is watched is done: with no client subscribed to anything a batch is only
counted (sequence numbers, the run's Done), and the views exist only while a client
watches one of them (made afresh, trails and all, when watching starts).

Latest frame only: the views whose every frame is the whole state (the field, the
robots' scene: :data:`diffmas.recorder.foxglove.HELD`) are held by the views undrawn and drawn
once at the end of a batch, as their latest state (the scene's trail taking in the
positions of the states it skipped); the series (P(t), sprays, ...) go out frame by
frame, and scene frames of one batch (e.g. obstacles) go out as one update, each entity
as its newest frame has it.  A batch is what arrived in one of the node's turns
(:data:`diffmas.view.node.POLL_S`), so these views are drawn at most once a turn and at most
once per ``frame_s`` wall seconds (:data:`diffmas.view.node.FRAME_S`; a state held past its
batch is drawn at a later turn, :meth:`ViewFeed.flush`), and only while watched.
States never drawn and frames never sent because a newer one was are counted per view
(:attr:`ViewFeed.dropped`); bus messages the node never received (its queue is lossy:
:mod:`diffmas.view.node`) are counted from the publishers' sequence numbers
(:attr:`ViewFeed.seqs`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Protocol

import msgspec
import numpy as np

from diffmas.bus import codec
from diffmas.bus.attachment import TIMED_FIELDS, parse_attachment
from diffmas.bus.keys import Keys
from diffmas.bus.messages import RunSpec
from diffmas.recorder.foxglove import HELD, TOPIC_FIELD, TOPIC_SCENE, VIEWS, FoxgloveViews
from diffmas.recorder.gaps import SeqTracker
from diffmas.recorder.stamps import Stamper, in_range, payload_window

_TIMED = TIMED_FIELDS.itemsize
_scene_decoder = msgspec.json.Decoder()
_encode = msgspec.json.Encoder().encode


class Sink(Protocol):
    """Where frames go (a :class:`diffmas.view.server.ViewServer`, or a test's list)."""

    def log(self, topic: str, payload: bytes, sim_ns: int) -> None: ...

    def tell_time(self, sim_ns: int) -> None: ...

    def watched(self) -> tuple[bool, bool]:
        """(whether a client is subscribed to any channel, to any view channel)."""
        ...


def merge_scenes(frames: Sequence[bytes]) -> bytes:
    """Several ``foxglove.SceneUpdate`` JSON payloads as one: every entity id once, as
    the last frame that has it draws it, in order of first appearance."""
    entities: dict[str, Any] = {}
    deletions: list[Any] = []
    for raw in frames:
        msg = _scene_decoder.decode(raw)
        deletions.extend(msg.get("deletions", []))
        for e in msg.get("entities", []):
            entities[e["id"]] = e
    return _encode({"deletions": deletions, "entities": list(entities.values())})


class ViewFeed:
    """One run's views and raw channels, fed batch by batch (pure: the sink does I/O)."""

    def __init__(self, keys: Keys, sink: Sink, scenario: dict[str, Any] | None = None, frame_s: float = 0.0) -> None:
        self.keys = keys
        self.frame_s = frame_s
        """Wall seconds at least between two frames of a whole-state view (0: one per batch)."""
        self._drawn_at: dict[str, float] = {}
        self.sink = sink
        self.scenario = scenario
        self.views: FoxgloveViews | None = None
        """The views, while a client watches one (made afresh when one starts watching)."""
        self.watch_starts = 0
        self._old_errors = 0
        self.stamper = Stamper()
        self.seqs = SeqTracker()
        self.received = 0
        self.built: dict[str, int] = dict.fromkeys(VIEWS, 0)
        """View topic → frames the views made."""
        self.merged: dict[str, int] = dict.fromkeys(VIEWS, 0)
        """View topic → frames not sent because a newer one of the same batch was."""
        self._old_replaced: dict[str, int] = {}
        self.done = False
        """The plant's Done has arrived: the run is over."""
        self.bad_scenario = 0

    def feed(self, keys: Sequence[str], payloads: Sequence[bytes], atts: Sequence[bytes | None] | None = None,
             times: np.ndarray | None = None, now: float = 0.0) -> None:
        """One batch in arrival order; ``atts`` the bus attachments (live) or ``times``
        the simulated times (s, shape (n,): a replay's publish times); ``now`` the wall
        time (s, monotonic) that paces the whole-state views (:attr:`frame_s`)."""
        if not keys:
            return
        self.received += len(keys)
        given = times
        if atts is not None:
            given = self._attachments(keys, atts)
        k = self.keys
        if k.scenario in keys and self.scenario is None:
            self._learn_scenario(payloads[list(keys).index(k.scenario)])
        if k.done in keys:
            self.done = True
        raw_on, views_on = self.sink.watched()
        views = self._watch(views_on)
        if not raw_on:
            return  # nobody is watching: nothing to stamp, draw or send
        stamps = self.stamper.stamp_batch(payload_window(payloads), payloads, given).tolist()
        frames: dict[str, list[tuple[bytes, int]]] = {}
        log = self.sink.log
        for key, payload, ns in zip(keys, payloads, stamps):
            log(key, payload, ns)
            if views is not None and views.wants(key):
                for topic, data, _, pub_ns in views.feed(key, payload, ns):
                    frames.setdefault(topic, []).append((data, pub_ns))
        if views is not None:
            self._draw_held(views, frames, now)
        self._send(frames)
        self.sink.tell_time(max(stamps))

    def flush(self, now: float) -> None:
        """A turn's end: the whole-state views still held (a batch drew them too soon
        after their last frame) drawn now if they are due."""
        views = self.views
        if views is not None and views.held() and self.sink.watched()[0]:
            frames: dict[str, list[tuple[bytes, int]]] = {}
            self._draw_held(views, frames, now)
            self._send(frames)

    def _draw_held(self, views: FoxgloveViews, frames: dict[str, list[tuple[bytes, int]]], now: float) -> None:
        """Each whole-state view as its latest state, if ``frame_s`` has passed since its last frame."""
        for topic in views.held():
            if self.frame_s > 0 and now - self._drawn_at.get(topic, -math.inf) < self.frame_s:
                continue
            self._drawn_at[topic] = now
            for _, data, _, pub_ns in views.draw(topic, 0):
                frames.setdefault(topic, []).append((data, pub_ns))

    def _watch(self, views_on: bool) -> FoxgloveViews | None:
        """The views while a client watches one: the recorder's, started afresh (trails
        and all) when watching starts, dropped when it stops, so a run nobody watches
        costs no drawing."""
        if views_on and self.views is None:
            self.views = FoxgloveViews(self.keys, self.scenario, hold=True)
            self.watch_starts += 1
        elif not views_on and self.views is not None:
            self._old_errors += self.views.errors
            self._old_replaced = self.replaced
            self.views = None
        return self.views

    def _attachments(self, keys: Sequence[str], atts: Sequence[bytes | None]) -> np.ndarray | None:
        """Check each publisher's sequence numbers; the timed attachments' times (NaN: none)."""
        given = None
        update = self.seqs.update
        for i, (key, att) in enumerate(zip(keys, atts)):
            update(key, parse_attachment(att))
            if att is not None and len(att) == _TIMED:
                if given is None:
                    given = np.full(len(keys), np.nan)
                given[i] = np.frombuffer(att, "<f8", 1, 16)[0]
        if given is not None:
            given[~in_range(given)] = np.nan
        return given

    def _learn_scenario(self, payload: bytes) -> None:
        try:
            self.scenario = codec.decode(RunSpec, payload).scenario
        except codec.MessageError:
            self.bad_scenario += 1
            return
        if self.views is not None:
            self.views.set_scenario(self.scenario)

    def _send(self, frames: dict[str, list[tuple[bytes, int]]]) -> None:
        log = self.sink.log
        for topic, got in frames.items():
            self.built[topic] += len(got)
            if topic == TOPIC_FIELD and len(got) > 1:
                self.merged[topic] += len(got) - 1
                got = got[-1:]
            elif topic == TOPIC_SCENE and len(got) > 1:
                self.merged[topic] += len(got) - 1
                got = [(merge_scenes([data for data, _ in got]), max(ns for _, ns in got))]
            for data, ns in got:
                log(topic, data, ns)

    @property
    def replaced(self) -> dict[str, int]:
        """Whole-state view topic → states never drawn: a newer one came in the same batch."""
        now = self.views.replaced if self.views is not None else {}
        return {t: self._old_replaced.get(t, 0) + now.get(t, 0) for t in HELD}

    @property
    def dropped(self) -> dict[str, int]:
        """View topic → frames not sent because a newer one (of the same batch) was."""
        rep = self.replaced
        return {t: n + rep.get(t, 0) for t, n in self.merged.items()}

    @property
    def view_errors(self) -> int:
        """Messages on the views' keys that did not decode (counted by the views)."""
        return self._old_errors + (self.views.errors if self.views is not None else 0)

    def summary(self) -> dict[str, Any]:
        """What the node received, built and skipped (for its closing line)."""
        return {"received": self.received, "lost": self.seqs.gaps, "joined_late": sum(
            1 for st in self.seqs.pubs.values() if st[0] > 0), "view_errors": self.view_errors,
            "built": sum(self.built.values()), "dropped": {t: n for t, n in self.dropped.items() if n}}
