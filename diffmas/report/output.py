"""Writing the verbs' JSON outputs (metrics.json, comm.json, table.json)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON, atomically (a temporary file, then a rename).

    Python's json encodes in C only without ``indent``, so a large run's metrics
    (hundreds of thousands of trajectory numbers) are encoded compactly in C and
    re-indented by msgspec; a value that is not finite JSON (NaN) takes the slow path.
    """
    import msgspec

    tmp = path.with_suffix(path.suffix + ".tmp")
    try:
        text = msgspec.json.format(json.dumps(data, allow_nan=False).encode(), indent=1)
    except ValueError:
        text = json.dumps(data, indent=1).encode()
    tmp.write_bytes(text)
    tmp.replace(path)
