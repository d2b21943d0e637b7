"""A recording whose controller does not import here: ``openloop`` refuses it in one line
(exit 2), ``analyze`` and ``replay`` need no controller and work (exit 0).

The recording is made by a real, short run of a controller module that lives in a temporary
directory put on the run's PYTHONPATH only; the verbs then run without that directory, as
on a machine the module was never copied to.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from diffmas.bus.zconfig import free_port
from tests.helpers import PAPER, run_cli

pytestmark = pytest.mark.integration

MODULE = "diffmas_test_vanishing_controller"
"""The controller's module: importable while the run records, not afterwards."""

CONTROLLER = '''
from diffmas.agents.controller import Action


class Still:
    def decide(self, obs):
        return Action(accel=(0.0, 0.0), spray=1.0)


def make(params, info):
    return Still()
'''


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """run.mcap of a 0.5 s 2x2 run whose robots run ``MODULE:make``."""
    tmp = tmp_path_factory.mktemp("controller-import")
    (tmp / "modules").mkdir()
    (tmp / "modules" / f"{MODULE}.py").write_text(CONTROLLER)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PYTHONPATH", str(tmp / "modules") + os.pathsep + os.environ.get("PYTHONPATH", ""))
        r = run_cli("run", str(PAPER / "grouping-2x2-mobile.toml"), "--set", "duration=0.5",
                    "--set", f'agents.controller="{MODULE}:make"', "--out", str(tmp / "run"), "--no-plots",
                    "--quiet", timeout=120)
        assert r.returncode == 0, r.stderr
        # The controller does import where it was recorded: the refusal below is the import's.
        ok = run_cli("openloop", str(tmp / "run" / "run.mcap"), timeout=60)
        assert ok.returncode == 0, ok.stderr
    return tmp / "run" / "run.mcap"


def test_the_recording_names_the_controller_and_it_does_not_import_here(recording):
    r = run_cli("info", "--json", str(recording), timeout=60)
    assert r.returncode == 0, r.stderr
    assert f"{MODULE}:make" in r.stdout
    assert not any(Path(p, f"{MODULE}.py").exists() for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p)


def test_openloop_refuses_it_in_one_line(recording):
    r = run_cli("openloop", str(recording), timeout=60)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    line = lines[0]
    assert line.startswith(f"diffmas openloop: {recording} (diffmas.run metadata): "), line
    assert f"agents.controller = '{MODULE}:make'" in line, line
    assert f"cannot import '{MODULE}': ModuleNotFoundError: No module named '{MODULE}'" in line, line


def test_analyze_needs_no_controller(recording, tmp_path):
    r = run_cli("analyze", str(recording), "--out", str(tmp_path), "--no-plots", "--quiet", timeout=120)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    assert json.loads((tmp_path / "metrics.json").read_text())["scenario"] == "grouping-2x2-mobile"


def test_replay_needs_no_controller(recording):
    r = run_cli("replay", str(recording), "--listen", f"tcp/127.0.0.1:{free_port()}", "--rate", "0",
                "--wait", "0", "--linger", "0", "--no-keys", timeout=60)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    assert "replayed " in r.stderr, r.stderr
