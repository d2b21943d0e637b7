"""The verb pattern (diffmas/cli/verbs.py, diffmas/cli/main.py): exit statuses, bad input, shared arguments.

Bad input is refused before anything starts (no Zenoh session, no process), so these run
in-process through ``diffmas.cli.main.main``; the messages name the option or file, the key
and the value.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys

import pytest

from diffmas.bus.keys import DEFAULT_RUN_ID
from diffmas.cli.main import VERBS, build_parser, main
from diffmas.cli.verbs import guard
from diffmas.exits import BadInput, Exit
from tests.helpers import PAPER, ROOT

SCENARIO = str(PAPER / "grouping-2x2-mobile.toml")


@pytest.fixture(autouse=True)
def _keep_signal_handlers():
    """main() installs its SIGINT/SIGTERM handlers; give pytest its own back."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for s, h in saved.items():
        signal.signal(s, h)


def _bad(capsys, *argv: str) -> str:
    assert main(list(argv)) == Exit.BAD_INPUT == 2
    return capsys.readouterr().err


def test_exit_statuses_are_the_contract():
    assert [int(e) for e in Exit] == [0, 1, 2, 3, 130, 141]


def test_a_reader_that_goes_away_ends_the_verb_quietly_with_141():
    """``diffmas info --json RUN | head -c 10``: standard output's pipe closes under the
    verb; it exits 141 without a traceback (as a SIGPIPE-ended tool would)."""
    recording = ROOT / "tests" / "recorder" / "data" / "lossy-2x2-62eb73b.mcap"
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before the first write
    try:
        r = subprocess.run([sys.executable, "-m", "diffmas", "info", "--json", str(recording)], cwd=ROOT,
                           stdout=write_end, stderr=subprocess.PIPE, text=True, timeout=60)
    finally:
        os.close(write_end)
    assert r.returncode == Exit.OUTPUT_CLOSED == 141, r.stderr
    assert "Traceback" not in r.stderr and "BrokenPipe" not in r.stderr, r.stderr


@pytest.mark.parametrize("argv", [[], ["nonsense"], ["run"], ["run", SCENARIO, "--seed", "x"], ["info"]])
def test_argument_errors_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert "diffmas" in capsys.readouterr().err


def test_every_verb_with_a_run_id_has_the_same_default():
    with_run_id = []
    for v in VERBS:
        p = build_parser(only=v.name)
        actions = {a.dest: a for sp in p._subparsers._group_actions for a in sp.choices[v.name]._actions}  # type: ignore[union-attr]
        if "run_id" in actions:
            with_run_id.append(v.name)
            assert actions["run_id"].default == DEFAULT_RUN_ID, v.name
            assert f"default: {DEFAULT_RUN_ID}" in actions["run_id"].help, v.name
    assert with_run_id == ["run", "router", "plant", "agent", "recorder", "view"]


def test_set_and_seed_are_the_same_option_everywhere():
    for verb, argv in (("run", [SCENARIO]), ("plant", [SCENARIO]), ("agent", [SCENARIO, "--id", "0"])):
        args = build_parser(only=verb).parse_args([verb, *argv, "--set", "agents.kp=4", "--set", "seed=2",
                                                   "--seed", "5"])
        assert args.overrides == ["agents.kp=4", "seed=2"] and args.seed == 5, verb
    args = build_parser(only="openloop").parse_args(["openloop", "x.mcap", "--set", "agents.kp=4"])
    assert args.overrides == ["agents.kp=4"]


def test_bad_scenario_names_file_key_and_value(tmp_path, capsys):
    err = _bad(capsys, "run", SCENARIO, "--set", "plant.dt=-1", "--out", str(tmp_path / "o"))
    assert err.startswith("diffmas run: --set: plant.dt = -1: must be > 0 (s)")
    for verb in (["plant", SCENARIO], ["agent", SCENARIO, "--id", "0"]):
        err = _bad(capsys, *verb, "--set", "agents.kpp=1")
        assert err.startswith(f"diffmas {verb[0]}: --set: unknown key agents.kpp; did you mean agents.kp?"), err
    assert not (tmp_path / "o").exists()


def test_bad_bus_arguments_name_the_option(capsys):
    assert "diffmas run: --run-id:" in _bad(capsys, "run", SCENARIO, "--run-id", "a/b")
    assert "diffmas run: --listen:" in _bad(capsys, "run", SCENARIO, "--listen", "nonsense")
    assert "diffmas router: --listen:" in _bad(capsys, "router", "--listen", "nonsense")
    assert "diffmas plant: --connect:" in _bad(capsys, "plant", SCENARIO, "--connect", "nonsense")
    assert "diffmas agent: --zenoh-config" in _bad(capsys, "agent", SCENARIO, "--id", "0", "--zenoh-config",
                                                    "/nonexistent.json5")
    assert "diffmas agent: --id 9: the scenario has agents 0..3" in _bad(capsys, "agent", SCENARIO, "--id", "9")
    assert "diffmas replay: give --connect or --listen, not both" in _bad(
        capsys, "replay", "x.mcap", "--connect", "tcp/127.0.0.1:7447", "--listen", "tcp/127.0.0.1:7448")
    err = _bad(capsys, "recorder", "-o", "x.mcap", "--compression", "brotli")
    assert "diffmas recorder: --compression 'brotli': expected one of zstd, lz4, none" in err


def test_bad_recordings_and_outputs_exit_2(tmp_path, capsys):
    missing = str(tmp_path / "missing.mcap")
    for verb in (["info", missing], ["analyze", missing], ["openloop", missing], ["replay", missing]):
        assert f"diffmas {verb[0]}: " in _bad(capsys, *verb), verb
    (tmp_path / "file").write_text("")
    err = _bad(capsys, "run", SCENARIO, "--out", str(tmp_path / "file"))
    assert f"diffmas run: --out {tmp_path / 'file'}: exists and is not a directory" in err
    assert "diffmas replay: --rate -1.0: must be ≥ 0" in _bad(capsys, "replay", missing, "--rate", "-1")
    assert "diffmas openloop: --tol -1.0: must be ≥ 0" in _bad(capsys, "openloop", missing, "--tol", "-1")
    assert "the output must not be the input file" in _bad(capsys, "recover", str(tmp_path / "file"), "-o",
                                                             str(tmp_path / "file"))


def test_the_guard_turns_only_bad_input_into_exit_2(capsys):
    @guard
    def refuses(args: argparse.Namespace) -> int:
        raise BadInput("--x 3: must be even")

    @guard
    def breaks(args: argparse.Namespace) -> int:
        raise RuntimeError("a bug")

    assert refuses(argparse.Namespace(verb="v")) == 2
    assert capsys.readouterr().err == "diffmas v: --x 3: must be even\n"
    with pytest.raises(RuntimeError):
        breaks(argparse.Namespace(verb="v"))


def test_sensitivity_refuses_an_unknown_alternative_naming_the_known(capsys):
    err = _bad(capsys, "sensitivity", "--only", "nosuch")
    assert "diffmas sensitivity: --only: unknown alternative(s) nosuch (known: " in err and "euler" in err, err
