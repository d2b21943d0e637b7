"""Where the repository and its paper scenarios are."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
"""The repository's root."""
PAPER = ROOT / "scenarios" / "paper"
"""The paper's scenario files."""
