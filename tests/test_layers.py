"""The package's layers: each folder imports only from the layers below it, and no circle.

Every import counts, the lazy ones inside functions too. For the layers, ``if
TYPE_CHECKING:`` blocks do not count (they never run); for circles they do, so that no two
modules name each other even for annotations. ``docs/design.md`` draws the same table.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "pm_birl"

#: Layer of each top-level module or folder of pm_birl, lowest first. A module may import
#: from its own layer entry (its own folder) and from entries of a strictly lower layer.
LAYERS = {
    "errors": 0,
    "_validation": 1,
    "_numba_cache": 1,
    "_progress": 1,
    "_blas": 1,
    "mdp": 2,
    "planning": 3,
    "ops": 4,
    "worlds": 4,
    "data": 5,
    "priors": 6,
    "likelihoods": 7,
    "diagnostics": 8,
    "fitting": 9,
    "metrics": 10,
    "plotting": 10,
    "experiments": 11,
    "calibration": 12,
    "cli": 13,
    "testing": 12,
}


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(path: Path, *, type_checking: bool = False) -> set[str]:
    """The pm_birl modules that ``path`` imports (absolute names); those under ``if
    TYPE_CHECKING:`` only with ``type_checking``."""
    tree = ast.parse(path.read_text())
    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node) and not type_checking:
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("pm_birl"))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module or ""
            if target.startswith("pm_birl"):
                found.add(target)
                found.update(f"{target}.{a.name}" for a in node.names)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


def _graph(*, type_checking: bool = False) -> dict[str, set[str]]:
    files = {_module_name(p): p for p in ROOT.rglob("*.py")}
    graph = {}
    for name, path in files.items():
        deps = set()
        for target in _imports(path, type_checking=type_checking):
            while target and target not in files:
                target = target.rpartition(".")[0]
            if target and target != name and not target.startswith(name + "."):
                deps.add(target)
        graph[name] = deps
    return graph


def _entry(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def test_every_module_has_a_layer():
    missing = sorted({e for m in _graph() if (e := _entry(m)) is not None and e not in LAYERS})
    assert not missing, f"give these modules a layer in LAYERS and docs/design.md: {missing}"


def test_no_module_imports_from_a_layer_above_it():
    wrong = []
    for module, deps in _graph().items():
        src = _entry(module)
        if src is None:  # pm_birl/__init__.py, the facade, imports lazily from every layer
            continue
        for dep in deps:
            dst = _entry(dep)
            if dst is None or dst == src:
                continue
            if LAYERS[dst] >= LAYERS[src]:
                wrong.append(f"{module} (layer {LAYERS[src]}) imports {dep} (layer {LAYERS[dst]})")
    assert not wrong, "\n".join(sorted(wrong))


def test_no_import_circle():
    graph = _graph(type_checking=True)
    state: dict[str, int] = {}
    stack: list[str] = []

    def dfs(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for dep in sorted(graph.get(node, ())):
            if state.get(dep) == 1:
                return stack[stack.index(dep) :] + [dep]
            if dep not in state and (cycle := dfs(dep)):
                return cycle
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := dfs(node)):
            pytest.fail("import circle: " + " -> ".join(cycle))


def test_the_checker_sees_a_violation(tmp_path):
    """The walker finds lazy imports and resolves relative ones (so the checks can fail)."""
    pkg = tmp_path / "pm_birl" / "worlds"
    pkg.mkdir(parents=True)
    mod = pkg / "thing.py"
    mod.write_text(
        "from typing import TYPE_CHECKING\n"
        "def f():\n    from pm_birl.fitting.fit import fit\n"
        "from ..data import demonstrations\n"
        "if TYPE_CHECKING:\n    from pm_birl.experiments import cards\n"
    )
    global ROOT
    saved, ROOT = ROOT, tmp_path / "pm_birl"
    try:
        found = _imports(mod)
        annotated = _imports(mod, type_checking=True)
    finally:
        ROOT = saved
    assert "pm_birl.fitting.fit" in found
    assert "pm_birl.data.demonstrations" in found
    assert not any(name.startswith("pm_birl.experiments") for name in found)
    assert "pm_birl.experiments.cards" in annotated
