"""bus.topics: the one table of a run's topics, and that nothing else spells one.

The table (:data:`diffmas.bus.topics.TOPICS`) is where every key pattern is written; the
key builders (:class:`diffmas.bus.keys.Keys`), the catalog (:mod:`diffmas.bus.catalog`)
and the recorder's channel types read it.  Here: its rows are disjoint and each has a
builder, docs/protocol.md lists each, and no source of the project outside the table
spells a topic as a string literal (``"plant/status"``, ``f"{prefix}/agent/{i}/cmd"``,
``keys.diag("run")``, ``key.endswith("/cmd")``).
"""

from __future__ import annotations

import ast
import os
import re
from collections.abc import Iterator
from pathlib import Path

import pytest

from diffmas.bus import topics as t
from diffmas.bus.catalog import topic_for_key, type_for_key
from diffmas.bus.keys import Keys
from diffmas.bus.messages import ALL_TYPES, RunInfo

ROOT = Path(__file__).resolve().parents[2]
K = Keys("r")

SOURCES = ("bus", "recorder", "plant", "agents", "world", "view", "diffmas", "harness", "bench")
"""The folders whose Python sources may not spell a topic (``diffmas/<core>`` are links to the cores: not walked twice)."""
TABLE = ROOT / "bus" / "topics.py"

PENDING: dict[str, set[str]] = {}
"""Spellings still to replace by the table's builders (``Keys.run_info``, ``Keys.tick``,
``Topic.match``, ``Keys.kind``), per file; ``\\x00`` stands for an f-string's
``{...}``.  An entry goes once its file no longer has it (the test says so)."""


def builders(k: Keys) -> dict[t.Topic, str]:
    """The key each row's builder gives (agent 3, cell (2, 5), pid 7)."""
    return {
        t.START: k.start, t.TICK: k.tick, t.DONE: k.done, t.SHUTDOWN: k.shutdown, t.STATUS: k.status,
        t.OBSTACLES: k.obstacles, t.SCENARIO: k.scenario, t.AGENT_TICK: k.agent_tick(3), t.CMD: k.cmd(3),
        t.HELLO: k.hello(3), t.WELCOME: k.welcome(3), t.FAULT: k.fault(3), t.NOTICE: k.notice(3),
        t.STATE_V1: k.state_v1(3), t.BEACON: k.beacon((2, 5), 3), t.DIAG_COMM: k.diag_comm, t.REJECTED: k.rejected,
        t.RUN_INFO: k.run_info, t.ALIVE: k.alive("agent", 3), t.READY: k.ready("agent", 3, 7),
        t.DIAG: k.diag("x"), t.ROBOT: k.prefix + "/agent/3",
    }


def test_every_row_has_a_builder_and_only_its_own_keys():
    built = builders(K)
    assert set(built) == set(t.TOPICS), "a row without a Keys builder (add it here and to Keys)"
    for row, key in built.items():
        assert topic_for_key(K, key) is row, (row.pattern, key)
        assert type_for_key(K, key) is row.message
        assert K.relative(key) is not None and row.match(K.relative(key) or "") is not None


def test_rows_are_distinct_and_their_types_are_bus_types():
    assert len({row.pattern for row in t.TOPICS}) == len(t.TOPICS)
    typed = [row.message for row in t.TOPICS if row.message is not None]
    assert len(typed) == len(set(typed)), "one key pattern per message type"
    assert set(typed) <= set(ALL_TYPES)
    assert type_for_key(K, K.run_info) is RunInfo and K.run_info == "diffmas/r/diag/run"


def test_topic_forms():
    assert t.CMD.key(agent=4) == "agent/4/cmd" and t.CMD.wildcard() == "agent/*/cmd"
    assert t.BEACON.wildcard(cx=1, cy=2) == "beacon/1/2/*" and t.BEACON.subtree() == "beacon/**"
    assert t.READY.subtree(role="agent") == "ready/agent/**" and t.READY.spelled == "ready/<role>/<id>/pid<N>"
    assert t.READY.match("ready/agent/3/pid7") == {"role": "agent", "ident": "3", "pid": "7"}
    assert t.READY.match("ready/agent/3/pidx") is None and t.CMD.match("agent/x/cmd") is None
    assert t.ROBOT.match("agent/7") == t.ROBOT.match("agent/7/a/b") == {"agent": "7"}
    assert [row.pattern.rsplit("/", 1)[1] for row in t.PER_ROBOT] == ["tick", "cmd", "hello", "welcome", "fault", "notice"]


def test_recorder_reexports_the_bus_runinfo():
    from diffmas.recorder import messages

    assert messages.RunInfo is RunInfo
    assert messages.type_for_key(K, K.run_info) is RunInfo


def test_protocol_page_lists_every_row():
    """Both of docs/protocol.md's tables: the key's row names its type, the type's row its key."""
    text = (ROOT / "docs" / "protocol.md").read_text()
    missing = []
    for row in t.TOPICS:
        if row.message is not None:
            name = row.message.__name__
            if f"| `{row.spelled}` | `{name}` |" not in text:
                missing.append(f"key table: {row.spelled} -> {name}")
            if f"| `{name}` | `{row.spelled}`" not in text:
                missing.append(f"message table: {name} -> {row.spelled}")
        elif row in t.TOKENS and f"| `{row.spelled}` | liveliness token |" not in text:
            missing.append(f"key table: {row.spelled} (token)")
    assert not missing, "docs/protocol.md lacks:\n" + "\n".join(missing)


# --- nothing outside the table spells a topic ---------------------------------------
HOLE = "\x00"
"""What an f-string's ``{...}`` reads as."""


def _spelling(row: t.Topic) -> re.Pattern[str]:
    """Where ``row``'s key stands in a literal: its chunks in order, a field as digits, a
    ``{...}``, ``*`` or ``<name>``, starting and ending at chunk boundaries."""
    out = []
    for chunk in row.pattern.split("/"):
        pieces = re.split(r"\{(\w+)\}", chunk)
        out.append("".join(re.escape(p) if j % 2 == 0 else rf"(?:[0-9]+|{HOLE}|\*|<\w+>)" for j, p in enumerate(pieces)))
    return re.compile(rf"(?:^|/|{HOLE})" + "/".join(out) + rf"(?=$|/|{HOLE})")


SPELLINGS = [_spelling(row) for row in t.TOPICS if row.fields or len(row.pattern.split("/")) > 1]
FRAGMENTS = {"/" + row.pattern.rsplit("/", 1)[1] for row in t.TOPICS if row.fields and "*" not in row.pattern} | {
    row.head + "/" for row in t.TOPICS}
"""Pieces a key is tested or built from: a per-robot key's last chunk (``"/cmd"``), a first chunk (``"agent/"``)."""


def literals(source: str) -> Iterator[str]:
    """The string literals of ``source`` (an f-string with ``HOLE`` for each ``{...}``; a
    ``.diag("name")`` call as the key it builds), docstrings and bare strings left out."""
    tree = ast.parse(source)
    skip = {id(n.value) for n in ast.walk(tree) if isinstance(n, ast.Expr)}
    skip |= {id(v) for n in ast.walk(tree) if isinstance(n, ast.JoinedStr) for v in n.values}
    for n in ast.walk(tree):
        if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in skip:
            yield n.value
        elif isinstance(n, ast.JoinedStr):
            yield "".join(v.value if isinstance(v, ast.Constant) and isinstance(v.value, str) else HOLE for v in n.values)
        elif (isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute) and n.func.attr == "diag" and n.args
              and isinstance(n.args[0], ast.Constant) and isinstance(n.args[0].value, str)):
            yield t.DIAG.key(name=n.args[0].value)


def spells_a_topic(text: str) -> bool:
    return text in FRAGMENTS or any(s.search(text) for s in SPELLINGS)


def sources() -> Iterator[Path]:
    for folder in SOURCES:
        for base, dirs, files in os.walk(ROOT / folder):  # links (diffmas/bus -> bus) not followed
            dirs[:] = sorted(d for d in dirs if d != "__pycache__")
            yield from (Path(base) / f for f in sorted(files) if f.endswith(".py"))


@pytest.mark.parametrize("text", ["plant/status", "diffmas/\x00/clock/tick", "\x00/agent/\x00/cmd", "agent/3/hello",
                                  "agent/*/fault", "beacon/\x00/\x00/*", "ready/\x00/\x00/pid\x00", "diag/run", "/cmd",
                                  "agent/"])
def test_the_scan_finds_a_spelled_topic(text):
    assert spells_a_topic(text)


@pytest.mark.parametrize("text", ["agent/3", "agent/\x00", "plant/0", "recorder/0", "ms/tick", "status", "clock",
                                  "launcher/shutdown", "diffmas/cli", "plant/status_x", "my_plant/status"])
def test_the_scan_passes_what_is_no_topic(text):
    """Node names ("agent/3", "plant/0") and words are not keys."""
    assert not spells_a_topic(text)


def test_the_scan_reads_fstrings_calls_and_skips_docstrings():
    src = ('"""plant/status"""\ndef f(keys, i):\n    """agent/<id>/cmd"""\n'
           '    return f"{keys.prefix}/agent/{i}/cmd", keys.diag("run")\n')
    assert [x for x in literals(src) if spells_a_topic(x)] == ["\x00/agent/\x00/cmd", "diag/run"]


def test_no_source_spells_a_topic_outside_the_table():
    found: dict[str, set[str]] = {}
    for path in sources():
        if path == TABLE:
            continue
        hits = {text for text in literals(path.read_text()) if spells_a_topic(text)}
        if hits:
            found[path.relative_to(ROOT).as_posix()] = hits
    new = {p: sorted(h - PENDING.get(p, set())) for p, h in found.items() if h - PENDING.get(p, set())}
    assert not new, f"topics spelled outside bus/topics.py (use diffmas.bus.keys.Keys or a row of the table): {new}"
    gone = {p: sorted(h - found.get(p, set())) for p, h in PENDING.items() if h - found.get(p, set())}
    assert not gone, f"fixed: drop these from PENDING in {__file__}: {gone}"
