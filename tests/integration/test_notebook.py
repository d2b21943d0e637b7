"""The quickstart notebook (examples/notebooks/quickstart.ipynb, docs/python.md) runs top to
bottom in a real Jupyter kernel, and is committed without outputs.

The kernel is this interpreter (``sys.executable -m ipykernel_launcher``), from a kernel
spec written into a temporary directory that the kernel manager alone is told about: the
user's own kernels, Jupyter paths and IPython profile are neither read nor written (the
kernel's IPYTHONDIR, the connection file and its IPC sockets are temporary too). The notebook runs in a
temporary working directory, so what it writes (``out/quickstart/...``) lands there; it
finds the repository from where diffmas is installed.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pytest

from tests.helpers import ROOT

pytestmark = pytest.mark.integration

NOTEBOOK = ROOT / "examples" / "notebooks" / "quickstart.ipynb"
CELL_TIMEOUT_S = 240
"""Wall seconds any one cell may take (the slowest, 18 in-process runs, takes ~10 s alone)."""
KERNEL = "diffmas-test-python"
"""The temporary kernel spec's name (unlike any the user has)."""


def _kernel_manager(tmp: Path):
    """A kernel manager for this interpreter, from a kernel spec only it knows about."""
    from jupyter_client.kernelspec import KernelSpecManager
    from jupyter_client.manager import KernelManager

    specs = tmp / "kernels"
    (specs / KERNEL).mkdir(parents=True)
    (tmp / "ipython").mkdir()
    spec = {"argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
            "display_name": "diffmas tests", "language": "python",
            "env": {"IPYTHONDIR": str(tmp / "ipython"), "MPLBACKEND": "module://matplotlib_inline.backend_inline"}}
    (specs / KERNEL / "kernel.json").write_text(json.dumps(spec))
    connection = tmp / "connection.json"
    # IPC: the kernel's sockets are files beside the connection file, not TCP ports on a shared
    # machine; a Unix socket's path has at most 107 bytes, so a deep temporary directory uses TCP.
    transport = "ipc" if len(str(connection)) < 80 else "tcp"
    return KernelManager(kernel_name=KERNEL, kernel_spec_manager=KernelSpecManager(kernel_dirs=[str(specs)]),
                         connection_file=str(connection), transport=transport)


@pytest.mark.timeout(600)
def test_the_quickstart_notebook_runs_without_errors(tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    pytest.importorskip("pandas")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    work = tmp_path / "work"
    work.mkdir()
    km = _kernel_manager(tmp_path / "jupyter")
    client = nbclient.NotebookClient(nb, km=km, timeout=CELL_TIMEOUT_S, kernel_name=KERNEL,
                                     resources={"metadata": {"path": str(work)}}, allow_errors=False)
    t0 = time.monotonic()
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as exc:
        pytest.fail(f"a cell of {NOTEBOOK.name} raised:\n{str(exc)[-4000:]}")
    finally:
        if km.has_kernel:  # the client leaves a kernel manager it was given running
            km.shutdown_kernel(now=True)
    wall = time.monotonic() - t0
    code = [c for c in nb.cells if c.cell_type == "code"]
    errors = [(i, o) for i, c in enumerate(code) for o in c.outputs if o.output_type == "error"]
    assert not errors, errors
    assert all(c.execution_count is not None for c in code), "a code cell did not run"
    images = sum("image/png" in o.get("data", {}) for c in code for o in c.outputs)
    assert images >= 3, f"{images} figures drawn; the notebook draws P(t), the loss comparison, the commands"
    assert (work / "out" / "quickstart" / "4x4" / "run.mcap").is_file()  # written in the working directory
    assert not (NOTEBOOK.parent / "out").exists()
    print(f"{NOTEBOOK.name}: {wall:.1f} s")


def test_the_committed_notebook_has_no_outputs():
    nbformat = pytest.importorskip("nbformat")
    raw = json.loads(NOTEBOOK.read_text())
    nb = nbformat.reads(json.dumps(raw), as_version=4)
    nbformat.validate(nb)
    for i, cell in enumerate(raw["cells"]):
        if cell["cell_type"] == "code":
            assert cell["outputs"] == [], f"code cell {i} has outputs: strip them before committing"
            assert cell["execution_count"] is None, f"code cell {i} has an execution count"
        assert "execution" not in cell.get("metadata", {}), f"cell {i} carries execution timings"
