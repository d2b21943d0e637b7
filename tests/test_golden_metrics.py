"""Every shipped single-run scenario still yields the metrics it yielded when its golden was written.

A refactor must not change what a run computes. ``tests/golden/metrics.json`` holds, per
scenario, its ``metrics.json`` (minus wall times) thinned by :func:`thin` so the file stays
small: every list longer than :data:`KEEP` items keeps about :data:`KEEP` evenly spaced items
and its last one, so a shifted sample, a changed series or a changed count still shows.

Floats are compared to a relative 1e-9: the runs are deterministic, and what is left is the
last-bit freedom a BLAS kernel has on another CPU. Integers, strings and keys compare exactly.
A change that is *meant* to change the numbers rewrites the golden with
``python tests/test_golden_metrics.py --write`` and says why in its commit.
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))

from conftest import run_cli  # noqa: E402

GOLDEN = ROOT / "tests" / "golden" / "metrics.json"
KEEP = 40
SKIP = ("wall_s",)
SCENARIOS = (
    "paper/grouping-1x1-static", "paper/grouping-2x2-static", "paper/grouping-2x2-mobile",
    "paper/grouping-3x3-static", "paper/grouping-3x3-mobile", "paper/grouping-4x4-static",
    "paper/grouping-4x4-mobile", "paper/grouping-9x9-static", "paper/grouping-9x9-mobile",
    "obstacles/vessel-crossing", "comm/lossy-4x4", "comm/kill-4x4", "comm/range-9x9",
)


def thin(value: Any) -> Any:
    """``value`` with every long list cut to about :data:`KEEP` evenly spaced items plus its last."""
    if isinstance(value, dict):
        return {k: thin(v) for k, v in value.items()}
    if isinstance(value, list):
        if len(value) > KEEP:
            step = math.ceil(len(value) / KEEP)
            value = value[::step] + ([value[-1]] if (len(value) - 1) % step else [])
        return [thin(v) for v in value]
    return value


def reduced(metrics: dict[str, Any]) -> dict[str, Any]:
    return thin({k: v for k, v in metrics.items() if k not in SKIP})


def run_metrics(name: str, out: Path) -> dict[str, Any]:
    r = run_cli("run", str(ROOT / "scenarios" / f"{name}.toml"), "--inprocess", "--no-plots", "--quiet",
                "--out", str(out), timeout=300)
    assert r.returncode == 0, r.stderr
    return reduced(json.loads((out / "metrics.json").read_text()))


def differences(got: Any, want: Any, path: str = "") -> list[str]:
    """Where ``got`` and ``want`` differ, as ``path: got != want`` lines (floats to 1e-9 relative)."""
    if isinstance(want, dict) and isinstance(got, dict):
        out = [f"{path}.{k}: missing" for k in want if k not in got]
        out += [f"{path}.{k}: unexpected" for k in got if k not in want]
        for k in want.keys() & got.keys():
            out += differences(got[k], want[k], f"{path}.{k}")
        return out
    if isinstance(want, list) and isinstance(got, list):
        if len(got) != len(want):
            return [f"{path}: length {len(got)} != {len(want)}"]
        return [d for i, (g, w) in enumerate(zip(got, want)) for d in differences(g, w, f"{path}[{i}]")]
    if isinstance(want, float) and isinstance(got, (int, float)) and not isinstance(got, bool):
        if math.isnan(want) and math.isnan(got):
            return []
        return [] if math.isclose(got, want, rel_tol=1e-9, abs_tol=1e-12) else [f"{path}: {got!r} != {want!r}"]
    return [] if type(got) is type(want) and got == want else [f"{path}: {got!r} != {want!r}"]


@pytest.fixture(scope="module")
def golden() -> dict[str, Any]:
    return json.loads(GOLDEN.read_text())


def test_golden_covers_every_listed_scenario(golden):
    assert sorted(golden) == sorted(SCENARIOS)


@pytest.mark.parametrize("name", SCENARIOS)
def test_scenario_metrics_equal_the_golden(name, golden, tmp_path):
    diff = differences(run_metrics(name, tmp_path), golden[name])
    assert not diff, f"{name}: {len(diff)} differences, first: " + "; ".join(diff[:8])


def test_differences_sees_a_shifted_sample_and_a_renamed_key():
    want = {"a": [1.0, 2.0, 3.0], "n": 3}
    assert differences({"a": [1.0, 2.0, 3.0], "n": 3}, want) == []
    assert differences({"a": [1.0, 3.0, 3.0], "n": 3}, want) == [".a[1]: 3.0 != 2.0"]
    assert differences({"a": [1.0, 2.0, 3.0], "m": 3}, want) == [".n: missing", ".m: unexpected"]
    assert differences({"a": [1.0, 2.0, 3.0], "n": 3.0}, want) == [".n: 3.0 != 3"]


def _write() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        data = {name: run_metrics(name, Path(tmp) / name.replace("/", "-")) for name in SCENARIOS}
    GOLDEN.parent.mkdir(exist_ok=True)
    GOLDEN.write_text(json.dumps(data, sort_keys=True, separators=(",", ":")) + "\n")
    print(f"wrote {GOLDEN} ({GOLDEN.stat().st_size} bytes)")


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python tests/test_golden_metrics.py --write")
    _write()
