"""Every verb returns :class:`diffmas.exits.Exit`: the exit statuses are one enum (a contract).

Typed ``-> Exit`` (which mypy then holds them to) and no ``return 0`` / ``return 1`` left in
the command line's code: a bare int would be a status outside the enum's names.
"""

from __future__ import annotations

import argparse
import ast
import inspect
import typing
from pathlib import Path

import pytest

import diffmas.cli
from diffmas.cli import main as cli_main
from diffmas.cli import server
from diffmas.cli.verbs import as_exit, guard
from diffmas.exits import BadInput, Exit

CLI = Path(diffmas.cli.__file__).parent


def verb_funcs() -> dict[str, typing.Callable[..., object]]:
    """Verb name (aliases included) → the ``func`` its subparser sets, from the full parser."""
    parser = cli_main.build_parser()
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    assert len(subs) == 1
    return {name: sub.get_default("func") for name, sub in subs[0].choices.items()}


def test_the_parser_has_every_verb():
    funcs = verb_funcs()
    names = {v.name for v in cli_main.VERBS} | {a for v in cli_main.VERBS for a in v.aliases}
    assert set(funcs) == names
    assert all(callable(f) for f in funcs.values()), [n for n, f in funcs.items() if not callable(f)]


@pytest.mark.parametrize("verb", [v.name for v in cli_main.VERBS])
def test_a_verb_is_guarded_and_typed_to_return_exit(verb):
    func = verb_funcs()[verb]
    inner = inspect.unwrap(func)
    assert inner is not func, f"{verb}: {func.__qualname__} is not wrapped by guard"
    for f in (func, inner):
        assert typing.get_type_hints(f)["return"] is Exit, f"{verb}: {f.__module__}.{f.__qualname__}"


def test_the_entry_points_return_exit():
    for f in (cli_main.main, server.serve, server._child):
        assert typing.get_type_hints(f)["return"] is Exit, f.__qualname__


def _int_returns(path: Path) -> list[str]:
    """``FILE:LINE`` of each ``return N`` (an int literal, ``-N`` included; not a bool) in ``path``."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if not isinstance(node, ast.Return) or node.value is None:
            continue
        value = node.value
        if isinstance(value, ast.UnaryOp) and isinstance(value.op, (ast.USub, ast.UAdd)):
            value = value.operand
        if isinstance(value, ast.Constant) and isinstance(value.value, int) and not isinstance(value.value, bool):
            found.append(f"{path.name}:{node.lineno}")
    return found


def test_no_bare_int_is_returned_in_the_command_line():
    files = sorted(CLI.glob("*.py"))
    assert len(files) > 10
    assert [hit for f in files for hit in _int_returns(f)] == []


def test_the_ast_check_sees_a_bare_int(tmp_path):
    f = tmp_path / "bad.py"
    f.write_text("def a():\n    return 0\n\ndef b():\n    return -1\n\ndef c():\n    return True\n\n"
                 "def d():\n    return Exit.OK\n")
    assert _int_returns(f) == ["bad.py:2", "bad.py:5"]


def test_no_function_of_the_command_line_is_typed_to_return_a_bare_status():
    """A ``main`` (a verb's) typed ``-> int`` would let a bare status through mypy."""
    for f in sorted(CLI.glob("*.py")):
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.FunctionDef) and any(
                    isinstance(d, ast.Name) and d.id == "guard" for d in node.decorator_list):
                assert isinstance(node.returns, ast.Name) and node.returns.id == "Exit", f"{f.name}:{node.lineno}"


def test_guard_returns_exit_members(capsys):
    def refused(args: argparse.Namespace) -> Exit:
        raise BadInput("--x 3: no")

    def legacy(args: argparse.Namespace) -> Exit:
        return 1  # type: ignore[return-value]  # a status from an untyped library

    args = argparse.Namespace(verb="test")
    assert guard(refused)(args) is Exit.BAD_INPUT
    assert "diffmas test: --x 3: no" in capsys.readouterr().err
    assert guard(legacy)(args) is Exit.FAIL
    assert guard(lambda a: Exit.LOST)(args) is Exit.LOST


def test_as_exit():
    assert as_exit(0) is Exit.OK and as_exit(1) is Exit.FAIL and as_exit(3) is Exit.LOST
    assert as_exit(Exit.INTERRUPTED) is Exit.INTERRUPTED
    assert as_exit(7) is Exit.FAIL and as_exit(-9) is Exit.FAIL
