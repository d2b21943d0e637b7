"""``--set KEY=VALUE`` overrides of a configuration, checked against its schema.

A key is dotted with array indices (``plant.sources[0].rate``); a value is TOML (a bare
word that is not valid TOML is taken as a string). Each override is checked against the
schema before it is applied (an unknown key suggests the nearest), and the loader
remembers which override set which key, so a later validation error names ``--set``
rather than the file (:func:`blame`). ``--set`` is offered for scenarios (and the runs of
a sweep, which are scenarios): its messages give scenario keys as examples.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Mapping, Sequence
from typing import Any

import msgspec
import msgspec.inspect as mi

from diffmas.scenario.config.errors import NOVALUE, ConfigError, KeyPath, entries, fmt_value, key_text
from diffmas.scenario.config.strict import StrictSchema
from diffmas.scenario.config.typeinfo import field_default, fields, non_none, step, unwrap

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10 only
    import tomli as tomllib

SET = "--set"
"""The ``file`` of an error in an override."""

_KEY_SEG = re.compile(r"([A-Za-z_][A-Za-z0-9_-]*)((?:\[\d+\])*)")
_BARE_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_.+\-/]*")


def parse_key(schema: StrictSchema[Any, Any], text: str, spec: str) -> KeyPath:
    """'plant.sources[0].rate' -> ('plant', 'sources', 0, 'rate')."""
    path: list[str | int] = []
    for part in text.split("."):
        m = _KEY_SEG.fullmatch(part)
        if not m:
            example = "expected e.g. plant.dt or plant.sources[0].rate"
            raise schema.error(SET, text, NOVALUE, f"{spec!r}: malformed key {text!r} ({example})")
        path.append(m.group(1))
        path.extend(int(i) for i in re.findall(r"\d+", m.group(2)))
    return tuple(path)


def check_key(schema: StrictSchema[Any, Any], path: KeyPath, value: Any) -> None:
    """An override key must name a schema key (nearest-key suggestion if not)."""
    t: mi.Type = schema.info
    for i, seg in enumerate(path):
        nxt = step(t, seg)
        if nxt is None:
            here = key_text(path[: i + 1])
            if isinstance(seg, str):
                structs = [unwrap(m)[0] for m in non_none(t)]
                valid = [f.encode_name for m in structs if isinstance(m, mi.StructType) for f in m.fields]
                if valid:
                    raise schema.unknown_key(path[: i + 1], valid, value, SET)
            parent = key_text(path[:i]) or "the scenario"
            raise schema.error(SET, here, NOVALUE, f"{here}: {parent} cannot be indexed here")
        t = nxt


def parse_value(schema: StrictSchema[Any, Any], key: str, text: str) -> Any:
    """A TOML value; a bare word that is not valid TOML is taken as a string."""
    try:
        doc = tomllib.loads(f"v = {text}")
        if set(doc) == {"v"}:
            return doc["v"]
        problem = "more than one value"
    except tomllib.TOMLDecodeError as exc:
        if _BARE_WORD.fullmatch(text):
            return text
        problem = str(exc).replace("(at line 1, ", "(at ")
    hint = f' (quote strings: {key}="...")' if text[:1].isalpha() else ""
    raise schema.error(SET, key, text, f"{key} = {text}: not a valid TOML value: {problem}{hint}")


def _default_builtin(schema: StrictSchema[Any, Any], path: KeyPath) -> Any:
    """The schema default at ``path`` (e.g. plant.sources), as plain data."""
    container, _ = schema.type_at(path[:-1])
    for m in non_none(container) if container is not None else []:
        m = unwrap(m)[0]
        if isinstance(m, mi.StructType):
            f = fields(m).get(str(path[-1]))
            if f is not None and not f.required:
                return msgspec.json.decode(msgspec.json.encode(field_default(f)))
    return None


def _assign(schema: StrictSchema[Any, Any], raw: dict[str, Any], path: KeyPath, value: Any) -> None:
    """Set ``raw[path] = value``, creating tables and default arrays on the way."""
    node: Any = raw
    for i, seg in enumerate(path):
        here = path[: i + 1]
        if isinstance(seg, int) and not 0 <= seg < len(node):
            problem = f"{key_text(path[:i])} has {entries(len(node))}"
            raise schema.error(SET, key_text(here), NOVALUE, f"{key_text(here)}: {problem}")
        if i == len(path) - 1:
            node[seg] = value
            return
        nxt = path[i + 1]
        if isinstance(seg, str) and seg not in node:
            node[seg] = {} if isinstance(nxt, str) else _default_builtin(schema, here)
        child = node[seg]
        want, what = (dict, "a table") if isinstance(nxt, str) else (list, "an array")
        if child is None:
            raise schema.error(SET, key_text(here), NOVALUE, f"{key_text(here)}: not set, cannot set {key_text(path)}")
        if not isinstance(child, want):
            problem = f"is not {what}, cannot set {key_text(path)}"
            raise schema.error(SET, key_text(here), child, f"{key_text(here)} = {fmt_value(child)}: {problem}")
        node = child


def apply_overrides(schema: StrictSchema[Any, Any], raw: dict[str, Any], overrides: Sequence[str],
                    origins: dict[KeyPath, str], exclusive: Mapping[KeyPath, KeyPath] | None = None) -> None:
    """Apply ``--set`` strings to ``raw`` in order; record in ``origins`` what each set.

    ``exclusive`` maps a key to one it replaces (``agents.grid`` -> ``agents.positions``):
    setting the first removes the second.
    """
    if isinstance(overrides, str):
        overrides = (overrides,)
    for spec in overrides:
        if "=" not in spec:
            raise schema.error(SET, None, NOVALUE, f"{spec!r}: expected KEY=VALUE, e.g. agents.grid=3")
        key_str, value_str = (x.strip() for x in spec.split("=", 1))
        path = parse_key(schema, key_str, spec)
        value = parse_value(schema, key_str, value_str)
        check_key(schema, path, value)
        _assign(schema, raw, path, value)
        for key, other in (exclusive or {}).items():
            if path[: len(key)] == key:
                parent: Any = raw
                for seg in other[:-1]:
                    parent = parent.get(seg) if isinstance(parent, dict) else None
                if isinstance(parent, dict):
                    parent.pop(other[-1], None)
        origins[path] = SET


def blame(err: ConfigError, origins: Mapping[KeyPath, str], default: str | None) -> str | None:
    """The file to blame for ``err``: the override that set its key (or a parent), else default."""
    best, best_len = default, -1
    for p, label in origins.items():
        if len(p) > best_len and err.path[: len(p)] == p:
            best, best_len = label, len(p)
    return best
