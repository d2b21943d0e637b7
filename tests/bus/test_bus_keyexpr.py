"""bus.keyexpr: the pure key-expression matcher agrees with Zenoh's own.

Zenoh is imported here only, as the reference: ``zenoh.KeyExpr(s)`` for validity and
``zenoh.KeyExpr(a).intersects(zenoh.KeyExpr(b))`` (the call the in-memory bus used to
make) for intersection, on generated expressions and on every (subscription, key) pair
the project's :class:`~diffmas.bus.keys.Keys` builds.
"""

from __future__ import annotations

import inspect

import pytest
import zenoh
from hypothesis import example, given, settings
from hypothesis import strategies as st

from diffmas.bus.keyexpr import chunks, intersects, is_concrete, validate
from diffmas.bus.keys import Keys
from diffmas.bus.transport import MemoryBus, MemoryHub, matches


def zenoh_valid(expr: str) -> bool:
    try:
        zenoh.KeyExpr(expr)
    except zenoh.ZError:
        return False
    return True


def pure_valid(expr: str) -> bool:
    try:
        validate(expr)
    except ValueError:
        return False
    return True


def zenoh_intersects(a: str, b: str) -> bool:
    return zenoh.KeyExpr(a).intersects(zenoh.KeyExpr(b))


# --- the documented rules, without Zenoh ------------------------------------------------

@pytest.mark.parametrize(
    "expr,key,expected",
    [
        ("a/*", "a", False),  # * is exactly one chunk
        ("*", "a/b", False),
        ("**/c", "a/b/c", True),  # ** is zero or more chunks
        ("a/**/b/**/c", "a/b/c", True),
        ("a/**/b/**/c", "a/x/c", False),
        ("a/*/**", "a", False),
        ("a/b$*", "a/b", True),  # $* is any run of characters in a chunk, the empty one too
        ("a/b$*", "a/bcd", True),
        ("a/b$*", "a/b/c", False),  # ... never a '/'
        ("a/$*b", "a/xb", True),
        ("a/x$*y$*z", "a/xyz", True),
        ("a/x$*y$*z", "a/xzy", False),
        ("pid$*", "pid42", True),
        ("*", "@v", False),  # a verbatim chunk: only itself
        ("**", "a/@v", False),
        ("a/**", "a/@v/b", False),
        ("$*v", "@v", False),
        ("@v/*", "@v/a", True),
        ("@v$*", "@v", False),  # $* inside a verbatim chunk matches nothing but itself
    ],
)
def test_expression_against_a_key(expr, key, expected):
    assert matches(expr, key) is expected
    assert intersects(key, expr) is expected  # intersection is symmetric


@pytest.mark.parametrize(
    "a,b,expected",
    [
        ("a/*", "*/b", True),
        ("a/**", "**/b", True),
        ("a/*/c", "a/**/d", False),
        ("a$*", "$*b", True),
        ("ab$*", "b$*", False),
        ("x$*y", "$*x$*y$*", True),
        ("**", "@v", False),
        ("**/@v", "**/@v", True),
        ("*/**", "**", True),
    ],
)
def test_two_wild_expressions(a, b, expected):
    assert intersects(a, b) is expected
    assert intersects(b, a) is expected


@pytest.mark.parametrize(
    "bad", ["", "/a", "a/", "a//b", "a*", "*a", "a/**/*", "a/**/**", "***", "$*", "a/$*", "a$", "$a",
            "a$*$*", "a$*$", "a$**", "a#", "a?b"],
)
def test_invalid_expressions_raise(bad):
    with pytest.raises(ValueError, match="invalid key expression"):
        validate(bad)
    with pytest.raises(ValueError):
        matches(bad, "a")
    with pytest.raises(ValueError):
        matches("**", bad)


def test_concrete_and_chunks():
    assert is_concrete("diffmas/r1/agent/3/cmd") and is_concrete("@v/x y")
    assert not is_concrete("a/*") and not is_concrete("a$*") and not is_concrete("a//b")
    assert chunks("a/*/b$*") == ("a", "*", "b$*")


# --- agreement with Zenoh on generated expressions ------------------------------------------

PLAIN = ["diffmas", "r1", "inprocess", "run-1", "a.b_c", "agent", "tick", "cmd", "ready", "beacon",
         "0", "3", "12", "-1", "pid42", "pid", "a", "b", "ab", "ba", "@v", "@", "é"]
"""Concrete chunks: the project's (run ids, roles, digits, pid<N>) and a few to stress $* and verbatim."""
WILD = ["*", "**", "$*a", "a$*", "a$*b", "$*a$*", "b$*a", "pid$*", "$*1$*", "r$*", "agen$*t", "@v$*"]
BROKEN = ["", "$*", "a*", "*a", "$", "a$*$*", "a#", "?", "***", "a$**"]
"""Pieces of invalid expressions (empty chunks, stray stars and dollars, forbidden characters)."""

concrete_chunk = st.one_of(st.sampled_from(PLAIN), st.text(alphabet="ab1é@.-", min_size=1, max_size=4))
wild_chunk = st.one_of(concrete_chunk, st.sampled_from(WILD),
                       st.lists(st.sampled_from(["a", "b", "1", "$*"]), min_size=1, max_size=5).map("".join))


def canon(parts: list[str]) -> str:
    """Join chunks, moving and merging ``**`` as Zenoh's canon form wants (``**/*`` → ``*/**``,
    ``**/**`` → ``**``), so most generated expressions are valid."""
    out: list[str] = []
    for c in parts:
        if out and out[-1] == "**" and c in ("*", "**"):
            if c == "*":
                out.insert(len(out) - 1, "*")
            continue
        out.append(c)
    return "/".join(out)


concrete_keys = st.lists(concrete_chunk, min_size=1, max_size=6).map("/".join)
expressions = st.lists(wild_chunk, min_size=1, max_size=6).map(canon).filter(zenoh_valid)
anything = st.lists(st.one_of(wild_chunk, st.sampled_from(BROKEN)), min_size=1, max_size=5).map("/".join)


@settings(max_examples=800, deadline=None)
@given(anything)
@example("a/**/*/b")
@example("a/**/**")
@example("/a")
@example("@v$*")
def test_validity_agrees_with_zenoh(expr):
    assert pure_valid(expr) is zenoh_valid(expr), expr
    assert is_concrete(expr) is (zenoh_valid(expr) and "*" not in expr), expr


@st.composite
def expression_and_instance(draw: st.DrawFn) -> tuple[str, str]:
    """An expression and a key made from it (its wildcards filled in), so most pairs match."""
    expr = draw(expressions)
    out: list[str] = []
    for c in chunks(expr):
        if c == "**":
            out += draw(st.lists(concrete_chunk, max_size=2))
        elif c == "*":
            out.append(draw(concrete_chunk))
        elif "$*" in c and not c.startswith("@"):
            out.append("".join(part if i == 0 else draw(st.text(alphabet="ab1", max_size=2)) + part
                               for i, part in enumerate(c.split("$*"))))
        else:
            out.append(c)
    return expr, "/".join(out) if out else draw(concrete_chunk)


def assert_agrees(a: str, b: str) -> bool:
    """Both orders of the pure intersection (and the bus's ``matches``) agree with Zenoh's; its answer."""
    want = zenoh_intersects(a, b)
    assert intersects(a, b) is want, (a, b)
    assert intersects(b, a) is want, (b, a)
    assert matches(a, b) is want, (a, b)
    return want


@settings(max_examples=2000, deadline=None)
@given(st.one_of(st.tuples(expressions, concrete_keys), expression_and_instance()))
@example(("diffmas/r1/**", "diffmas/r1"))
@example(("**/pid$*", "diffmas/r1/ready/agent/3/pid42"))
@example(("**", "a/@v"))
def test_an_expression_against_a_key_agrees_with_zenoh(pair):
    assert_agrees(*pair)


@settings(max_examples=1000, deadline=None)
@given(expressions, expressions)
@example("a$*b$*", "$*ba")
@example("**/@v/**", "*/@v")
def test_two_expressions_agree_with_zenoh(a, b):
    assert_agrees(a, b)


# --- agreement with Zenoh on every key expression of the project -------------------------------

SAMPLE_ARGS = {
    "agent": [0, 3, 17],
    "cell": [(0, 0), (2, 5), (-1, 4)],
    "role": ["plant", "agent", "recorder"],
    "ident": [0, 4, "x"],
    "pid": [0, 123],
    "name": ["rejected", "comm"],
}
"""Arguments of the :class:`Keys` builders, by parameter name (a method taking a ``key``
reads one rather than builds one: ``kind``, ``parse_token``, ...)."""


def built(k: Keys) -> list[str]:
    """Every key expression ``k`` builds: its properties, and each builder method at its sample arguments."""
    out: list[str] = []
    for name, member in inspect.getmembers(type(k)):
        if name.startswith("_"):
            continue
        if isinstance(member, property):
            value = getattr(k, name)
            if name != "prefix":
                out.append(value)
        elif inspect.isfunction(member):
            params = list(inspect.signature(member).parameters)[1:]
            if "key" in params:
                continue
            missing = [p for p in params if p not in SAMPLE_ARGS]
            assert not missing, f"Keys.{name}: give sample arguments for {missing} in SAMPLE_ARGS"
            for i in range(max((len(SAMPLE_ARGS[p]) for p in params), default=1)):
                args = [SAMPLE_ARGS[p][i % len(SAMPLE_ARGS[p])] for p in params]
                out.append(member(k, *args))
    return out


RUNS = [Keys("r1"), Keys("r1-b"), Keys("inprocess"), Keys("a.b_c")]


def test_every_project_expression_against_every_project_key_agrees_with_zenoh():
    every = sorted({e for k in RUNS for e in built(k)})
    subs = [e for e in every if not is_concrete(e)]
    keys = [e for e in every if is_concrete(e)]
    assert {Keys("r1").all_cmds, Keys("r1").everything, Keys("r1").beacon_cell((2, 5))} <= set(subs)
    assert Keys("r1").ready("agent", 4, 123) in keys and len(keys) > 4 * 20
    hits = 0
    for e in every:
        assert zenoh_valid(e) and pure_valid(e), e
    for expr in subs + keys:  # an exact subscription is an expression too
        for key in keys:
            hits += assert_agrees(expr, key)
    for a in subs:
        for b in subs:
            assert_agrees(a, b)
    assert hits > len(keys)  # not only the trivial key-against-itself pairs


def test_the_memory_hub_routes_by_the_pure_matcher():
    k = Keys("r1")
    hub = MemoryHub()
    bus = MemoryBus(hub)
    got: list[tuple[str, str]] = []
    subs = [k.all_cmds, k.everything, k.beacon_cell((2, 5)), k.all_ready, k.status]
    for expr in subs:
        bus.subscribe(expr, lambda key, _p, expr=expr: got.append((expr, key)))
    keys = [e for e in built(k) + built(Keys("r2")) if is_concrete(e)]
    for key in keys:
        bus.publish(key, b"")
    assert bus.dispatch() == len(keys)
    assert sorted(got) == sorted((e, key) for key in keys for e in subs if zenoh_intersects(e, key))
