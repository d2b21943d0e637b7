"""A run split over four "hosts": Linux network namespaces joined only by veth pairs.

The router runs in one namespace, the plant (and the recorder) in another, the agents
split over two more; every node reaches the router only at its veth address on a
private /24 that exists inside these namespaces alone (harness/netns.py).  The run's
metrics equal the single-host run of the same scenario over loopback.  Namespaces and
processes are removed by the fixtures' finalizers even when the test fails.
"""

from __future__ import annotations

import json
import socket
import struct
import time
from pathlib import Path

import pytest

from harness import netns
from harness.nodeprocs import NodeProcs, start_split_run
from tests.helpers import ROOT, read_metrics, run_cli

pytestmark = pytest.mark.integration

ROLES = ("router", "plant", "agents-0", "agents-1")
# A lossy 3×3 run: the channel's decisions travel with the messages, so the split must
# not change a single delivered beacon.  Beacons either ride in the plant's state
# messages ("plant") or go robot to robot ("keyed"): then agents in one namespace hear
# those in the other across the veths.
SCENARIO = str(ROOT / "scenarios" / "comm" / "lossy-4x4.toml")
SETS = ("--set", "agents.grid=3", "--set", "duration=3.0")
AGENT_GROUPS = (range(0, 5), range(5, 9))
DEADLINE_S = 90
# What only differs between a launcher's and a lone plant's metrics.json, or between runs.
NOT_COMPARED = {"wall_s", "agent_processes"}


@pytest.fixture
def lan():
    with netns.lan_for_test(ROLES) as lan:
        yield lan


@pytest.fixture
def nodes(lan, tmp_path):
    """Started after (so ended before) the namespaces: processes first, then the network."""
    procs = NodeProcs(tmp_path / "nodes.log")
    try:
        yield procs
    finally:
        procs.stop_all()


def _tcp_peers(pid: int, port: int) -> set[str]:
    """Remote IPv4 addresses of the established TCP connections to local ``port`` in the
    network namespace of process ``pid`` (``/proc/PID/net/tcp`` is that namespace's table)."""
    peers = set()
    try:
        lines = Path(f"/proc/{pid}/net/tcp").read_text().splitlines()[1:]
    except OSError:
        return peers
    for line in lines:
        local, remote, state = line.split()[1:4]
        if state == "01" and int(local.split(":")[1], 16) == port:  # 01 = ESTABLISHED
            peers.add(socket.inet_ntoa(struct.pack("<I", int(remote.split(":")[0], 16))))
    return peers


@pytest.mark.parametrize("beacons", ["plant", "keyed"])
def test_nodes_in_four_namespaces_equal_the_single_host_run(lan, nodes, tmp_path, beacons):
    port = 7447
    mcap = tmp_path / "run.mcap"
    sets = (*SETS, "--set", f'comm.beacons="{beacons}"')
    run = start_split_run(nodes, SCENARIO, sets, endpoint=lan.endpoint("router", port), run_id="netns",
                          out=tmp_path / "hosts", agent_groups=AGENT_GROUPS, recorder=mcap, where=lan.where,
                          deadline_s=DEADLINE_S)

    # While the run goes on, the router's connections come from the other namespaces'
    # veth addresses (agents connect before the plant starts tick 0, so this is seen early).
    want = {lan.addresses[r] for r in ROLES[1:]}
    seen: set[str] = set()
    end = time.monotonic() + DEADLINE_S
    while not want <= seen and run.plant.poll() is None and time.monotonic() < end:
        seen |= _tcp_peers(run.router.pid, port)
        time.sleep(0.02)
    assert run.statuses(timeout_s=DEADLINE_S) == [0, 0, 0, 0], nodes.log()
    assert want <= seen, f"router's peers {seen}, expected {want}"
    assert not seen - want, f"router reached from outside the namespaces: {seen - want}"

    ref = run_cli("run", SCENARIO, *sets, "--out", str(tmp_path / "single"), "--quiet", "--no-plots")
    assert ref.returncode == 0, ref.stderr
    got, single = read_metrics(tmp_path / "hosts"), read_metrics(tmp_path / "single")
    assert got["dropped_agents"] == {}, nodes.log()
    assert got["comm"]["dropped"] > 0  # the loss model was active
    assert got["resolved_scenario"]["comm"]["beacons"] == beacons
    assert set(got) == set(single)
    if beacons == "keyed":
        # What Zenoh delivered (used or not) depends on when cell subscriptions were
        # renewed, i.e. on timing; what the robots acted on is compared below.
        for m in (got, single):
            keyed = m["comm"].pop("keyed")
            assert keyed["missing"] == 0 and keyed["received_total"] >= m["comm"]["heard_total"]
    for key in sorted(set(got) - NOT_COMPARED):
        assert got[key] == single[key], f"metrics.json {key!r} differs between four hosts and one"

    # The recording made across namespaces holds the whole run with no sequence gap.
    info = run_cli("info", str(mcap), "--json", timeout=60)
    assert info.returncode == 0, info.stderr
    rec = json.loads(info.stdout)
    assert rec["recorder"]["gaps"] == 0, rec["recorder"]
    assert rec["sim_end_s"] >= 2.9
