"""The rooms' dependency rule and no import cycle, from the source of every module.

Everything is one import package, ``diffmas``; its rooms are the cores and the
application's subpackages:

    cli  ->  sweeps  ->  execute  ->  report  ->  runs  ->  scenario  ->  the cores
    cores:  plant, agents, recorder  ->  bus  ->  world;   view  ->  recorder

``diffmas.world`` (shared geometry and world models) imports nothing of the project and
only numpy, scipy and the standard library; ``diffmas.bus`` imports only itself and
``world``; the plant, the agents and the recorder never import one another (a shared
concept lives in ``world`` or ``bus``); the live ``view`` serves the recorder's own views;
``diffmas.exits`` (exit statuses) imports nothing of the project.  No module anywhere in
the repository imports a core by its bare folder name (``bus``, ``plant``, ...).  Every
import counts — at module level, inside functions (late imports), and ``__import__`` /
``importlib.import_module`` of a literal name — and the module graph they make has no
cycle (Tarjan's strongly connected components).
"""

from __future__ import annotations

import ast
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent

CORES = ("world", "bus", "plant", "agents", "recorder", "view")
"""The cores: top-level folders of the repository, imported as ``diffmas.<name>``."""

_CORE_ROOMS = {f"diffmas.{c}" for c in CORES}
_SCENARIO = {"diffmas.scenario", "diffmas.exits"} | _CORE_ROOMS
_RUN = {"diffmas.runs"} | _SCENARIO
_REPORT = {"diffmas.report"} | _RUN

MAY_IMPORT: dict[str, set[str]] = {
    "diffmas.world": set(),
    "diffmas.bus": {"diffmas.world"},
    "diffmas.plant": {"diffmas.bus", "diffmas.world"},
    "diffmas.agents": {"diffmas.bus", "diffmas.world"},
    "diffmas.recorder": {"diffmas.bus", "diffmas.world"},
    "diffmas.view": {"diffmas.bus", "diffmas.world", "diffmas.recorder"},
    "diffmas.exits": set(),
    "diffmas.scenario": _SCENARIO,
    "diffmas.runs": _RUN,
    "diffmas.report": _REPORT,
    "diffmas.execute": _REPORT,
    "diffmas.sweeps": {"diffmas.sweeps", "diffmas.execute"} | _REPORT,
    "diffmas.cli": {"diffmas.cli", "diffmas.sweeps", "diffmas.execute", "diffmas.api", "diffmas.recording",
                    "diffmas.controllers", "diffmas.env"} | _REPORT,
    "diffmas.__main__": {"diffmas.cli"},
    "diffmas.api": {"diffmas.recording"} | _REPORT,
    "diffmas.recording": _REPORT,
    "diffmas.controllers": _SCENARIO,
    "diffmas.env": {"diffmas.api", "diffmas.recording"} | _REPORT,
    "diffmas": {"diffmas.api", "diffmas.recording", "diffmas.scenario"},
}
"""Room → the other rooms its modules may import (``diffmas``: the package's own ``__init__``)."""


def room_of(module: str) -> str:
    """``diffmas.runs.launcher`` → ``diffmas.runs``; a module directly in diffmas/ is its own room."""
    return ".".join(module.split(".")[:2])


WORLD_THIRD_PARTY = {"numpy", "scipy"}

@dataclass
class Graph:
    """The project's modules (dotted name → file) and who imports whom."""

    files: dict[str, Path]
    edges: dict[str, set[str]] = field(default_factory=dict)
    """module → the project modules it imports."""
    external: dict[str, set[str]] = field(default_factory=dict)
    """module → the top-level names it imports from outside the project."""


def _module_name(package_dir: Path, root: Path) -> dict[str, Path]:
    """Dotted module name → file, for every module under ``package_dir`` (the cores are
    links inside diffmas/: followed)."""
    out = {}
    for here, dirs, names in os.walk(package_dir, followlinks=True):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for name in sorted(n for n in names if n.endswith(".py")):
            f = Path(here) / name
            parts = list(f.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = f
    return out


def _imported_names(tree: ast.AST, module: str, is_package: bool) -> list[str]:
    """Every dotted name the module imports, anywhere in its body."""
    here = module if is_package else module.rpartition(".")[0]
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names.append(target)
            names += [f"{target}.{a.name}" for a in node.names]  # `from pkg import module`
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            fn = node.func
            called = fn.id if isinstance(fn, ast.Name) else fn.attr if isinstance(fn, ast.Attribute) else ""
            if called in ("__import__", "import_module"):
                names.append(node.args[0].value)
    return names


def build_graph(root: Path) -> Graph:
    """The module graph of ``root``/diffmas (one package; the cores linked inside it)."""
    files = _module_name(root / "diffmas", root)
    g = Graph(files)
    for module, path in files.items():
        tree = ast.parse(path.read_text(), str(path))
        targets, outside = set(), set()
        for name in _imported_names(tree, module, path.name == "__init__.py"):
            top = name.split(".")[0]
            if top != "diffmas":
                if top and top != "__future__":
                    outside.add(top)
                continue
            # The deepest project module the name denotes (`from pkg import function` → pkg).
            while name not in files and "." in name:
                name = name.rpartition(".")[0]
            if name in files and name != module:
                targets.add(name)
        g.edges[module], g.external[module] = targets, outside
    return g


def cycles(edges: dict[str, set[str]]) -> list[frozenset[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[frozenset[str]] = []
    for start in sorted(edges):
        if start in index:
            continue
        work = [(start, iter(sorted(edges[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            v, children = work[-1]
            w = next(children, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(edges.get(w, ())))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = set()
                while True:
                    u = stack.pop()
                    on_stack.discard(u)
                    comp.add(u)
                    if u == v:
                        break
                if len(comp) > 1:
                    found.append(frozenset(comp))
    return found


def rule_breaks(g: Graph) -> list[str]:
    """Every import that breaks the rooms' rule or names a core bare, as 'module -> module' lines."""
    bad = []
    for module, targets in sorted(g.edges.items()):
        pkg = room_of(module)
        allowed = MAY_IMPORT.get(pkg, set()) | {pkg}
        bad += [f"{module} -> {t}" for t in sorted(targets) if room_of(t) not in allowed and t != "diffmas"]
        bad += [f"{module} -> {name} (bare: import diffmas.{name})" for name in sorted(g.external[module] & set(CORES))]
        if pkg == "diffmas.world":
            std = set(sys.stdlib_module_names)
            bad += [f"{module} -> {name} (world: numpy, scipy and the standard library only)"
                    for name in sorted(g.external[module] - std - WORLD_THIRD_PARTY)]
    return bad


def bare_imports(paths: list[Path]) -> list[str]:
    """Every import of a core by its bare folder name in ``paths``, as 'file:line: name'."""
    out = []
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                names = [node.module]
            else:
                continue
            out += [f"{path.relative_to(ROOT)}:{node.lineno}: {n}" for n in names if n.split(".")[0] in CORES]
    return out


@pytest.fixture(scope="module")
def graph() -> Graph:
    return build_graph(ROOT)


def test_every_room_has_a_rule(graph):
    assert {room_of(m) for m in graph.files} == set(MAY_IMPORT)
    with open(ROOT / "pyproject.toml", "rb") as f:
        shipped = tomllib.load(f)["tool"]["setuptools"]["packages"]
    assert {p.split(".")[0] for p in shipped} == {"diffmas"}, "one import package"
    assert {f"diffmas.{c}" for c in CORES} <= set(shipped)


def test_the_rooms_import_only_down_the_rule(graph):
    assert rule_breaks(graph) == []
    # subpackages are scanned, their relative imports resolved
    assert any(m.startswith("diffmas.scenario.config.") and graph.edges[m] for m in graph.files)
    # the scan sees late imports: the run verb imports execute inside its function
    assert "diffmas.execute" in graph.edges["diffmas.cli.run"]
    # and the plant's ground truth takes the tie rule from world, not from the agents
    assert any("diffmas.world.voronoi" in targets for m, targets in graph.edges.items()
               if m.startswith("diffmas.plant."))


def test_nothing_in_the_repository_imports_a_core_by_its_bare_name():
    skip = {".venv", ".git", "__pycache__"}
    paths = [p for p in ROOT.rglob("*.py") if not skip & set(p.relative_to(ROOT).parts)]
    assert len(paths) > 100
    assert bare_imports(paths) == []


def test_no_import_cycle(graph):
    found = cycles(graph.edges)
    assert found == [], "import cycles: " + "; ".join(" <-> ".join(sorted(c)) for c in found)


def test_the_checks_catch_a_peer_import_a_late_cycle_and_a_foreign_world_import(tmp_path):
    """On a made-up project: plant → agents at module level, a cycle closed by an import
    inside a function and one by ``__import__``, world importing a third-party package."""
    files = {
        "diffmas/__init__.py": "",
        "diffmas/plant/__init__.py": "",
        "diffmas/plant/a.py": "from diffmas.agents.b import thing\nfrom bus import codec\n",
        "diffmas/agents/__init__.py": "",
        "diffmas/agents/b.py": "def f():\n    from . import c\n",
        "diffmas/agents/c.py": "import diffmas.agents.b\n",
        "diffmas/world/__init__.py": "",
        "diffmas/world/d.py": "import math\nimport numpy as np\nimport zenoh\n",
        "diffmas/runs/__init__.py": "",
        "diffmas/runs/e.py": "def f():\n    return __import__('diffmas.runs.f')\n",
        "diffmas/runs/f.py": "from .e import f\nfrom diffmas.report.g import h\n",
        "diffmas/report/__init__.py": "",
        "diffmas/report/g.py": "from diffmas.runs.e import f\n",
    }
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    g = build_graph(tmp_path)
    assert rule_breaks(g) == ["diffmas.plant.a -> diffmas.agents.b", "diffmas.plant.a -> bus (bare: import diffmas.bus)",
                              "diffmas.runs.f -> diffmas.report.g",
                              "diffmas.world.d -> zenoh (world: numpy, scipy and the standard library only)"]
    assert set(cycles(g.edges)) == {frozenset({"diffmas.agents.b", "diffmas.agents.c"}),
                                    frozenset({"diffmas.runs.e", "diffmas.runs.f", "diffmas.report.g"})}


def _package_table() -> dict[str, tuple[str, set[str]]]:
    """docs/architecture.md's package table: folder → (import name, rooms it may import)."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    section = text.split("## Packages and what each may import", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| `")]
    out = {}
    for row in rows:
        folder, name, _what, may = (c.strip() for c in row.strip("|").split("|"))
        words = {w.strip() for w in may.split(",")} - {"—"}
        rooms = set()
        for w in words:
            if w == "the cores":
                rooms |= {f"diffmas.{c}" for c in CORES}
            elif w == "every room":
                rooms.add("*")
            else:
                rooms.add(f"diffmas.{w}")
        out[folder.strip("`")] = (name.strip("`"), rooms)
    return out


def test_the_package_table_names_every_room_where_it_is(graph):
    table = _package_table()
    # Every room of the package is a row, no row names what is not there.
    folders = {f"{c}/": f"diffmas.{c}" for c in CORES}
    for entry in sorted((ROOT / "diffmas").iterdir()):
        if entry.name.startswith(("_", ".")) and entry.name != "__main__.py" or entry.name in CORES:
            continue
        if entry.is_dir() and (entry / "__init__.py").exists():
            folders[f"diffmas/{entry.name}/"] = f"diffmas.{entry.name}"
        elif entry.suffix == ".py":
            folders[f"diffmas/{entry.name}"] = f"diffmas.{entry.stem}"
    assert {f: n for f, (n, _) in table.items()} == folders
    for core in CORES:  # the cores' folders are where the package finds them
        assert (ROOT / "diffmas" / core).resolve() == (ROOT / core).resolve(), core
    # What it says each may import is the rule this file checks.
    for folder, (name, may) in table.items():
        want = MAY_IMPORT[name] - {name}
        assert may == want or (may == {"*"} and want >= set(MAY_IMPORT) - {name, "diffmas", "diffmas.__main__"}), \
            (folder, sorted(may), sorted(want))
