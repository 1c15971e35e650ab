"""``import pm_birl`` is cheap: the facade loads its names on first use (PEP 562).

Checked in fresh interpreters, so that the modules other tests imported do not count. No
timing is asserted here; ``benchmarks/bench_import.py`` measures the import time.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

#: Modules that ``import pm_birl`` must not load: the application layers, plotting, and
#: the heavy libraries (loading them would compile or import seconds of code).
HEAVY = (
    "pm_birl.experiments",
    "pm_birl.plotting",
    "pm_birl.cli",
    "pm_birl.fitting",
    "pm_birl.ops",
    "matplotlib",
    "pymc",
    "pytensor",
    "numba",
)


def _loaded_after(statement: str) -> set[str]:
    """The names in ``sys.modules`` after ``statement`` runs in a fresh interpreter."""
    code = f"import json, sys\n{statement}\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    return set(json.loads(out.strip().splitlines()[-1]))


def test_import_pm_birl_loads_no_layer_above_the_errors():
    loaded = _loaded_after("import pm_birl")
    assert "pm_birl" in loaded and "pm_birl.errors" in loaded
    assert not {m for m in HEAVY if m in loaded}
    assert {m for m in loaded if m.startswith("pm_birl")} == {"pm_birl", "pm_birl.errors"}


def test_a_model_builder_loads_no_experiments_or_plotting():
    loaded = _loaded_after("import pm_birl\npm_birl.boltzmann_model")
    assert "pymc" in loaded and "pm_birl.likelihoods.boltzmann" in loaded
    for name in ("pm_birl.experiments", "pm_birl.plotting", "pm_birl.cli", "matplotlib"):
        assert name not in loaded


def test_loading_the_fitting_api_compiles_no_numba_function():
    code = """
import sys
import pm_birl
pm_birl.boltzmann_model, pm_birl.fit, pm_birl.PolicyWalk, pm_birl.avril
from numba.core.registry import CPUDispatcher
found = compiled = 0
for name, module in list(sys.modules.items()):
    if name.startswith("pm_birl"):
        for value in vars(module).values():
            if isinstance(value, CPUDispatcher):
                found += 1
                compiled += bool(value.signatures)
print(found, compiled)
"""
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    found, compiled = map(int, out.split())
    assert found > 10  # the planner's and PolicyWalk's kernels are loaded ...
    assert compiled == 0  # ... but none is compiled until it is first called


@pytest.mark.parametrize(
    ("name", "home"),
    [
        ("metrics", "pm_birl.metrics"),
        ("GridWorld", "pm_birl.worlds.grid"),
        ("fit", "pm_birl.fitting.fit"),
        ("diagnose", "pm_birl.diagnostics"),
    ],
)
def test_each_public_name_resolves_on_first_use(name, home):
    import importlib

    import pm_birl

    module = importlib.import_module(home)
    expected = module if name == "metrics" else getattr(module, name)
    assert getattr(pm_birl, name) is expected  # the defining module's object, not a copy
    assert name in dir(pm_birl)
