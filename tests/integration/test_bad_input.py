"""Bad input exits 2 with the key and value named, and starts nothing."""

from __future__ import annotations

import os

import pytest

from tests.helpers import PAPER, run_cli

pytestmark = pytest.mark.integration

GOOD = PAPER / "grouping-4x4-mobile.toml"


def _bad(tmp_path, *args):
    out = tmp_path / "out"
    proc = run_cli("run", *args, "--out", str(out), timeout=60)
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert not out.exists(), "nothing may be started or written for bad input"
    return proc.stderr


def test_typo_key_names_key_and_suggests(tmp_path):
    f = tmp_path / "typo.toml"
    f.write_text(GOOD.read_text().replace("diffusivity", "difusivity"))
    err = _bad(tmp_path, str(f))
    assert "typo.toml" in err and "plant.difusivity" in err and "plant.diffusivity" in err


def test_wrong_type(tmp_path):
    err = _bad(tmp_path, str(GOOD), "--set", 'agents.kp="fast"')
    assert "agents.kp" in err and "fast" in err


def test_negative_diffusivity(tmp_path):
    err = _bad(tmp_path, str(GOOD), "--set", "plant.diffusivity=-0.01")
    assert "plant.diffusivity" in err and "-0.01" in err


def test_zero_grid(tmp_path):
    err = _bad(tmp_path, str(GOOD), "--set", "agents.grid=0")
    assert "agents.grid" in err and "0" in err


def test_missing_file(tmp_path):
    err = _bad(tmp_path, str(tmp_path / "nope.toml"))
    assert "nope.toml" in err


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads any file; an unreadable path is a directory below")
def test_unreadable_file(tmp_path):
    f = tmp_path / "locked.toml"
    f.write_text(GOOD.read_text())
    f.chmod(0)
    assert "locked.toml" in _bad(tmp_path, str(f))


def test_directory_instead_of_file(tmp_path):
    d = tmp_path / "adir.toml"
    d.mkdir()
    assert "adir.toml" in _bad(tmp_path, str(d))


def test_bad_listen_endpoint(tmp_path):
    assert "--listen" in _bad(tmp_path, str(GOOD), "--listen", "tcp/127.0.0.1")


@pytest.mark.parametrize("extra,named", [
    (("--agents-per-process", "0"), "--agents-per-process 0"),
    (("--agents-per-process", "4", "--inprocess"), "--inprocess"),
    (("--agents-per-process", "4", "--set", "faults.kill=[{agent=3, at=1.0}]"), "faults.kill[0]"),
])
def test_bad_agents_per_process(tmp_path, extra, named):
    err = _bad(tmp_path, str(GOOD), *extra)
    assert named in err and "--agents-per-process" in err
