"""A small sweep file for the sweep's tests: three runs of 1 s (1x1 static, 2x2 static and mobile)."""

from __future__ import annotations

from pathlib import Path

from tests.helpers import PAPER


def sweep_file(tmp_path: Path, body: str, name: str = "s.toml") -> str:
    """A sweep file in tmp_path whose relative scenario paths point at scenarios/paper/."""
    p = tmp_path / name
    text = body.replace("@PAPER@", str(PAPER))
    p.write_text(text)
    return str(p)


SMALL = """
name = "small"
baseline = "1x1 static"
scenario = "@PAPER@/grouping-2x2-mobile.toml"
{extra}
[[runs]]
label = "1x1 static"
scenario = "@PAPER@/grouping-1x1-static.toml"
set = ["duration=1.0", "recorder.enabled=false"]

[[runs]]
label = "2x2 static"
set = ["duration=1.0", "agents.mobile=false", "recorder.enabled=false"]

[[runs]]
label = "2x2 mobile"
set = ["duration=1.0", "recorder.enabled=false"]
"""


def small(tmp_path: Path, extra: str = "", name: str = "s.toml") -> str:
    return sweep_file(tmp_path, SMALL.replace("{extra}", extra), name)
