"""The packages' dependency rule and no import cycle, from the source of every module.

    diffmas  ->  plant, agents, recorder  ->  bus, world
    diffmas  ->  view  ->  recorder

``world`` (shared geometry and world models) imports nothing of the project and only
numpy, scipy and the standard library; ``bus`` imports only itself and ``world``; the
plant, the agents and the recorder never import one another (a shared concept lives in
``world`` or ``bus``); the live ``view`` serves the recorder's own views.  Every import counts — at module level, inside functions
(late imports), and ``__import__`` / ``importlib.import_module`` of a literal name — and
the module graph they make has no cycle (Tarjan's strongly connected components).
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent

MAY_IMPORT: dict[str, set[str]] = {
    "world": set(),
    "bus": {"world"},
    "plant": {"bus", "world"},
    "agents": {"bus", "world"},
    "recorder": {"bus", "world"},
    "view": {"bus", "world", "recorder"},
    "diffmas": {"bus", "world", "plant", "agents", "recorder", "view"},
}
"""Package → the other project packages its modules may import."""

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
    out = {}
    for f in sorted(package_dir.rglob("*.py")):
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


def build_graph(root: Path, packages: list[str]) -> Graph:
    files: dict[str, Path] = {}
    for p in packages:
        files |= _module_name(root / p, root)
    g = Graph(files)
    for module, path in files.items():
        tree = ast.parse(path.read_text(), str(path))
        targets, outside = set(), set()
        for name in _imported_names(tree, module, path.name == "__init__.py"):
            top = name.split(".")[0]
            if top not in packages:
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
    """Every import that breaks the package rule, as 'module -> module' lines."""
    bad = []
    for module, targets in sorted(g.edges.items()):
        pkg = module.split(".")[0]
        allowed = MAY_IMPORT.get(pkg, set()) | {pkg}
        bad += [f"{module} -> {t}" for t in sorted(targets) if t.split(".")[0] not in allowed]
        if pkg == "world":
            std = set(sys.stdlib_module_names)
            bad += [f"{module} -> {name} (world: numpy, scipy and the standard library only)"
                    for name in sorted(g.external[module] - std - WORLD_THIRD_PARTY)]
    return bad


def _packages() -> list[str]:
    """The top-level packages pyproject.toml ships (subpackages are scanned with theirs)."""
    with open(ROOT / "pyproject.toml", "rb") as f:
        listed = tomllib.load(f)["tool"]["setuptools"]["packages"]
    return sorted({p.split(".")[0] for p in listed})


@pytest.fixture(scope="module")
def graph() -> Graph:
    return build_graph(ROOT, _packages())


def test_every_package_has_a_rule():
    assert set(_packages()) == set(MAY_IMPORT)


def test_the_packages_import_only_down_the_rule(graph):
    assert rule_breaks(graph) == []
    # subpackages are scanned, their relative imports resolved
    assert any(m.startswith("diffmas.config.") and graph.edges[m] for m in graph.files)
    # the scan sees late imports: run_cmd imports execute inside its verb function
    assert "diffmas.execute" in graph.edges["diffmas.run_cmd"]
    # and the plant's ground truth takes the tie rule from world, not from the agents
    assert any("world.voronoi" in targets for m, targets in graph.edges.items() if m.startswith("plant."))


def test_no_import_cycle(graph):
    found = cycles(graph.edges)
    assert found == [], "import cycles: " + "; ".join(" <-> ".join(sorted(c)) for c in found)


def test_the_checks_catch_a_peer_import_a_late_cycle_and_a_foreign_world_import(tmp_path):
    """On a made-up project: plant → agents at module level, a cycle closed by an import
    inside a function and one by ``__import__``, world importing a third-party package."""
    files = {
        "plant/__init__.py": "",
        "plant/a.py": "from agents.b import thing\n",
        "agents/__init__.py": "",
        "agents/b.py": "def f():\n    from . import c\n",
        "agents/c.py": "import agents.b\n",
        "world/__init__.py": "",
        "world/d.py": "import math\nimport numpy as np\nimport zenoh\n",
        "diffmas/__init__.py": "",
        "diffmas/e.py": "def f():\n    return __import__('diffmas.f')\n",
        "diffmas/f.py": "from .e import f\n",
    }
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    g = build_graph(tmp_path, ["plant", "agents", "world", "diffmas"])
    assert rule_breaks(g) == ["plant.a -> agents.b",
                              "world.d -> zenoh (world: numpy, scipy and the standard library only)"]
    assert set(cycles(g.edges)) == {frozenset({"agents.b", "agents.c"}), frozenset({"diffmas.e", "diffmas.f"})}
