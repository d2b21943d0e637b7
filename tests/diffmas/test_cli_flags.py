"""Unknown options: every verb refuses one with exit 2, naming the nearest of its own options.

The verbs and their options are taken from the parser itself (``diffmas.cli.main.build_parser``),
so a verb or an option added later is covered without editing this file.  Refused input
ends :func:`diffmas.cli.main.main.main` the way argparse ends it, with ``SystemExit(2)``, before any
verb runs, so these run in-process; one runs ``python -m diffmas`` for real.
"""

from __future__ import annotations

import argparse

import pytest

from diffmas.cli.main import build_parser, main
from tests.helpers import PAPER, run_cli

SCENARIO = str(PAPER / "grouping-2x2-mobile.toml")


def _verb_parsers() -> dict[str, argparse.ArgumentParser]:
    """Every verb name (aliases included) → its parser, as ``diffmas`` builds them."""
    p = build_parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


VERB_PARSERS = _verb_parsers()


def _options(p: argparse.ArgumentParser) -> list[str]:
    return [s for a in p._actions for s in a.option_strings]


def _misspelt(option: str) -> str:
    """``option`` with a letter of its name dropped (the middle one, or the next letter after it)."""
    start = len(option) - len(option.lstrip("-"))
    i = next(k for k in range(start + (len(option) - start) // 2, len(option)) if option[k].isalpha())
    return option[:i] + option[i + 1:]


def _refused(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    with pytest.raises(SystemExit) as info:
        main(list(argv))
    assert info.value.code == 2  # Exit.BAD_INPUT
    return capsys.readouterr().err


def test_the_parser_has_the_verbs():
    assert {"run", "sweep", "info", "replay", "analyze", "openloop", "record", "replay-agents"} <= set(VERB_PARSERS)


@pytest.mark.parametrize("form", ["FLAG", "FLAG=1"])
@pytest.mark.parametrize("verb", sorted(VERB_PARSERS))
def test_every_verb_names_its_nearest_option(verb, form, capsys):
    """``diffmas VERB --misspelt`` (and ``--misspelt=1``): exit 2, the verb, the bad flag and the
    verb's own option it is nearest to -- before any missing argument is reported (none is
    given here), on the verb's usage, not the top-level one."""
    p = VERB_PARSERS[verb]
    option = max(_options(p), key=len)
    bad = _misspelt(option)
    assert bad not in _options(p)
    err = _refused(capsys, verb, form.replace("FLAG", bad))
    # An alias is refused by the verb it names (diffmas record -> diffmas recorder).
    assert err.splitlines()[-1] == f"{p.prog}: unknown option {bad}; did you mean {option}?", err
    assert err.startswith(f"usage: {p.prog} ") and "VERB" not in err, err


@pytest.mark.parametrize("argv", [[SCENARIO, "--sed", "3"], [SCENARIO, "--sed=3"], ["--sed", "3", SCENARIO],
                                  [SCENARIO, "--seed", "x", "--sed", "3"]])
def test_an_unknown_option_beside_valid_arguments(argv, capsys):
    err = _refused(capsys, "run", *argv)
    assert err.splitlines()[-1] == "diffmas run: unknown option --sed; did you mean --seed?", err


def test_a_prefix_is_refused_with_the_option_it_abbreviates(capsys):
    """No abbreviations (allow_abbrev off, see diffmas.cli._Parser): ``--see`` is not ``--seed``."""
    err = _refused(capsys, "run", SCENARIO, "--see", "3")
    assert err.splitlines()[-1] == "diffmas run: unknown option --see; did you mean --seed?", err


def test_an_option_nothing_is_close_to_gets_no_suggestion(capsys):
    err = _refused(capsys, "info", "x.mcap", "--zzzzzzzz")
    assert err.splitlines()[-1] == \
        "diffmas info: unknown option --zzzzzzzz; none of its options is close (diffmas info --help lists them)"
    assert "did you mean" not in err


def test_a_stray_positional_is_refused_by_the_verb(capsys):
    err = _refused(capsys, "run", SCENARIO, "extra")
    assert err.splitlines()[-1] == "diffmas run: error: unrecognized arguments: extra", err
    assert err.startswith("usage: diffmas run "), err


def test_negative_numbers_and_attached_short_values_are_not_unknown_options(capsys):
    """What argparse takes for a value is not reported as an unknown option: the error is the real one."""
    err = _refused(capsys, "recover", "x.mcap", "-oOUT", "-1")
    assert err.splitlines()[-1] == "diffmas recover: error: unrecognized arguments: -1", err


def test_the_program_refuses_a_misspelt_flag():
    for argv in (["--sed", "3"], ["--sed=3"]):
        r = run_cli("run", "scenarios/paper/grouping-2x2-mobile.toml", *argv, timeout=60)
        assert r.returncode == 2, r.stderr  # Exit.BAD_INPUT
        assert r.stderr.splitlines()[-1] == "diffmas run: unknown option --sed; did you mean --seed?", r.stderr
        assert "Traceback" not in r.stderr and r.stdout == ""
