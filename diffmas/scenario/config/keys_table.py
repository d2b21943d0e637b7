"""The key reference of a configuration schema: one row per key, and a Markdown table.

Built from the Structs' msgspec metadata, so it cannot drift from the validator
(``scenarios/README.md`` embeds the scenario's, ``docs/reproduction.md`` the sweep file's).
"""

from __future__ import annotations

import msgspec
import msgspec.inspect as mi

from diffmas.scenario.config.errors import fmt_value
from diffmas.scenario.config.typeinfo import bounds, field_default, non_none, type_name, unit_of, unwrap

COLUMNS = ("key", "type", "default", "range", "unit", "meaning")


def schema_rows(schema: mi.StructType) -> list[dict[str, str]]:
    """One row per key of ``schema``: key, type, default, range, unit, meaning.

    Keys of array-of-table items are written ``plant.sources[].rate``.
    """
    rows: list[dict[str, str]] = []

    def add(t: mi.StructType, prefix: str) -> None:
        for f in t.fields:
            key = prefix + f.encode_name
            inner = unwrap(non_none(f.type)[0])[0]
            if isinstance(inner, mi.StructType):
                add(inner, key + ".")
                continue
            default = field_default(f)
            rng = bounds(inner)
            if isinstance(inner, mi.TupleType):
                rng = "each " + bounds(unwrap(inner.item_types[0])[0])
            elif isinstance(inner, mi.VarTupleType):
                item = unwrap(inner.item_type)[0]
                if isinstance(item, mi.TupleType):
                    each = "each coordinate " + bounds(unwrap(item.item_types[0])[0])
                    rng = f"{rng}; {each}" if rng else each
            rows.append(
                {
                    "key": key,
                    "type": type_name(inner),
                    "default": "required" if default is msgspec.NODEFAULT else (
                        "unset" if default is None else fmt_value(default, limit=200)
                    ),
                    "range": rng,
                    "unit": unit_of(f.type) or "",
                    "meaning": unwrap(f.type)[1].get("description", ""),
                }
            )
            if isinstance(inner, mi.VarTupleType):
                item = unwrap(inner.item_type)[0]
                if isinstance(item, mi.StructType):
                    add(item, key + "[].")

    add(schema, "")
    return rows


def schema_markdown(schema: mi.StructType) -> str:
    """The key reference of ``schema`` as a Markdown table."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for r in schema_rows(schema):
        default = r["default"] if r["default"] in ("required", "unset") else f"`{r['default']}`"
        cells = [f"`{r['key']}`", r["type"], default, r["range"], r["unit"], r["meaning"]]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines) + "\n"
