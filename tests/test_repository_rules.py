"""Rules the repository's own text keeps, over every tracked file (docs/architecture.md, Rules).

- Every reference points inside the repository: no file names the design brief that
  lives outside it (its directory, or its sections by number).
- No word dates itself (the day, the session or the run it was written in): such words
  are true only when they were written.  Measured figures live in docs/performance.md
  tables, which carry their date, commit, machine and command.
- docs/protocol.md names every key expression of :class:`diffmas.bus.keys.Keys` and every message
  type of :data:`diffmas.bus.messages.ALL_TYPES`, so the protocol page cannot silently fall behind.
- Every relative link of a tracked Markdown file points at a file that exists.
"""

from __future__ import annotations

import inspect
import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# Spelled in pieces so that this file does not match its own patterns.
SLASH = "/"
OUTSIDE = re.compile(r"\.\./shared|shared" + SLASH + "|DESIGN" + " §|" + "MODEL" + " §")
DATED = re.compile(r"\b(?:" + "|".join(["to" + "day", "this " + "session", "earlier " + "run", "re-" + "measured"])
                   + r")\b", re.IGNORECASE)
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")
"""A Markdown link's target, without its #fragment."""


UNTRACKED_DIRS = {".git", ".venv", "build", "out", ".pytest_cache", ".hypothesis", "__pycache__", ".mypy_cache",
                  ".ruff_cache"}
"""Directories a source tree without git (e.g. CI's copy) holds that are not the repository's own."""


def _tracked(*suffixes: str) -> list[Path]:
    """The repository's files with one of ``suffixes``: those git tracks (and has in its index),
    or, in a copy without git (CI runs in one), every file outside :data:`UNTRACKED_DIRS`."""
    try:
        out = subprocess.run(["git", "ls-files", "--cached"], cwd=ROOT, capture_output=True, text=True,
                             check=True, timeout=30).stdout
        files = [ROOT / line for line in out.splitlines() if line.endswith(suffixes)]
    except (OSError, subprocess.SubprocessError):
        files = [f for f in ROOT.rglob("*") if f.name.endswith(suffixes)
                 and not UNTRACKED_DIRS.intersection(f.relative_to(ROOT).parts)
                 and not any(part.endswith(".egg-info") for part in f.relative_to(ROOT).parts)]
    return [f for f in files if f.is_file()]


def _hits(pattern: re.Pattern[str], files: list[Path]) -> list[str]:
    hits = []
    for f in files:
        for no, line in enumerate(f.read_text(errors="replace").splitlines(), 1):
            if pattern.search(line):
                hits.append(f"{f.relative_to(ROOT)}:{no}: {line.strip()}")
    return hits


def test_the_rules_find_what_they_forbid() -> None:
    """The patterns themselves: each forbidden spelling is caught, its neighbours are not."""
    for bad in ("see .." + SLASH + "shared", "the shared" + SLASH + "seeds papers", "DESIGN" + " §4", "MODEL" + " §3"):
        assert OUTSIDE.search(bad), bad
    for fine in ("docs/model.md, Actuators", "a shared router", "shared-memory transport"):
        assert not OUTSIDE.search(fine), fine
    for bad in ("measured To" + "day", "in an earlier " + "run", "this " + "session's changes", "Re-" + "measured"):
        assert DATED.search(bad), bad
    for fine in ("a run's first tick", "the session's endpoints", "measured at the receiver", "todays"):
        assert not DATED.search(fine), fine
    assert [m.group(1) for m in LINK.finditer("[a](docs/x.md#y), [b](https://z.org), [c](../README.md)")] == [
        "docs/x.md", "https://z.org", "../README.md"]


def test_no_reference_points_outside_the_repository() -> None:
    hits = _hits(OUTSIDE, _tracked(".py", ".md", ".toml"))
    assert not hits, "references outside the repository (point into docs/ instead):\n" + "\n".join(hits)


def test_no_word_dates_itself() -> None:
    hits = _hits(DATED, _tracked(".py", ".md"))
    assert not hits, ("words that date themselves (say what and when in a docs/performance.md table "
                      "instead):\n" + "\n".join(hits))


def test_relative_links_resolve() -> None:
    broken = []
    for f in _tracked(".md"):
        for match in LINK.finditer(f.read_text()):
            target = match.group(1)
            if "://" not in target and not target.startswith("mailto:") and not (f.parent / target).exists():
                broken.append(f"{f.relative_to(ROOT)}: ({target})")
    assert not broken, "links to files that do not exist:\n" + "\n".join(broken)


def test_protocol_page_names_every_key_and_message() -> None:
    from diffmas.bus.keys import Keys
    from diffmas.bus.messages import ALL_TYPES

    text = (ROOT / "docs" / "protocol.md").read_text()
    keys = Keys("R")
    missing = []
    for name, member in inspect.getmembers(Keys):
        if name.startswith("_") or name in ("prefix", "run"):
            continue
        if isinstance(member, property):
            expr = getattr(keys, name)
        elif inspect.isfunction(member) and name in ("agent_tick", "state_v1", "cmd", "beacon", "beacon_cell", "alive", "ready",
                                                     "diag"):
            continue  # parametrised keys: their spelled forms are checked below
        else:
            continue
        rel = expr[len(keys.prefix) + 1:] if expr.startswith(keys.prefix + "/") else expr
        if f"`{rel}`" not in text and f"`diffmas/<run>/{rel}`" not in text:
            missing.append(f"Keys.{name} = {rel}")
    for spelled in ("agent/<id>/tick", "agent/<id>/cmd", "beacon/<cx>/<cy>/<id>", "alive/<role>/<id>",
                    "ready/<role>/<id>/pid<N>", "diag/run"):
        if f"`{spelled}`" not in text:
            missing.append(spelled)
    for cls in ALL_TYPES:
        if f"`{cls.__name__}`" not in text:
            missing.append(f"message type {cls.__name__}")
    assert not missing, "docs/protocol.md does not name:\n" + "\n".join(missing)
