"""A key's first message goes by the session, the rest by a declared publisher, and a
subscriber behind a router still gets them all, in order, with their attachments."""

from __future__ import annotations

import zenoh

from diffmas.bus.attachment import parse_attachment
from diffmas.bus.zconfig import loopback_endpoint, zenoh_config
from diffmas.bus.zenoh_bus import ZenohBus
from tests.helpers import wait_until


def _wait(cond, timeout: float = 10.0) -> bool:
    return wait_until(cond, timeout)


def test_first_message_by_the_session_then_a_publisher_in_order_through_a_router():
    endpoint = loopback_endpoint()
    router = zenoh.open(zenoh_config("router", listen=[endpoint]))
    sender = receiver = None
    try:
        receiver = ZenohBus(zenoh.open(zenoh_config("client", connect=[endpoint])))
        got: list[tuple[str, bytes, bytes | None]] = []
        inbox = receiver.subscribe_inbox("t/**", capacity=1024)
        sender = ZenohBus(zenoh.open(zenoh_config("client", connect=[endpoint])))
        sender.publish("t/once", b"hello")
        for i in range(300):
            sender.publish("t/many", str(i).encode(), t=0.5 * i if i % 2 else None)
        assert list(sender._pubs) == ["t/many"]  # no publisher (no interest) for the key sent once

        assert _wait(lambda: bool(got.extend((k, p, a) for k, p, a, _ in inbox.take(64))) or len(got) == 301)
        assert ("t/once", b"hello") in [(k, p) for k, p, _ in got]
        many = [(p, a) for k, p, a in got if k == "t/many"]
        assert [int(p) for p, _ in many] == list(range(300))
        assert [parse_attachment(a) for _, a in many] == [(sender.pub_id, i) for i in range(300)]
    finally:
        for bus in (sender, receiver):
            if bus is not None:
                bus.close()
        router.close()
