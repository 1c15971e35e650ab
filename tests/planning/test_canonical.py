"""The canonical optimal policy: Q* depends on ``w`` alone, not on where the solve started.

Which of several tied actions an optimal policy takes changes ``Q*`` only by rounding, yet
NUTS turns a last-bit difference into different draws; before the canonical choice, the
same seed gave different draws on 1 and 2 threads (the per-thread cache's warm starts).
"""

import numpy as np
import pytest

import pm_birl
from pm_birl.mdp import CompiledMDP
from pm_birl.ops import clear_cache
from pm_birl.planning import kernels
from pm_birl.planning.kernels import SolverSettings

SETTINGS = SolverSettings(256, 1e-12, 1_000_000, 10_000)


def tied_world():
    """State 0 has two actions to the same terminal state with the same reward (a tie)."""
    features = np.zeros((2, 2, 1))
    features[0, :, 0] = 1.0
    return CompiledMDP(
        indptr=np.array([0, 1, 2, 2, 2]),
        indices=np.array([1, 1]),
        probs=np.array([1.0, 1.0]),
        features=features,
        discount=0.9,
        terminal=np.array([False, True]),
    )


def test_tied_actions_resolve_to_the_lowest_index_whatever_the_start():
    m = tied_world().arrays
    w = np.array([1.0])
    for start in (np.array([0, 0]), np.array([1, 0])):
        pi, psi, Q, _ = kernels.policy_iteration(m, w, start, SETTINGS)
        assert pi[0] == 0
        assert Q[0, 0] == Q[0, 1] == 1.0
    # a warm start from the other tied action (greedy, so no solve) is made canonical too
    pi1, psi1, _, _ = kernels.policy_iteration(m, w, np.array([0, 0]), SETTINGS)
    other = np.array([1, 0])
    pi2, psi2, Q2, steps = kernels.warm_start(m, w, other, psi1, SETTINGS)
    assert steps == 0 and pi2[0] == 0
    np.testing.assert_array_equal(psi2, psi1)


def test_canonical_keeps_a_canonical_policy_and_its_arrays():
    m = tied_world().arrays
    w = np.array([1.0])
    pi, psi, Q, _ = kernels.policy_iteration(m, w, np.array([0, 0]), SETTINGS)
    out = kernels.canonical(m, w, pi, psi, Q, SETTINGS)
    assert out[0] is pi and out[1] is psi and out[2] is Q


@pytest.fixture(scope="module")
def grid():
    world = pm_birl.GridWorld(size=5, n_features=2, seed=0)
    demos = pm_birl.demonstrate(world, [1.0, -1.0], coverage=0.5, rng=1)
    return world, demos


def test_logp_is_bitwise_the_same_after_any_earlier_point(grid, cold_cache):
    """A grid world has many exact ties (symmetric moves); logp and gradient at a point are
    the same to the bit from a cold cache and after the cache moved through another point."""
    world, demos = grid
    model = pm_birl.boltzmann_model(world, demos)
    logp, dlogp = model.compile_logp(), model.compile_dlogp()
    ws = np.random.default_rng(0).normal(size=(60, 2))
    for prev, cur in zip(ws[:-1], ws[1:], strict=True):
        clear_cache()
        cold = logp({"w": cur}), dlogp({"w": cur})
        clear_cache()
        logp({"w": prev})
        dlogp({"w": prev})
        warm = logp({"w": cur}), dlogp({"w": cur})
        assert cold[0] == warm[0]
        np.testing.assert_array_equal(cold[1], warm[1])


def test_nuts_draws_do_not_depend_on_the_threads(grid):
    """One seed, the same draws on 1 and 2 threads (nutpie runs chains as threads, each
    with its own policy cache)."""
    nutpie = pytest.importorskip("nutpie")
    world, demos = grid
    compiled = nutpie.compile_pymc_model(pm_birl.boltzmann_model(world, demos))
    draws = [
        nutpie.sample(
            compiled, draws=100, tune=100, chains=4, cores=cores, seed=7,
            progress_bar=False, save_warmup=False,
        )["posterior"]["w"].values
        for cores in (1, 2)
    ]  # fmt: skip
    np.testing.assert_array_equal(draws[0], draws[1])
