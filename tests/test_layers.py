"""Layers import downward only: no import circle among adafuse modules, no ImportError guard around our own.

Every import is counted, also those inside functions (a circle through a lazy import is still a circle: the two
modules cannot be understood, tested or moved apart). ``graphlib`` (standard library) finds the circles.
"""

import ast
import graphlib
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"


def _modules() -> dict[str, Path]:
    mods = {}
    for path in (SRC / "adafuse").rglob("*.py"):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        mods[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return mods


def _owner(name: str, mods: dict[str, Path]) -> str | None:
    """The module that defines ``name`` (a module, or a name inside a module or package)."""
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name or None


def _imports(module: str, path: Path, mods: dict[str, Path]) -> set[str]:
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            names = [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        found |= {_owner(n, mods) for n in names if n.startswith("adafuse")}
    return found - {None, module}


def import_graph() -> dict[str, set[str]]:
    """module -> the adafuse modules it imports (anywhere in the file)."""
    mods = _modules()
    return {m: _imports(m, p, mods) for m, p in mods.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    try:
        graphlib.TopologicalSorter(graph).prepare()
    except graphlib.CycleError as e:
        return e.args[1]
    return None


def test_the_checker_finds_a_circle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) is not None
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    mods = {"adafuse.x": Path("x.py"), "adafuse.y": Path("y.py")}
    assert _owner("adafuse.x.some_function", mods) == "adafuse.x"


def test_the_graph_sees_imports_inside_functions(tmp_path):
    p = tmp_path / "m.py"
    p.write_text("def f():\n    from adafuse.b import g\n    from . import c\n")
    mods = {"adafuse.m": p, "adafuse.b": p, "adafuse.c": p}
    assert _imports("adafuse.m", p, mods) == {"adafuse.b", "adafuse.c"}


def test_no_import_circle_among_adafuse_modules():
    graph = import_graph()
    assert len(graph) > 50 and sum(map(len, graph.values())) > 100  # the walk really found the package
    cycle = find_cycle(graph)
    assert cycle is None, " -> ".join(cycle)


@pytest.mark.parametrize("path", sorted(_modules().values()), ids=lambda p: str(p.relative_to(SRC)))
def test_no_import_error_guard_around_our_own_modules(path):
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.Try):
            continue
        guarded = {h for h in node.handlers for n in ast.walk(h.type or ast.Name("")) if
                   isinstance(n, ast.Name) and n.id in ("ImportError", "ModuleNotFoundError")}
        if not guarded:
            continue
        own = [n for stmt in node.body for n in ast.walk(stmt) if isinstance(n, (ast.Import, ast.ImportFrom))
               and (getattr(n, "level", 0) or any(a.name.startswith("adafuse") for a in n.names)
                    or (getattr(n, "module", "") or "").startswith("adafuse"))]
        assert not own, f"{path.name}:{own[0].lineno} guards an import of our own package with except ImportError"
