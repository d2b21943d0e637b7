"""The built wheel installs one import package, ``diffmas``, beside a package that owns
``agents``, ``bus``, ``world`` and ``view``, breaks none of it, and runs a scenario.

The wheel is built by ``pip wheel --no-deps`` from a copy of the repository's package
sources (the cores' links into diffmas/ kept as links). The fresh virtual environment
borrows this one's installed dependencies through a path file (a plain path: the
editable install's finder in this environment's site-packages is not loaded there), so
the only diffmas it can import is the wheel's.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from tests.helpers import PAPER, ROOT

pytestmark = [pytest.mark.integration, pytest.mark.timeout(600)]

SOURCES = ("pyproject.toml", "README.md", "diffmas", "bus", "plant", "agents", "recorder", "world", "view")
"""What the wheel is built from."""

RIVAL = {
    "agents/__init__.py": "class Agent:\n    def __init__(self, name):\n        self.name = name\n\n"
                          "    def run(self, task):\n        return f'{self.name} did {task}'\n",
    "bus/__init__.py": "ROUTES = {'a': 'b'}\n",
    "world/__init__.py": "def hello():\n    return 'rival world'\n",
    "view/__init__.py": "VIEW = 'rival view'\n",
    "pyproject.toml": '[build-system]\nrequires = ["setuptools>=68"]\nbuild-backend = "setuptools.build_meta"\n\n'
                      '[project]\nname = "rival-agents"\nversion = "1.0"\n\n'
                      '[tool.setuptools]\npackages = ["agents", "bus", "world", "view"]\n',
}
"""A package of another project that installs the top-level names diffmas once did."""

RIVAL_WORKS = ("from agents import Agent; import bus, world, view; "
               "assert Agent('a').run('x') == 'a did x' and bus.ROUTES == {'a': 'b'}; "
               "assert world.hello() == 'rival world' and view.VIEW == 'rival view'; print('rival ok')")


def _pip(python: Path, *args: str, cwd: Path) -> None:
    r = subprocess.run([str(python), "-m", "pip", "--disable-pip-version-check", "-q", *args], cwd=cwd,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_wheel_is_one_package_and_lives_beside_a_rival(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, symlinks=True, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(path, src / name)
    wheels = tmp_path / "wheels"
    _pip(Path(sys.executable), "wheel", "--no-deps", "-w", str(wheels), ".", cwd=src)
    (wheel,) = wheels.glob("diffmas-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert {n.split("/")[0] for n in names} == {"diffmas", wheel.name.split("-py")[0] + ".dist-info"}
    assert {"diffmas/bus/codec.py", "diffmas/plant/node.py", "diffmas/cli/main.py"} <= set(names)
    top = next(n for n in names if n.endswith("top_level.txt"))
    assert zipfile.ZipFile(wheel).read(top).decode().split() == ["diffmas"]

    rival = tmp_path / "rival"
    for rel, text in RIVAL.items():
        (rival / rel).parent.mkdir(parents=True, exist_ok=True)
        (rival / rel).write_text(text)
    env_dir = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(env_dir)], check=True, timeout=120)
    python = env_dir / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    (site / "borrowed.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    away = tmp_path / "elsewhere"  # no repository on the path: only installed code imports
    away.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}

    def py(code: str) -> str:
        r = subprocess.run([str(python), "-c", code], cwd=away, env=env, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        return r.stdout

    _pip(python, "install", "--no-deps", str(rival), cwd=away)
    assert "rival ok" in py(RIVAL_WORKS)
    _pip(python, "install", "--no-deps", str(wheel), cwd=away)
    assert "rival ok" in py(RIVAL_WORKS)  # installing diffmas broke nothing of the rival's
    where = json.loads(py("import json, diffmas, diffmas.bus.codec, diffmas.plant.node; "
                          "print(json.dumps([diffmas.__file__, diffmas.bus.codec.__file__]))"))
    assert all(str(env_dir) in w for w in where), where

    out = tmp_path / "out"
    r = subprocess.run([str(env_dir / "bin" / "diffmas"), "run", str(PAPER / "grouping-2x2-mobile.toml"),
                        "--set", "duration=1.0", "--out", str(out), "--no-plots", "--quiet"],
                       cwd=away, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["series"]["t"][-1] == pytest.approx(1.0) and (out / "run.mcap").stat().st_size > 0

    _pip(python, "uninstall", "-y", "diffmas", cwd=away)
    assert "rival ok" in py(RIVAL_WORKS)  # and uninstalling it took nothing of the rival's
