"""The single-node verbs (router, plant, agent, recorder) as separate commands, as on several hosts.

Over plain TCP; over TLS with the certificates given in the users' own Zenoh
configuration files (``--zenoh-config``, the examples of docs/zenoh/ with a CA and a
server certificate made by the test); and under the router access-control example.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import pytest
from mcap.reader import make_reader

from diffmas.bus.zconfig import free_port
from diffmas.scenario.root import load_scenario, scenario_to_dict
from harness import tlscerts
from harness.nodeprocs import NodeProcs, start_split_run
from tests.helpers import PAPER, comparable, read_metrics, run_cli
from tests.recording_checks import check_sim_times

pytestmark = pytest.mark.integration


@dataclass
class Link:
    """How the nodes reach the router: its endpoint and each side's extra flags."""

    endpoint: str
    router_args: list[str] = field(default_factory=list)
    client_args: list[str] = field(default_factory=list)


@pytest.fixture(params=["tcp", "tls", "acl"])
def link(request, tmp_path) -> Link:
    """tcp: plain; tls: the shipped TLS examples with a CA and server certificate made
    here; acl: the router under the shipped access-control example (default deny)."""
    port = free_port()
    if request.param == "tcp":
        return Link(f"tcp/127.0.0.1:{port}")
    if request.param == "acl":
        return Link(f"tcp/127.0.0.1:{port}", ["--zenoh-config", str(tlscerts.EXAMPLES / "router-acl.json5")])
    reason = tlscerts.unavailable()
    if reason is not None:
        pytest.skip(reason)
    pki = tlscerts.make_pki(tmp_path / "pki")
    router_cfg, client_cfg = tlscerts.zenoh_tls_configs(pki, tmp_path)
    return Link(f"tls/127.0.0.1:{port}", ["--zenoh-config", str(router_cfg)], ["--zenoh-config", str(client_cfg)])


@pytest.fixture(scope="module")
def inprocess_ref(tmp_path_factory):
    """`diffmas run --inprocess` of the scenario, once for every link: what the split run must equal."""
    out = tmp_path_factory.mktemp("ref") / "ref"
    ref = run_cli("run", str(PAPER / "grouping-2x2-mobile.toml"), "--out", str(out), "--quiet", "--no-plots",
                  "--inprocess")
    assert ref.returncode == 0, ref.stderr
    return out


def test_separate_node_commands_equal_the_launcher(tmp_path, link, inprocess_ref):
    scenario = str(PAPER / "grouping-2x2-mobile.toml")
    ep = link.endpoint
    nodes = NodeProcs(tmp_path / "nodes.log")
    try:
        run = start_split_run(nodes, scenario, (), endpoint=ep, run_id="verbs", out=tmp_path / "plant",
                              agent_groups=((0, 1), (2, 3)), recorder=tmp_path / "run.mcap",
                              router_args=link.router_args, client_args=link.client_args, deadline_s=60)
        assert run.statuses(timeout_s=60) == [0, 0, 0, 0], nodes.log()
        if ep.startswith("tls/"):
            # A client that does not trust the router's CA is refused (it fails, bounded
            # by the connect timeout its own file sets): the TLS settings are in force.
            untrusting = tmp_path / "untrusting.json5"
            untrusting.write_text(json.dumps({"connect": {"timeout_ms": 1500}}))
            stranger = nodes.start("recorder", "--connect", ep, "--run-id", "verbs", "--deadline", "30",
                                   "--zenoh-config", str(untrusting), "-o", str(tmp_path / "stranger.mcap"))
            assert stranger.wait(timeout=40) == 1, nodes.log()
    finally:
        nodes.stop_all()
    assert run.router.returncode is not None
    got = read_metrics(tmp_path / "plant")
    assert got["dropped_agents"] == {}, (tmp_path / "nodes.log").read_text()
    assert got["wall_s"]["sim"] > 0 and got["wall_s"]["startup"] >= 0
    # Everything equals the in-process run but wall times and the count of agent processes.
    want = read_metrics(inprocess_ref)
    assert got["agent_processes"] == 0 and want["agent_processes"] == 1  # the plant verb cannot know
    assert comparable(got, "agent_processes") == comparable(want, "agent_processes")
    # Every node's report of what it refused made it into the plant's metrics.json.
    assert set(got["rejected"]) == {"plant/0", "launcher/0", *(f"agent/{i}" for i in range(4))}
    assert got["rejected_messages"] == 0
    assert (tmp_path / "run.mcap").stat().st_size > 0
    # The recorder was started alone (no scenario): the plant told it the resolved scenario.
    mcap = tmp_path / "run.mcap"
    info = run_cli("info", str(mcap), "--json", timeout=60)
    assert info.returncode == 0, info.stderr
    info = json.loads(info.stdout)
    assert info["scenario"] == "grouping-2x2-mobile" and info["seed"] == 1 and info["recorder"]["gaps"] == 0
    assert info["resolved_scenario"] == json.loads(json.dumps(scenario_to_dict(load_scenario(scenario))))
    analyzed = run_cli("analyze", str(mcap), "--out", str(tmp_path / "again"), "--no-plots", "--quiet", timeout=60)
    assert analyzed.returncode == 0, analyzed.stderr
    again = read_metrics(tmp_path / "again")
    for m in (again, got):
        m.pop("wall_s")
    assert again == got
    check_sim_times(mcap)


@pytest.mark.parametrize("per_process", [2, 4])
def test_one_agent_command_hosting_its_robots_equals_the_launcher(tmp_path, inprocess_ref, per_process):
    """``diffmas agent --id 0 .. --id 3 --agents-per-process K``: two processes of two
    robots, or the four robots in the command's own process, on one session each."""
    scenario = str(PAPER / "grouping-2x2-mobile.toml")
    nodes = NodeProcs(tmp_path / "nodes.log")
    try:
        run = start_split_run(nodes, scenario, (), endpoint=f"tcp/127.0.0.1:{free_port()}", run_id="hosted",
                              out=tmp_path / "plant", agent_groups=((0, 1, 2, 3),),
                              agent_args=("--agents-per-process", str(per_process)), deadline_s=60)
        assert run.statuses(timeout_s=60) == [0, 0], nodes.log()
    finally:
        nodes.stop_all()
    got, want = read_metrics(tmp_path / "plant"), read_metrics(inprocess_ref)
    assert got["dropped_agents"] == {} and got["rejected_messages"] == 0
    assert comparable(got, "agent_processes") == comparable(want, "agent_processes")


def test_node_verbs_reject_bad_input():
    assert run_cli("agent", str(PAPER / "grouping-2x2-mobile.toml"), "--id", "9", timeout=30).returncode == 2
    for bad in (["--id", "1", "--id", "1"], ["--id", "1", "--agents-per-process", "0"]):
        proc = run_cli("agent", str(PAPER / "grouping-2x2-mobile.toml"), *bad, timeout=30)
        assert proc.returncode == 2 and bad[-2] in proc.stderr, proc.stderr
    assert run_cli("router", "--listen", "nonsense", timeout=30).returncode == 2
    assert run_cli("plant", str(PAPER / "grouping-2x2-mobile.toml"), "--run-id", "bad/id", timeout=30).returncode == 2


@pytest.mark.parametrize("verb", ["router", "plant", "agent", "recorder"])
def test_a_bad_zenoh_config_file_exits_2_naming_it(tmp_path, verb):
    scenario = str(PAPER / "grouping-2x2-mobile.toml")
    args = {"router": [], "plant": [scenario], "agent": [scenario, "--id", "0"],
            "recorder": ["-o", str(tmp_path / "never.mcap")]}[verb]
    bad = tmp_path / "site.json5"
    bad.write_text('{ transport: { link: { tls: { root_ca_certificate: "/nonexistent/ca.pem" } } } }')
    for path, words in ((bad, ["root_ca_certificate", "/nonexistent/ca.pem"]),
                        (tmp_path / "missing.json5", ["cannot read"])):
        r = run_cli(verb, *args, "--zenoh-config", str(path), "--deadline", "20", timeout=30)
        assert r.returncode == 2, r.stderr
        assert f"--zenoh-config {path}: " in r.stderr
        for w in words:
            assert w in r.stderr
    assert not (tmp_path / "never.mcap").exists()


def test_a_lone_recorder_records_a_run_it_did_not_launch(tmp_path):
    """`diffmas recorder` started on its own (as on another host) beside a `diffmas run --listen`:
    its file holds the run's resolved scenario, and info and analyze work on it."""
    scenario = str(PAPER / "grouping-2x2-mobile.toml")
    ep = f"tcp/127.0.0.1:{free_port()}"
    lone = tmp_path / "lone.mcap"
    nodes = NodeProcs(tmp_path / "lone.log")
    # Started first: a client retries until the run's router listens.
    rec = nodes.start("recorder", "--connect", ep, "--run-id", "theirs", "-o", str(lone), "--deadline", "90",
                      "--compression", "lz4")
    try:
        run = run_cli("run", scenario, "--listen", ep, "--run-id", "theirs", "--out", str(tmp_path / "run"),
                      "--quiet", "--no-plots", "--set", "agents.kp=3.5", timeout=120)
        assert run.returncode == 0, run.stderr
        assert rec.wait(timeout=30) == 0, nodes.log()
    finally:
        nodes.stop_all()
    run_metrics = read_metrics(tmp_path / "run")
    with open(lone, "rb") as f:
        assert {c.compression for c in make_reader(f).get_summary().chunk_indexes} == {"lz4"}
    info = run_cli("info", str(lone), "--json", timeout=60)
    assert info.returncode == 0, info.stderr
    info = json.loads(info.stdout)
    want = json.loads(json.dumps(scenario_to_dict(load_scenario(scenario, ["agents.kp=3.5"]))))
    assert info["resolved_scenario"] == want and info["resolved_scenario"]["agents"]["kp"] == 3.5
    analyzed = run_cli("analyze", str(lone), "--out", str(tmp_path / "again"), "--no-plots", "--quiet", timeout=60)
    assert analyzed.returncode == 0, analyzed.stderr
    again = read_metrics(tmp_path / "again")
    print("lone recorder missed before start:", info["recorder"]["missed_before_start"])
    if info["recorder"]["missed_before_start"] == 0:  # it was subscribed before tick 0: it has the whole run
        for m in (again, run_metrics):
            m.pop("wall_s")
        assert again == run_metrics
    else:  # it joined late: still the scenario (repeated before Done), and the end of the run
        assert again["P_final"] == run_metrics["P_final"]
