"""ZenohBus over a real (isolated, non-listening) Zenoh session."""

from __future__ import annotations

import struct
import threading

import zenoh

from diffmas.bus.attachment import parse_attachment
from diffmas.bus.zconfig import zenoh_config
from diffmas.bus.zenoh_bus import ZenohBus
from tests.helpers import wait_until


def _bus() -> ZenohBus:
    # A peer that neither listens nor connects: local delivery only, nothing on the network.
    return ZenohBus(zenoh.open(zenoh_config("peer")))


def _wait(cond, timeout: float = 5.0) -> bool:
    return wait_until(cond, timeout)


def test_local_delivery_in_order_and_inline():
    bus = _bus()
    try:
        got: list[tuple[str, bytes]] = []
        bus.subscribe("t/**", lambda k, p: got.append((k, p)))
        for i in range(50):
            bus.publish(f"t/{i % 3}", str(i).encode())
        assert _wait(lambda: len(got) == 50)
        assert [int(p) for _, p in got] == list(range(50))
        assert bus.error is None
    finally:
        bus.close()


def test_a_failing_handler_is_reported_not_swallowed():
    bus = _bus()
    try:
        def boom(key: str, payload: bytes) -> None:
            raise RuntimeError("bug in a node")

        bus.subscribe("t/x", boom)
        bus.publish("t/x", b"1")
        assert _wait(lambda: bus.error is not None)
        assert "bug in a node" in (bus.error or "") and "t/x" in (bus.error or "")
    finally:
        bus.close()


def test_a_timed_message_carries_its_time_in_the_attachment():
    bus = _bus()
    try:
        inbox = bus.subscribe_inbox("t/**", capacity=16)
        bus.publish("t/a", b'{"t":2.5}', 2.5)
        bus.publish("t/a", b"{}")
        got: list = []
        assert _wait(lambda: bool(got.extend(inbox.take(4))) or len(got) == 2)
        (_, _, timed, _), (_, _, plain, _) = got
        assert len(timed) == 24 and struct.unpack("<QQd", timed) == (bus.pub_id, 0, 2.5)
        assert parse_attachment(timed) == (bus.pub_id, 0)
        assert len(plain) == 16 and parse_attachment(plain) == (bus.pub_id, 1)
    finally:
        bus.close()


def test_inbox_holds_samples_in_order_with_their_attachments():
    bus = _bus()
    try:
        inbox = bus.subscribe_inbox("t/**", capacity=16)
        # More than the FIFO holds: the publishing thread waits for the taker (back-pressure).
        pub = threading.Thread(target=lambda: [bus.publish(f"t/{i % 2}", str(i).encode()) for i in range(40)])
        pub.start()
        got: list = []
        assert _wait(lambda: bool(got.extend(inbox.take(7))) or len(got) == 40)
        pub.join(5)
        assert [int(p) for _, p, _, _ in got] == list(range(40))
        assert [k for k, _, _, _ in got[:2]] == ["t/0", "t/1"]
        seqs = [parse_attachment(a) for _, _, a, _ in got]
        assert {pid for pid, _ in seqs} == {bus.pub_id} and [s for _, s in seqs[::2]] == list(range(20))
        assert all(isinstance(t, int) and t > 0 for _, _, _, t in got) and inbox.take(5) == []
    finally:
        bus.close()


class _Hosted:
    """A node's handler that records what reaches it (two share one bus, as hosted agents do)."""

    def __init__(self) -> None:
        self.got: list[bytes] = []

    def on(self, key: str, payload: bytes) -> None:
        self.got.append(payload)


def test_unsubscribing_a_handler_leaves_the_others_on_the_same_key():
    # Hosted agents share their process's bus; one leaving a spatial cell must not
    # take the cell from another agent still in it.
    bus = _bus()
    try:
        a, b = _Hosted(), _Hosted()
        bus.subscribe("cell/1/*", a.on)
        bus.subscribe("cell/1/*", b.on)
        bus.publish("cell/1/x", b"1")
        assert _wait(lambda: len(a.got) == len(b.got) == 1)
        bus.unsubscribe("cell/1/*", a.on)  # a bound method given again
        bus.publish("cell/1/x", b"2")
        assert _wait(lambda: b.got == [b"1", b"2"])
        assert a.got == [b"1"]
        bus.unsubscribe("cell/1/*", b.on)
        bus.publish("cell/1/x", b"3")
        bus.subscribe("cell/1/*", a.on)
        bus.publish("cell/1/x", b"4")
        assert _wait(lambda: a.got == [b"1", b"4"]) and b.got == [b"1", b"2"]
    finally:
        bus.close()
