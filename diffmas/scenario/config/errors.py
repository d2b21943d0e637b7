"""The error of a strict configuration file, and how its messages write keys and values.

A message reads ``FILE: KEY = VALUE: PROBLEM`` (or ``FILE: KEY: PROBLEM`` when there is
no value to show): the file (or ``--set`` / ``--seed`` for a command-line override),
the dotted key and the offending value, written as TOML would write it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any, TypeVar

import msgspec

KeyPath = tuple[str | int, ...]
"""A key as a path: ('plant', 'sources', 0, 'rate') is plant.sources[0].rate."""

class _NoValue:
    def __repr__(self) -> str:
        return "NOVALUE"

    def __reduce__(self) -> str:
        return "NOVALUE"  # pickled by name: an unpickled error still knows it has no value


NOVALUE: Any = _NoValue()
"""Marks an error that concerns a key with no (or no relevant) value."""

E = TypeVar("E", bound="ConfigError")


def key_text(path: KeyPath) -> str:
    """Dotted key of a path: ('plant', 'sources', 0, 'rate') -> plant.sources[0].rate."""
    out = ""
    for seg in path:
        out += f"[{seg}]" if isinstance(seg, int) else (f".{seg}" if out else str(seg))
    return out


def fmt_value(value: Any, limit: int = 100) -> str:
    """A value as TOML-like text, for messages (cut to ``limit`` characters)."""

    def go(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v, ensure_ascii=False)
        if isinstance(v, float):
            return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(go(x) for x in v) + "]"
        if isinstance(v, Mapping):
            return "{" + ", ".join(f"{k} = {go(x)}" for k, x in v.items()) + "}"
        if isinstance(v, msgspec.Struct):
            return go(msgspec.to_builtins(v))
        if v is None:
            return "null"
        return str(v)

    text = go(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def fmt_num(x: float) -> str:
    """A bound or setting in a message: ``%g``."""
    return f"{x:g}"


def entries(n: int) -> str:
    """'1 entry', '3 entries'."""
    return f"{n} entr{'y' if n == 1 else 'ies'}"


class ConfigError(Exception):
    """A configuration file could not be read or is invalid.

    Attributes:
        file: where the problem is: the file as given, ``"--set"`` (an override),
            ``"--seed"``, the source named by the caller, or None (not yet known:
            the loader attributes it, see :meth:`with_file`).
        key: the dotted key at fault (``plant.sources[0].rate``), or None for
            file-level problems.
        value: the offending value, or None when there is none.
        detail: the message without the file prefix.
    """

    def __init__(
        self, file: str | None, key: str | None, value: Any, detail: str, path: KeyPath | None = None
    ) -> None:
        self.file = file
        self.key = key
        self.value = None if value is NOVALUE else value
        self.detail = detail
        self.raw_value = value
        self.path: KeyPath = path if path is not None else ()
        super().__init__(f"{file}: {detail}" if file else detail)

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.file, self.key, self.raw_value, self.detail, self.path))

    def with_file(self: E, file: str | None) -> E:
        """The same error attributed to another file."""
        return type(self)(file, self.key, self.raw_value, self.detail, self.path)

    @classmethod
    def at(cls: type[E], path: KeyPath, value: Any, problem: str, file: str | None = None) -> E:
        """An error about a key: ``key = value: problem`` (``key: problem`` for NOVALUE)."""
        key = key_text(path)
        head = key if value is NOVALUE else f"{key} = {fmt_value(value)}"
        return cls(file, key, value, f"{head}: {problem}", path)
