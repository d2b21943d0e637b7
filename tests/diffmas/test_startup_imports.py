"""What `diffmas run` imports before it forks its nodes: every module costs every run.

scipy.spatial alone took ~0.2 s of the 4×4 run's ~1.7 s end to end (bench/bench_run.py)
when the avoidance core imported it at the top; only moving obstacles need it.
"""

from __future__ import annotations

import subprocess
import sys

from conftest import ROOT

HEAVY = ("scipy.spatial", "scipy.sparse", "matplotlib.pyplot", "jsonschema", "hypothesis")


def test_the_command_line_starts_without_heavy_modules():
    code = ("import sys, diffmas.cli, diffmas.assembly, diffmas.node_cmds; "
            f"print([m for m in {HEAVY!r} if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT,
                         env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
