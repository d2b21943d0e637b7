"""A user's own Zenoh configuration file laid over ours (bus.zconfig.load_user_config).

The TLS and access-control settings of such a file reach the session's config, our
loopback-safe defaults stay where the file says nothing, and a bad file is refused
with its path and the key at fault.  An access-control rule from a file is also shown
to take effect on real sessions over loopback.
"""

from __future__ import annotations

import json
import threading
from pathlib import Path

import pytest
import zenoh

from diffmas.bus.zconfig import (
    ZenohConfigError,
    free_port,
    load_user_config,
    loopback_endpoint,
    merge_config,
    zenoh_config,
    zenoh_config_dict,
)
from harness.tlscerts import EXAMPLES


def _get(cfg: zenoh.Config, key: str):
    return json.loads(cfg.get_json(key))


@pytest.fixture
def tls_files(tmp_path):
    """Files that exist (their contents are not read until a TLS link opens)."""
    paths = {name: tmp_path / f"{name}.pem" for name in ("ca", "cert", "key")}
    for p in paths.values():
        p.write_text("-----BEGIN CERTIFICATE-----\n")
    return paths


def test_tls_and_access_control_from_a_file_reach_the_config(tmp_path, tls_files):
    f = tmp_path / "site.json5"
    f.write_text(f"""{{
      // JSON5: comments, unquoted keys, trailing commas
      transport: {{ link: {{ tls: {{
        root_ca_certificate: "{tls_files['ca']}",
        listen_certificate: "{tls_files['cert']}",
        listen_private_key: "{tls_files['key']}",
        enable_mtls: true,
      }} }} }},
      access_control: {{
        enabled: true,
        default_permission: "deny",
        rules: [{{ id: "run", permission: "allow", flows: ["ingress", "egress"],
                   messages: ["put", "declare_subscriber"], key_exprs: ["diffmas/**"] }}],
        subjects: [{{ id: "lan", interfaces: ["eth0"] }}],
        policies: [{{ rules: ["run"], subjects: ["lan"] }}],
      }},
      connect: {{ timeout_ms: 3000 }},
    }}""")
    user = load_user_config(f)
    ep = loopback_endpoint(free_port())
    cfg = zenoh_config("router", listen=[ep], user=user)
    assert _get(cfg, "transport/link/tls/root_ca_certificate") == str(tls_files["ca"])
    assert _get(cfg, "transport/link/tls/listen_private_key") == str(tls_files["key"])
    assert _get(cfg, "transport/link/tls/enable_mtls") is True
    assert _get(cfg, "access_control/enabled") is True
    assert _get(cfg, "access_control/default_permission") == "deny"
    assert _get(cfg, "access_control/rules")[0]["key_exprs"] == ["diffmas/**"]
    # The file's own connect setting wins; ours stay where it says nothing.
    assert _get(cfg, "connect/timeout_ms") == 3000
    assert _get(cfg, "connect/exit_on_failure") is True
    assert _get(cfg, "scouting/multicast/enabled") is False
    assert _get(cfg, "listen/endpoints") == [ep]
    assert _get(cfg, "mode") == "router"
    # Without a file, nothing of it.
    assert _get(zenoh_config("router", listen=[ep]), "access_control/enabled") is False


def test_merge_lays_objects_key_by_key_and_replaces_the_rest():
    base = {"a": {"b": 1, "c": [1, 2]}, "d": 1}
    top = {"a": {"c": [3], "e": {"f": 2}}, "d": {"g": 0}}
    assert merge_config(base, top) == {"a": {"b": 1, "c": [3], "e": {"f": 2}}, "d": {"g": 0}}
    assert base == {"a": {"b": 1, "c": [1, 2]}, "d": 1}  # the inputs are untouched
    d = zenoh_config_dict("client", connect=[loopback_endpoint(1)], user={"scouting": {"gossip": {"enabled": True}}})
    assert d["scouting"] == {"multicast": {"enabled": False}, "gossip": {"enabled": True}}


@pytest.mark.parametrize(
    ("text", "words"),
    [
        (None, ["cannot read"]),
        ("{transport: ", ["not a JSON5"]),
        ("[1, 2]", ["top level", "list"]),
        ('{mode: "peer"}', ["mode", '"peer"', "set by diffmas"]),
        ('{listen: {endpoints: ["tcp/10.0.0.1:7447"]}}', ["listen/endpoints", "10.0.0.1", "--listen"]),
        ('{connect: {endpoints: ["tcp/127.0.0.1:1"]}}', ["connect/endpoints", "--listen/--connect"]),
        ("{transprot: {}}", ["Zenoh rejects", "transprot"]),
        ('{access_control: {default_permission: "maybe"}}', ["Zenoh rejects", "maybe"]),
        ("{transport: {link: {tls: {root_ca_certificate: 5}}}}", ["Zenoh rejects", "integer"]),
        ('{transport: {link: {tls: {listen_certificate: "/nonexistent/cert.pem"}}}}',
         ["transport/link/tls/listen_certificate", "/nonexistent/cert.pem", "no such file"]),
    ],
)
def test_a_bad_file_is_refused_with_its_path_and_the_key(tmp_path, text, words):
    f = tmp_path / "bad.json5"
    if text is not None:
        f.write_text(text)
    with pytest.raises(ZenohConfigError) as err:
        load_user_config(f)
    msg = str(err.value)
    assert msg.startswith(f"{f}: ")
    for w in words:
        assert w in msg, msg


def test_not_utf8_is_refused(tmp_path):
    f = tmp_path / "bin.json5"
    f.write_bytes(b"\xff\xfe{")
    with pytest.raises(ZenohConfigError, match="not UTF-8"):
        load_user_config(f)


def _denied_yet_allowed_arrives(router_file: Path, denied: str, allowed: str) -> bool:
    """Over a router under ``router_file``: another client subscribes to each key, a client
    puts on ``denied`` then ``allowed`` (repeated until ``allowed`` reaches its
    subscriber); whether the ``denied`` put was kept out (or its subscription refused).  On one
    link, in order: a denied put sent before the allowed one would have arrived first."""
    ep = loopback_endpoint(free_port())
    got: list[str] = []
    arrived = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        got.append(str(sample.key_expr))
        if str(sample.key_expr) == allowed:
            arrived.set()

    router = zenoh.open(zenoh_config("router", listen=[ep], user=load_user_config(router_file)))
    try:
        sub_s = zenoh.open(zenoh_config("client", connect=[ep]))
        pub_s = zenoh.open(zenoh_config("client", connect=[ep]))
        try:
            subs = [sub_s.declare_subscriber(key, on_sample) for key in (denied, allowed)]
            # The publisher's session knows the subscriber once the router has declared it.
            for _ in range(200):
                if arrived.is_set():
                    break
                pub_s.put(denied, b"1")
                pub_s.put(allowed, b"2")
                arrived.wait(0.05)
            assert arrived.is_set(), f"{allowed} never arrived"
            for sub in subs:
                sub.undeclare()
            return denied not in got
        finally:
            pub_s.close()
            sub_s.close()
    finally:
        router.close()


def test_an_access_control_rule_from_a_file_takes_effect(tmp_path):
    """A router given a file that denies puts on one key subtree drops them; others pass."""
    f = tmp_path / "acl.json5"
    f.write_text("""{
      access_control: {
        enabled: true,
        default_permission: "allow",
        rules: [{ id: "no-secret", permission: "deny", flows: ["ingress", "egress"],
                  messages: ["put"], key_exprs: ["acl/secret/**"] }],
        subjects: [{ id: "local", interfaces: ["lo"] }],
        policies: [{ rules: ["no-secret"], subjects: ["local"] }],
      },
    }""")
    assert _denied_yet_allowed_arrives(f, "acl/secret/x", "acl/open/last")


def test_the_shipped_acl_example_admits_diffmas_keys_only():
    assert _denied_yet_allowed_arrives(EXAMPLES / "router-acl.json5", "elsewhere/x", "diffmas/runs/plant/status")
