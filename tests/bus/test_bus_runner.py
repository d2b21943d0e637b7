"""The node runner (diffmas.bus.runner.serve_group) over a real, isolated Zenoh session,
and the node contract it serves (diffmas.bus.node.Node)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import pytest

from diffmas.agents.node import AgentNode
from diffmas.bus import codec
from diffmas.bus.keys import Keys
from diffmas.bus.messages import Shutdown
from diffmas.bus.node import IDLE_WAKE, Node
from diffmas.bus.runner import serve, serve_group
from diffmas.bus.zconfig import zenoh_config
from diffmas.bus.zenoh_bus import ZenohBus
from diffmas.plant.node import PlantNode
from diffmas.recorder.node import RecorderNode
from diffmas.view.node import ViewNode
from tests.helpers import wait_until

KEYS = Keys("runner")


class Fake(Node):
    """A node whose capabilities the test sets; it notes what the runner did to it."""

    welcomed: bool = True
    refused: str | None = None
    finished: bool = False
    poll_interval: float = 0.02

    def __init__(self, bus: ZenohBus, ident: int | str) -> None:
        self.bus, self.ident = bus, ident
        self.announced = 0
        self.polls: list[float] = []
        self.rejected: list[str] = []
        self.on_poll: Callable[[Fake], None] = lambda node: None

    def announce(self) -> None:
        self.announced += 1

    def poll(self, now: float) -> None:
        self.polls.append(now)
        self.on_poll(self)

    def reject(self, key: str) -> None:
        self.rejected.append(key)


class Group:
    """serve_group on a thread, over a peer session that neither listens nor connects."""

    def __init__(self, idents: list[int | str], build: Callable[[ZenohBus, int | str], Node | None] | None = None,
                 **kw: Any) -> None:
        self.nodes: dict[int | str, Fake] = {}
        self.bus: ZenohBus | None = None
        self.ready: list[str] = []
        self.exits = 0
        self.status: int | None = None
        self._build = build

        def make(bus: ZenohBus, ident: int | str) -> Node | None:
            if self.bus is None:
                self.bus = bus
                bus.watch_tokens(KEYS.all_ready, lambda key, up: self.ready.append(key) if up else None)
            if self._build is not None:
                return self._build(bus, ident)
            node = self.nodes[ident] = Fake(bus, ident)
            return node

        def on_exit() -> None:
            self.exits += 1

        def body() -> None:
            self.status = serve_group(zenoh_config("peer"), KEYS, "agent", idents, make, on_exit=on_exit, **kw)

        self.thread = threading.Thread(target=body, daemon=True)
        self.thread.start()

    def join(self, timeout: float = 20.0) -> int | None:
        self.thread.join(timeout)
        assert not self.thread.is_alive(), "serve_group did not end"
        return self.status

    def ready_ids(self) -> list[str]:
        return [key.split("/")[-2] for key in self.ready]


def test_the_node_defaults_are_a_node_without_timers_or_handshake():
    class Plain(Node):
        pass

    node = Plain()
    assert (node.finished, node.welcomed, node.refused, node.poll_interval) == (False, True, None, IDLE_WAKE)
    node.announce()
    node.poll(0.0)
    node.reject("k")
    node_with_attributes = Fake.__new__(Fake)
    node_with_attributes.finished = True  # a plain attribute hides the property
    assert node_with_attributes.finished


@pytest.mark.parametrize("cls", [PlantNode, AgentNode, RecorderNode, ViewNode])
def test_every_node_class_is_a_node(cls: type):
    assert issubclass(cls, Node)


def test_each_ready_token_waits_for_its_node_welcome_and_finished_nodes_end_the_group():
    def step(node: Fake) -> None:
        if node.ident == 1 and len(node.polls) == 5:
            node.welcomed = True  # the plant's Welcome, say
        node.finished = len(g.ready) == 2

    def build(bus: ZenohBus, ident: int | str) -> Node:
        node = g.nodes[ident] = Fake(bus, ident)
        node.welcomed = ident != 1
        node.on_poll = step
        return node

    g = Group([0, 1], build=build, expect_alive=[KEYS.alive("agent", 0)], exit_when_finished=True)
    assert g.join() == 0
    assert g.ready_ids() == ["0", "1"]  # node 1's token only once it was welcomed
    assert [n.announced for n in g.nodes.values()] == [1, 1]  # once, when the peer's alive token came
    assert len(g.nodes[1].polls) >= 5 and g.exits == 1


def test_a_node_refused_by_its_peer_ends_the_process_with_status_1(capfd: pytest.CaptureFixture[str]):
    g = Group([3, 4])
    assert wait_until(lambda: len(g.nodes) == 2, 10)
    g.nodes[4].refused = "speaks another protocol"
    assert g.join() == 1
    assert "diffmas agent 4: not taking part: speaks another protocol" in capfd.readouterr().err


def test_only_the_launchers_shutdown_ends_it_and_every_node_counts_anything_else():
    g = Group([0, 1, 2], build=lambda bus, ident: None if ident == 2 else Fake(bus, ident))
    assert wait_until(lambda: g.bus is not None and len(g.ready) == 3, 10)
    assert g.bus is not None
    g.bus.publish(KEYS.shutdown, b"not a shutdown")
    time.sleep(0.3)
    assert g.thread.is_alive()
    g.bus.publish(KEYS.shutdown, codec.encode(Shutdown()))
    assert g.join() == 0 and g.exits == 1


def test_junk_on_the_shutdown_key_is_each_nodes_reject():
    g = Group([0, 1])
    assert wait_until(lambda: g.bus is not None and len(g.ready) == 2, 10)
    assert g.bus is not None
    g.bus.publish(KEYS.shutdown, b"{]")
    assert wait_until(lambda: all(n.rejected for n in g.nodes.values()), 10)
    assert [n.rejected for n in g.nodes.values()] == [[KEYS.shutdown]] * 2
    g.bus.publish(KEYS.shutdown, codec.encode(Shutdown()))
    assert g.join() == 0


def test_the_deadline_ends_it_with_status_1(capfd: pytest.CaptureFixture[str]):
    g = Group([7, 8, 9], deadline_s=0.3)
    assert g.join() == 1 and g.exits == 1
    assert "diffmas agent 7+2: deadline of 0 s passed; exiting" in capfd.readouterr().err


def test_a_failing_handler_ends_it_with_status_1(capfd: pytest.CaptureFixture[str]):
    def build(bus: ZenohBus, ident: int | str) -> Node:
        def boom(key: str, payload: bytes) -> None:
            raise RuntimeError("bug in a node")

        bus.subscribe(KEYS.start, boom)
        return Fake(bus, ident)

    g = Group([0], build=build)
    assert wait_until(lambda: g.bus is not None and len(g.ready) == 1, 10)
    assert g.bus is not None
    g.bus.publish(KEYS.start, b"{}")
    assert g.join() == 1
    err = capfd.readouterr().err
    assert "diffmas agent 0: " in err and "bug in a node" in err


def test_serve_runs_one_node_as_a_group_of_one():
    done = threading.Event()
    got: list[int] = []

    class Once(Fake):
        def poll(self, now: float) -> None:
            self.finished = True

    def body() -> None:
        got.append(serve(zenoh_config("peer"), KEYS, "plant", 0, lambda bus: Once(bus, 0), exit_when_finished=True))
        done.set()

    threading.Thread(target=body, daemon=True).start()
    assert done.wait(20) and got == [0]
