"""Test configuration and the package's own shared fixtures.

``--run-slow`` enables the checks marked ``slow``. Fixtures that other projects may reuse
(reference solvers, random worlds, scenes) live in :mod:`pm_birl.testing` instead.
"""

import os
from types import MappingProxyType

import numpy as np
import pytest

# Sampling tests run on 2 cores; keep BLAS from oversubscribing them.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def pytest_addoption(parser):
    parser.addoption(
        "--run-slow", action="store_true", default=False, help="run tests marked slow"
    )


def pytest_collection_modifyitems(config, items):
    if config.getoption("--run-slow"):
        return
    skip_slow = pytest.mark.skip(reason="slow check: run with --run-slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip_slow)


@pytest.fixture(scope="session")
def sample_kw():
    """The keywords every ``pm.sample`` call in the tests shares (read-only).

    No progress bar, to keep the test output readable; and no PyMC convergence checks,
    because they only log and warn, and the tests assert on convergence themselves where it
    matters (``pm_birl.diagnose``, ArviZ). Each call adds its own draws, tune, chains and
    seed.
    """
    return MappingProxyType({"progressbar": False, "compute_convergence_checks": False})


@pytest.fixture
def cold_cache():
    """An empty policy cache on the test's thread, before the test and after it.

    The cache warm-starts policy iteration from the last policy it solved, so at an exact
    tie (``w = 0``, where every policy is optimal) the policy it returns, and the gradient,
    depend on what earlier tests left in it. A test that meets such a point and must not
    depend on the order of the tests asks for this fixture.
    """
    from pm_birl.ops import clear_cache  # here: importing the package stays the tests' choice

    clear_cache()
    yield
    clear_cache()


@pytest.fixture
def no_compilation(monkeypatch):
    """Fail the test if anything compiles or an ``OptimalQ`` node is built.

    For the bad-input tests: a named error must come before any compilation.
    """
    from pytensor.compile import FunctionMaker

    from pm_birl.ops import OptimalQ

    def boom(*args, **kwargs):
        raise AssertionError("compilation started before the input was validated")

    monkeypatch.setattr(FunctionMaker, "__init__", boom)
    monkeypatch.setattr(OptimalQ, "make_node", boom)


@pytest.fixture(scope="session")
def small_timed_graph():
    """A time-expanded graph of a 10 x 10 m scene with one walker (60 vertices): many small
    strongly connected components, for the component planner's tests (planning and ops)."""
    from pm_birl.worlds.navigation import People, Scene, SocialForceModel, build_navigation_graph
    from pm_birl.worlds.navigation.timed import build_timed_graph

    scene = Scene(
        (10.0, 10.0),
        (1.0, 5.0, 0.0),
        (9.0, 5.0),
        people=People(np.array([[5.0, 0.5]]), np.array([np.pi / 2]), np.array([0.7])),
        feature_names=("social", "goal_deviation", "time"),
        crowd=SocialForceModel(),
    )
    nav = build_navigation_graph(scene, rng=0, max_vertices=60, n_initial=40, progressbar=False)
    return build_timed_graph(nav)
