"""policy_values: the optimal policy of many rewards and its value, in one compiled call."""

import numpy as np
import pytest

import pm_birl
from pm_birl import planning
from pm_birl.errors import ParameterError


@pytest.fixture(scope="module")
def world():
    return pm_birl.GridWorld(size=5, n_features=3, slip=0.1, discount=0.9, seed=2)


def test_equals_one_solve_and_one_evaluation_per_row(world):
    rng = np.random.default_rng(0)
    # a random walk, like posterior draws, plus independent jumps
    W = np.vstack([np.cumsum(rng.normal(0, 0.1, (30, 3)), axis=0), rng.normal(size=(7, 3))])
    w_eval = np.array([1.0, -0.5, 0.25])
    V, P, steps = planning.policy_values(world, W, w_eval)
    assert V.shape == (37, world.mdp.n_states) and P.shape == V.shape
    for d in range(W.shape[0]):
        pi = planning.policy_iteration(world, W[d]).policy
        np.testing.assert_array_equal(P[d], pi)
        v = planning.policy_evaluation(world, pi, w_eval)
        np.testing.assert_allclose(V[d], v, rtol=1e-10, atol=1e-10)
    assert 0 < steps < 37 * 3  # warm starts: most rows cost no improvement step


def test_large_worlds_use_the_iterative_evaluation(world):
    W = np.random.default_rng(1).normal(size=(4, 3))
    exact, _, _ = planning.policy_values(world, W, W[0])
    iterative, _, _ = planning.policy_values(world, W, W[0], dense_max_states=1, tol=1e-12)
    np.testing.assert_allclose(iterative, exact, atol=1e-9)


@pytest.mark.parametrize(
    ("W", "w_eval", "match"),
    [
        (np.zeros((2, 2)), np.zeros(3), r"`W` must have shape \(n >= 1, 3\)"),
        (np.zeros((0, 3)), np.zeros(3), "`W` must have shape"),
        (np.full((2, 3), np.nan), np.zeros(3), "`W` must be finite"),
        (np.zeros((2, 3)), np.zeros(2), r"`w_eval` must be finite with shape \(3,\)"),
    ],
)
def test_bad_input_is_named(world, W, w_eval, match):
    with pytest.raises(ParameterError, match=match):
        planning.policy_values(world, W, w_eval)


def test_posterior_evd_is_unchanged_by_the_batch(world):
    """posterior_evd through policy_values equals the per-draw loop it replaced."""
    from pm_birl.metrics import posterior_evd
    from pm_birl.metrics.reward import _mean_gap

    rng = np.random.default_rng(3)
    w_true = np.array([1.0, -1.0, 0.5])
    draws = w_true + rng.normal(0, 0.5, (50, 3))
    res = posterior_evd(world, w_true, draws, n_draws=None)
    mdp = world.mdp
    starts = mdp.start_states
    v_opt = planning.policy_evaluation(mdp, planning.optimal_policy(mdp, w_true), w_true)
    loop = [
        _mean_gap(v_opt, planning.policy_evaluation(mdp, planning.optimal_policy(mdp, w), w_true),
                  starts)
        for w in draws
    ]  # fmt: skip
    np.testing.assert_allclose(res.evd, loop, atol=1e-9)
