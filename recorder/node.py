"""The recorder node: every message under the run prefix into one MCAP file.

Subscribes to ``diffmas/<run>/**`` (reliable, and the publishers block rather than
drop), writes as it receives, and finalises the file on shutdown or SIGTERM.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from bus.catalog import type_for_key
from bus.keys import Keys
from bus.transport import Bus

from .writer import McapLog, sim_time_ns


class RecorderNode:
    def __init__(self, bus: Bus, keys: Keys, path: Path, metadata: dict[str, Any] | None = None) -> None:
        self.keys = keys
        self.path = path
        self.stream = open(path, "wb")
        self.log = McapLog(self.stream)
        if metadata:
            self.log.metadata("diffmas.run", metadata)
        self.finished = False
        bus.subscribe(keys.everything, self._on_message)

    def _on_message(self, key: str, payload: bytes) -> None:
        self.log.write(key, type_for_key(self.keys, key), payload, time.time_ns(), sim_time_ns(payload))
        if key == self.keys.done:
            self.finished = True  # the plant's last message

    def close(self) -> None:
        self.log.close()
        self.stream.close()
