"""Strict reading of a configuration file against its msgspec schema.

:class:`StrictSchema` wraps a root Struct type: unknown keys are errors naming the key
and suggesting the nearest valid one; msgspec's validation errors become errors naming
the dotted key, the value, the bound and the unit (from the fields' ``Meta``).
:func:`read_toml` reads the file, every failure an error naming it.
"""

from __future__ import annotations

import difflib
import os
import re
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Generic, TypeVar

import msgspec
import msgspec.inspect as mi

from diffmas.scenario.config.errors import NOVALUE, ConfigError, KeyPath, key_text
from diffmas.scenario.config.typeinfo import all_keys, describe, fields, non_none, problem, type_at, unit_text, unwrap

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10 only
    import tomli as tomllib

E = TypeVar("E", bound=ConfigError)
S = TypeVar("S", bound=msgspec.Struct)

_MSGSPEC_MSG = re.compile(r"^(?P<reason>.*?)(?: - at `\$(?P<path>.*)`)?$", re.S)
_PATH_SEG = re.compile(r"\.([^.\[\]]+)|\[(\d+)\]")
_MISSING_FIELD = re.compile(r"Object missing required field `(?P<f>[^`]*)`")

Hint = Callable[[str, KeyPath], str | None]
"""hint(unknown name, path of its table): a better word than 'did you mean', or None."""
Explain = Callable[[Any, str], str | None]
"""explain(value, msgspec's reason): a better word for the problem than the generic one, or None."""


def read_toml(path: os.PathLike[str] | str, error: type[ConfigError] = ConfigError,
              what: str = "file") -> dict[str, Any]:
    """Parse a TOML file; any failure is ``error`` naming the file (``what`` says which kind)."""
    file = os.fspath(path)
    try:
        with open(file, "rb") as fh:
            return tomllib.load(fh)
    except OSError as exc:
        raise error(file, None, NOVALUE, f"cannot read {what}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise error(file, None, NOVALUE, f"not UTF-8 text: {exc.reason} at byte {exc.start}") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(file, None, NOVALUE, f"TOML syntax error: {exc}") from None


def _lookup(raw: Any, path: KeyPath) -> Any:
    """Value at ``path`` in a raw (dict/list) tree, or NOVALUE."""
    for seg in path:
        if isinstance(seg, int) and isinstance(raw, (list, tuple)) and 0 <= seg < len(raw):
            raw = raw[seg]
        elif isinstance(seg, str) and isinstance(raw, Mapping) and seg in raw:
            raw = raw[seg]
        else:
            return NOVALUE
    return raw


def _msgspec_path(text: str | None) -> KeyPath:
    """msgspec's ``$.plant.sources[0]`` path (without the ``$``) as a KeyPath."""
    return tuple(int(idx) if idx else name for name, idx in _PATH_SEG.findall(text or ""))


class StrictSchema(Generic[S, E]):
    """A root Struct type read strictly, its errors of class ``error``.

    Args:
        root: the file's root Struct (fields annotated with :func:`.typeinfo.meta`).
        error: the ConfigError subclass raised.
        hint: a better suggestion for an unknown key than the nearest one (see
            :meth:`unknown_key`).
        explain: a better wording of a value's problem than the generic one.
    """

    def __init__(self, root: type[S], error: type[E], *, hint: Hint | None = None,
                 explain: Explain | None = None) -> None:
        self.root = root
        self.info: mi.StructType = mi.type_info(root)  # type: ignore[assignment]
        self.error = error
        self.hint = hint
        self.explain = explain

    def type_at(self, path: KeyPath) -> tuple[mi.Type | None, str | None]:
        """Type at ``path`` and the innermost unit on the way (see :func:`.typeinfo.type_at`)."""
        return type_at(self.info, path)

    def unknown_key(self, path: KeyPath, valid: Sequence[str], value: Any, file: str | None = None) -> E:
        """'unknown key a.b; did you mean a.c?'.

        The suggestion, first that applies: a key of the same table that is very close
        (difflib ratio >= 0.8); the schema's ``hint``; a key of the same table that is
        close (>= 0.6); a key of that name elsewhere in the schema; the valid keys here.
        """
        name = str(path[-1])
        prefix = path[:-1]
        near = difflib.get_close_matches(name, list(valid), n=1, cutoff=0.8)
        special = None if near or self.hint is None else self.hint(name, prefix)
        match = near or difflib.get_close_matches(name, list(valid), n=1, cutoff=0.6)
        elsewhere = [p for p in all_keys(self.info) if p[-1] == name]
        if near or (match and special is None):
            hint = f"did you mean {key_text(prefix + (match[0],))}?"
        elif special is not None:
            hint = special
        elif elsewhere:
            hint = f"did you mean {key_text(elsewhere[0])}?"
        else:
            hint = "valid keys here: " + ", ".join(valid)
        return self.error(file, key_text(path), value, f"unknown key {key_text(path)}; {hint}", path)

    def check_unknown(self, raw: Mapping[Any, Any], file: str | None = None, prefix: KeyPath = (),
                      t: mi.StructType | None = None) -> None:
        """Reject keys the schema does not know, recursively (the first one found)."""
        fs = fields(t if t is not None else self.info)
        for k, v in raw.items():
            if not isinstance(k, str) or k not in fs:
                raise self.unknown_key(prefix + (str(k),), list(fs), v, file)
            for m in non_none(fs[k].type):
                m = unwrap(m)[0]
                if isinstance(m, mi.StructType) and isinstance(v, Mapping):
                    self.check_unknown(v, file, prefix + (k,), m)
                elif isinstance(m, mi.VarTupleType) and isinstance(v, (list, tuple)):
                    item = unwrap(m.item_type)[0]
                    if isinstance(item, mi.StructType):
                        for i, x in enumerate(v):
                            if isinstance(x, Mapping):
                                self.check_unknown(x, file, prefix + (k, i), item)

    def translate(self, exc: msgspec.ValidationError, raw: Any, file: str | None = None) -> E:
        """A msgspec ValidationError as an error with a dotted key, value, bound and unit."""
        m = _MSGSPEC_MSG.match(str(exc))
        assert m is not None  # the pattern matches any text
        reason, path = m.group("reason"), _msgspec_path(m.group("path"))
        missing = _MISSING_FIELD.match(reason)
        if missing:
            path = path + (missing.group("f"),)
            t, unit = self.type_at(path)
            want = describe(t) + unit_text(unit) if t is not None else "a value"
            return self.error.at(path, NOVALUE, f"required key is missing; expected {want}", file)
        t, unit = self.type_at(path)
        value = _lookup(raw, path)
        if t is None or value is NOVALUE:
            return self.error.at(path, value, f"invalid ({reason})", file)
        special = self.explain(value, reason) if self.explain is not None else None
        return self.error.at(path, value, special or problem(value, t, unit, reason), file)

    def convert(self, raw: Mapping[str, Any], file: str | None = None) -> S:
        """Unknown keys first, then msgspec's conversion, its errors translated."""
        self.check_unknown(raw, file)
        try:
            return msgspec.convert(raw, self.root)
        except msgspec.ValidationError as exc:
            if isinstance(exc.__cause__, ConfigError):
                # A rule across fields (a __post_init__) raised its own error, which msgspec
                # wraps as a ValidationError when it is a ValueError: that error, as it was.
                raise exc.__cause__ from None
            raise self.translate(exc, raw, file) from None
