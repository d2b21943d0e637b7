"""The in-process run never loads Zenoh's native extension.

The in-memory bus matches key expressions in pure Python (:mod:`diffmas.bus.keyexpr`),
so the bus interface, the in-process runner and a whole ``run --inprocess`` (and every
unit test built on them) work without ``zenoh``.  Each probe runs in a fresh interpreter:
this one has imported zenoh long ago.
"""

from __future__ import annotations

import subprocess
import sys

from tests.helpers import PAPER, ROOT

PROBE = """
import sys
{code}
print(sorted(m for m in sys.modules if m.split('.')[0] == 'zenoh'))
"""


def zenoh_after(code: str) -> list[str]:
    """The zenoh modules loaded once ``code`` has run in a fresh interpreter."""
    out = subprocess.run([sys.executable, "-c", PROBE.format(code=code)], capture_output=True, text=True,
                         timeout=120, cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr
    return eval(out.stdout.strip().splitlines()[-1])


def test_the_bus_interface_and_the_memory_bus_load_no_zenoh():
    assert zenoh_after("import diffmas.bus.transport, diffmas.bus.keyexpr") == []


def test_an_inprocess_run_loads_no_zenoh():
    scenario = PAPER / "grouping-1x1-static.toml"
    code = (
        "import diffmas.bus.transport, diffmas.runs.inprocess\n"
        "from diffmas.runs.assembly import assemble\n"
        "from diffmas.runs.inprocess import run_inprocess\n"
        "from diffmas.scenario.root import load_scenario\n"
        f"result = run_inprocess(assemble(load_scenario({str(scenario)!r}, ['duration=0.2'])))\n"
        "assert result.complete and len(result.P) > 1, result\n"
    )
    assert zenoh_after(code) == []
