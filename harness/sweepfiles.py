"""The reduced paper sweep of the sweep tests and bench, and how two sweep tables are compared.

Four groupings of the paper's Table III study (1x1 static, 2x2 static, 2x2 mobile, 3x3
mobile), shortened by the sweep's own overrides (``set = ["duration=1.0"]``) so a test
stays within a minute on a loaded two-core machine; the full sweep is the bench's.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from harness.paths import PAPER

REDUCED = """
name = "grouping-reduced"
description = "Four groupings of the paper's study, 1 s of simulated time each."
baseline = "1x1 static"
reference = "table-iii"
{extra}
[[runs]]
label = "1x1 static"
scenario = "{paper}/grouping-1x1-static.toml"
set = [{sets}]

[[runs]]
label = "2x2 static"
scenario = "{paper}/grouping-2x2-static.toml"
set = [{sets}]

[[runs]]
label = "2x2 mobile"
scenario = "{paper}/grouping-2x2-mobile.toml"
set = [{sets}]

[[runs]]
label = "3x3 mobile"
scenario = "{paper}/grouping-3x3-mobile.toml"
set = [{sets}]
"""

SETS = '"duration=1.0"'
NAMES = ["1x1-static", "2x2-static", "2x2-mobile", "3x3-mobile"]


def reduced(tmp: Path, name: str = "reduced.toml", extra: str = "", sets: str = SETS, runs: int = 4,
            paper: Path = PAPER) -> str:
    """The reduced sweep file (its first ``runs`` rows) in ``tmp``."""
    head, *rows = REDUCED.format(paper=paper, extra=extra, sets=sets).split("[[runs]]")
    p = tmp / name
    p.write_text("[[runs]]".join([head, *rows[:runs]]))
    return str(p)


def rows(table: dict[str, Any]) -> dict[str, Any]:
    """table.json rows without what depends on the machine's load (wall times)."""
    return {label: {k: v for k, v in r.items() if k != "wall_s"} for label, r in table["rows"].items()}


def assert_rows_equal(got: dict[str, Any], want: dict[str, Any], tol: float = 1e-9) -> None:
    """Equal keys and values; floats equal to ``tol`` relative (absolute below 1)."""
    assert got.keys() == want.keys()

    def same(a: Any, b: Any, where: str) -> None:
        if isinstance(a, dict):
            assert a.keys() == b.keys(), where
            for k in a:
                same(a[k], b[k], f"{where}.{k}")
        elif isinstance(a, list):
            assert len(a) == len(b), where
            for i, (x, y) in enumerate(zip(a, b)):
                same(x, y, f"{where}[{i}]")
        elif isinstance(a, float) and not isinstance(a, bool):
            assert abs(a - b) <= tol * max(1.0, abs(b)), (where, a, b)
        else:
            assert a == b, (where, a, b)

    same(got, want, "rows")
