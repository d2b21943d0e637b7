"""``diffmas schemas --out DIR``: the JSON Schema of every bus message, one file each.

``DIR/<Type>.json`` is :func:`diffmas.bus.codec.json_schema` of the type: JSON Schema draft
2020-12 (``$schema`` names it), msgspec's schema of its definition in :mod:`diffmas.bus.messages`
with the decoder's base64 ``pattern`` and float64 bounds added — exactly the payloads the
decoder accepts, the schema the MCAP channels carry.  ``DIR/index.json`` names the
protocol version and, per type, its file.  The wire contract around them, and the rules a
schema can only state in its descriptions, are ``docs/protocol.md``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from diffmas.cli.verbs import guard, out_dir
from diffmas.exits import Exit


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, metavar="DIR", help="directory to write <Type>.json and index.json into")
    p.set_defaults(func=main)


def write_schemas(out: Path) -> list[Path]:
    """Write every message type's schema and the index into ``out``; return the files."""
    from diffmas.bus.codec import json_schema
    from diffmas.bus.messages import ALL_TYPES, PROTOCOL_VERSION

    files = []
    for cls in ALL_TYPES:
        path = out / f"{cls.__name__}.json"
        path.write_text(json.dumps(json_schema(cls), indent=1, sort_keys=True) + "\n")
        files.append(path)
    index = {"protocol": PROTOCOL_VERSION, "types": {cls.__name__: f"{cls.__name__}.json" for cls in ALL_TYPES}}
    path = out / "index.json"
    path.write_text(json.dumps(index, indent=1) + "\n")
    return files + [path]


@guard
def main(args: argparse.Namespace) -> Exit:
    out = out_dir(Path(args.out))
    files = write_schemas(out)
    print(f"diffmas schemas: {len(files) - 1} schemas and index.json in {out}")
    return Exit.OK
