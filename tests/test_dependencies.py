"""Every third-party module that pm_birl imports is declared in pyproject.toml.

The walk counts every import, the lazy ones inside functions too, and maps each top-level
module to the distribution that installs it (``importlib.metadata.packages_distributions``);
``docs/dependencies.md`` says why each is there.
"""

from __future__ import annotations

import ast
import re
import sys
import tomllib
from importlib.metadata import packages_distributions
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _canonical(name: str) -> str:
    """PEP 503 normalised distribution name."""
    return re.sub(r"[-_.]+", "-", name).lower()


def _declared() -> set[str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return {
        _canonical(re.split(r"[\s<>=!~;\[(]", req, maxsplit=1)[0])
        for req in project["dependencies"]
    }


#: Extras whose distributions pm_birl imports lazily, only when asked (not the dev tools).
RUNTIME_EXTRAS = ("gym",)


def _optional() -> set[str]:
    """Distributions declared in :data:`RUNTIME_EXTRAS` (imported lazily, may be absent)."""
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"].get(
        "optional-dependencies", {}
    )
    return {
        _canonical(re.split(r"[\s<>=!~;\[(]", req, maxsplit=1)[0])
        for name in RUNTIME_EXTRAS
        for req in extras.get(name, [])
    }


def _third_party_imports() -> dict[str, set[str]]:
    """Top-level module -> files of pm_birl that import it (stdlib and pm_birl left out)."""
    found: dict[str, set[str]] = {}
    for path in sorted((ROOT / "pm_birl").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.partition(".")[0]
                if top != "pm_birl" and top not in sys.stdlib_module_names:
                    found.setdefault(top, set()).add(str(path.relative_to(ROOT)))
    return found


def test_the_walk_finds_the_core_imports():
    found = _third_party_imports()
    assert {"numpy", "pymc", "pytensor", "numba", "xarray"} <= set(found)


def test_every_imported_distribution_is_declared():
    distributions = packages_distributions()
    declared = _declared()
    optional = _optional()
    missing = {}
    for module, files in _third_party_imports().items():
        dists = distributions.get(module)
        if _canonical(module) in optional:  # an extra: declared there, maybe not installed
            continue
        assert dists, f"{module} (imported by {sorted(files)}) is not installed"
        if not any(_canonical(d) in declared for d in dists):
            missing[module] = (dists, sorted(files))
    assert not missing, f"imported but not declared in pyproject.toml dependencies: {missing}"


def test_canonical_names():
    assert _canonical("tomli_w") == _canonical("tomli-w") == "tomli-w"
    assert _canonical("arviz_stats") == "arviz-stats"


def test_the_lazy_gymnasium_import_is_declared_as_the_gym_extra():
    assert "gymnasium" in _third_party_imports()  # ControllerGraph.from_gymnasium(env_id)
    assert "gymnasium" in _optional() and "gymnasium" not in _declared()
