"""Zenoh's key-expression language in pure Python: validity and intersection.

The in-memory bus (:mod:`diffmas.bus.transport`) routes by the same rules as a Zenoh
router without loading Zenoh's native extension, so ``run --inprocess`` and the unit
tests never import ``zenoh``.  The rules (Zenoh's "Key Expressions" RFC, and the
``zenoh-keyexpr`` crate that ``zenoh.KeyExpr`` wraps):

* an expression is ``/``-separated chunks, none empty (so no leading, trailing or double
  ``/``); ``#`` and ``?`` are forbidden, and ``$`` may only appear as ``$*``;
* ``*`` as a whole chunk is exactly one chunk; ``**`` as a whole chunk is zero or more
  chunks; ``*`` may appear nowhere else;
* ``$*`` inside a chunk is any run of characters (empty included) within that chunk; it
  may not stand alone (that is ``*``) nor follow another ``$*`` directly;
* expressions must be in canon form: ``**/**`` is ``**`` and ``**/*`` is ``*/**``;
* a chunk that starts with ``@`` is *verbatim*: it intersects only an identical chunk, so
  no ``*``, ``**`` or ``$*`` reaches it.

Two expressions *intersect* when some concrete key matches both (``zenoh.KeyExpr.intersects``,
what a router asks of a subscription and a publication); for a concrete key that is the
same as the expression including it.  An invalid or non-canon expression raises
:class:`ValueError` where ``zenoh.KeyExpr`` raises ``zenoh.ZError``.
"""

from __future__ import annotations

import re
from functools import lru_cache

_CONCRETE = re.compile(r"[^/*$#?]+(?:/[^/*$#?]+)*")
"""A key with no wildcard: non-empty chunks of anything but ``/ * $ # ?``."""
_DSL_CHUNK = re.compile(r"(?:[^/*$#?]|\$\*)+")
"""A chunk other than ``*`` and ``**``: plain characters and ``$*`` (two more rules in :func:`chunks`)."""
_ONE = r"/(?!@)[^/]+"
"""Regex: one non-verbatim chunk of a concrete key, with its leading ``/``."""


@lru_cache(maxsize=4096)
def chunks(expr: str) -> tuple[str, ...]:
    """The chunks of key expression ``expr``; :class:`ValueError` saying why if it is not a
    valid key expression in canon form (what ``zenoh.KeyExpr(expr)`` accepts)."""
    parts = tuple(expr.split("/"))
    prev = ""
    for c in parts:
        if not c:
            why = "empty chunks are forbidden, as well as leading and trailing slashes"
        elif c in ("*", "**"):
            why = "`**/*` must be `*/**` and `**/**` must be `**` (canon form)" if prev == "**" else ""
        elif not _DSL_CHUNK.fullmatch(c):
            why = "`*` must be a whole chunk or follow `$`; `$` must be `$*`; `#` and `?` are forbidden"
        elif c == "$*":
            why = "a lone `$*` chunk must be `*` (canon form)"
        elif "$*$" in c:
            why = "`$` is not allowed after `$*`"
        else:
            why = ""
        if why:
            raise ValueError(f"invalid key expression {expr!r}: {why}")
        prev = c
    return parts


def validate(expr: str) -> str:
    """Return ``expr`` if it is a valid key expression in canon form, else raise :class:`ValueError`."""
    chunks(expr)
    return expr


def is_concrete(expr: str) -> bool:
    """Whether ``expr`` is a valid key with no wildcard (one key, not a set of keys)."""
    return _CONCRETE.fullmatch(expr) is not None


@lru_cache(maxsize=4096)
def _pattern(expr: str) -> re.Pattern[str]:
    """The regex a concrete key, with a ``/`` in front, fully matches iff it intersects ``expr``."""
    out: list[str] = []
    for c in chunks(expr):
        if c == "**":
            out.append(f"(?:{_ONE})*")
        elif c == "*":
            out.append(_ONE)
        elif c.startswith("@") or "$*" not in c:  # verbatim, or no wildcard: only itself
            out.append("/" + re.escape(c))
        else:
            out.append("/(?!@)" + "[^/]*".join(re.escape(p) for p in c.split("$*")))
    return re.compile("".join(out))


def _glob_intersects(p: str, q: str) -> bool:
    """Whether two chunks, ``$*`` written ``*``, have a common concrete chunk."""
    memo: dict[tuple[int, int], bool] = {}

    def go(i: int, j: int) -> bool:
        if i == len(p) or j == len(q):
            return all(ch == "*" for ch in p[i:] + q[j:])
        hit = memo.get((i, j))
        if hit is None:
            if p[i] == "*" or q[j] == "*":  # a star ends, or takes the other side's next character
                hit = go(i + 1, j) or go(i, j + 1)
            else:
                hit = p[i] == q[j] and go(i + 1, j + 1)
            memo[(i, j)] = hit
        return hit

    return go(0, 0)


def _chunk_intersects(a: str, b: str) -> bool:
    """Whether two chunks other than ``**`` have a common concrete chunk."""
    if a == b:
        return True
    if a.startswith("@") or b.startswith("@"):  # verbatim: only itself
        return False
    if a == "*" or b == "*":
        return True
    if "$" not in a and "$" not in b:
        return False
    return _glob_intersects(a.replace("$*", "*"), b.replace("$*", "*"))


def _chunks_intersect(a: tuple[str, ...], b: tuple[str, ...]) -> bool:
    """Whether two chunk sequences (wildcards on either side) have a common concrete key."""
    memo: dict[tuple[int, int], bool] = {}

    def go(i: int, j: int) -> bool:
        if i == len(a) or j == len(b):  # what is left must match no chunk at all
            return all(c == "**" for c in a[i:] + b[j:])
        hit = memo.get((i, j))
        if hit is None:
            if a[i] == "**":  # it matches no more chunks, or also the next of b (never a verbatim one)
                hit = go(i + 1, j) or (not b[j].startswith("@") and go(i, j + 1))
            elif b[j] == "**":
                hit = go(i, j + 1) or (not a[i].startswith("@") and go(i + 1, j))
            else:
                hit = _chunk_intersects(a[i], b[j]) and go(i + 1, j + 1)
            memo[(i, j)] = hit
        return hit

    return go(0, 0)


def intersects(a: str, b: str) -> bool:
    """Whether some concrete key matches both key expressions (``zenoh.KeyExpr(a).intersects(b)``).

    For a concrete ``b`` (a published key, a token) this is whether ``a`` includes it, by
    one regex match (compiled once per expression); two wild expressions are compared chunk
    by chunk.  :class:`ValueError` if either is not a valid key expression in canon form.
    """
    if is_concrete(b):
        if is_concrete(a):
            return a == b
        return _pattern(a).fullmatch("/" + b) is not None
    if is_concrete(a):
        return _pattern(b).fullmatch("/" + a) is not None
    ca, cb = chunks(a), chunks(b)
    return a == b or _chunks_intersect(ca, cb)
