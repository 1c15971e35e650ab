"""The numba kernels on one MDPArrays tuple: hand-solved MDPs and kernel-to-kernel identities."""

import numpy as np
import pytest

import pm_birl
from pm_birl.mdp import CompiledMDP, MDPArrays
from pm_birl.planning import kernels
from pm_birl.planning.kernels import SolverSettings
from pm_birl.testing import dense_optimal_q, dense_transitions, random_mdp


def settings(
    dense_max_states=256, tol=1e-10, max_iter=1_000_000, max_policy_iter=10_000, solver=0
):
    return SolverSettings(dense_max_states, tol, max_iter, max_policy_iter, solver)


def masks_only(mask, terminal):
    """An MDPArrays with the given masks and no transitions (for the policy kernels)."""
    S, A = mask.shape
    return MDPArrays(
        np.zeros(S * A + 1, np.int64), np.zeros(0, np.int64), np.zeros(0),
        np.zeros((S, A, 1)), mask, terminal, 0.0,
    )  # fmt: skip


def stay_or_go(discount=0.9):
    """State 0: action 0 goes to the terminal state 1 with reward 1, action 1 stays with 0.5.

    Staying forever is worth ``0.5 / (1 - discount)``, so for discount 0.9
    ``V*(0) = 5``, ``Q*(0, go) = 1`` and ``Q*(0, stay) = 0.5 + 0.9 * 5 = 5``.
    """
    features = np.zeros((2, 2, 1))
    features[0, 0, 0], features[0, 1, 0] = 1.0, 0.5
    return CompiledMDP(
        indptr=np.array([0, 1, 2, 2, 2]),
        indices=np.array([1, 0]),
        probs=np.array([1.0, 1.0]),
        features=features,
        discount=discount,
        terminal=np.array([False, True]),
    )


def test_value_iteration_solves_the_stay_or_go_mdp():
    mdp = stay_or_go(0.9)
    R = mdp.features @ np.ones(1)
    V, Q, n = kernels.value_iteration(mdp.arrays, R, 1e-12, 100_000, np.zeros(2))
    np.testing.assert_allclose(V, [5.0, 0.0], atol=1e-11)
    np.testing.assert_allclose(Q, [[1.0, 5.0], [0.0, 0.0]], atol=1e-11)
    assert n > 100  # the contraction bound needs many sweeps at discount 0.9
    # with a low discount going is better: Q(0, stay) = 0.5 + 0.3 * 1
    mdp = stay_or_go(0.3)
    V, Q, _ = kernels.value_iteration(mdp.arrays, R, 1e-12, 100_000, np.zeros(2))
    np.testing.assert_allclose(Q, [[1.0, 0.8], [0.0, 0.0]], atol=1e-11)


def test_value_iteration_stopping_rule_bounds_the_error():
    mdp = random_mdp(25, 3, 2, discount=0.95, n_terminal=2, drop_actions=True, rng=3)
    w = np.array([1.0, -2.0])
    R = mdp.features @ w
    Q_ref = dense_optimal_q(mdp, w)
    V_ref = np.where(mdp.terminal, 0.0, Q_ref.max(axis=1))
    for tol in (1e-2, 1e-5, 1e-9):
        V, Q, n = kernels.value_iteration(mdp.arrays, R, tol, 1_000_000, np.zeros(25))
        assert np.max(np.abs(V - V_ref)) <= tol
        assert n >= 1
    # warm-started at the fix point, one sweep suffices
    _, _, n = kernels.value_iteration(mdp.arrays, R, 1e-9, 1_000_000, V_ref)
    assert n == 1
    # discount 0: a single sweep, V = max_a R
    mdp0 = random_mdp(25, 3, 2, discount=0.0, n_terminal=2, drop_actions=True, rng=3)
    V, Q, n = kernels.value_iteration(mdp0.arrays, R, 1e-9, 1_000_000, np.zeros(25))
    assert n == 1
    expected = np.where(mdp0.terminal, 0.0, np.where(mdp0.action_mask, R, -np.inf).max(axis=1))
    np.testing.assert_allclose(V, expected)
    # max_iter caps the sweeps
    _, _, n = kernels.value_iteration(mdp.arrays, R, 1e-12, 3, np.zeros(25))
    assert n == 3


def test_backup_is_one_bellman_step():
    mdp = random_mdp(9, 3, 2, discount=0.8, n_terminal=2, drop_actions=True, rng=1)
    R = mdp.features @ np.array([0.5, 1.5])
    V = np.random.default_rng(0).normal(size=9)
    Q = kernels.backup(mdp.arrays, R, V)
    expected = R + 0.8 * dense_transitions(mdp) @ V
    live = mdp.action_mask & ~mdp.terminal[:, None]
    np.testing.assert_allclose(Q[live], expected[live], rtol=1e-13)
    assert np.all(np.isneginf(Q[~mdp.action_mask & ~mdp.terminal[:, None]]))
    assert np.all(Q[mdp.terminal] == 0.0)


def test_greedy_takes_the_first_available_maximiser():
    Q = np.array([[1.0, 3.0, 3.0], [9.0, 2.0, 1.0], [0.0, 0.0, 0.0], [-np.inf, -5.0, -np.inf]])
    mask = np.array(
        [[True, True, True], [False, True, True], [True, True, True], [False, True, False]]
    )
    terminal = np.array([False, False, True, False])
    m = masks_only(mask, terminal)
    pi = kernels.greedy(m, Q)
    np.testing.assert_array_equal(pi, [1, 1, 0, 1])  # tie -> first; masked 9.0 ignored
    assert kernels.is_greedy(m, Q, pi, 0.0)
    assert not kernels.is_greedy(m, Q, np.array([0, 1, 0, 1]), 0.0)
    assert kernels.is_greedy(m, Q, np.array([0, 1, 0, 1]), 2.5)  # within atol


def test_improve_switches_only_on_a_clear_gain_and_leaves_unavailable_actions():
    Q = np.array([[1.0, 1.0 + 1e-13, 0.5], [0.0, 2.0, 1.0], [0.0, 0.0, 0.0], [0.0, 4.0, 3.0]])
    mask = np.array([[True] * 3, [True] * 3, [True] * 3, [False, True, True]])
    terminal = np.array([False, False, True, False])
    pi = np.array([0, 0, 2, 0])  # state 3 starts on an unavailable slot
    m = masks_only(mask, terminal)
    changed = kernels.improve(m, Q, pi, 1e-10)
    assert changed == 2
    np.testing.assert_array_equal(pi, [0, 1, 2, 1])  # in place; a 1e-13 gain is a tie
    assert kernels.improve(m, Q, pi, 1e-10) == 0


def test_dense_and_gauss_seidel_evaluation_agree_within_tol():
    mdp = random_mdp(40, 3, 4, discount=0.9, n_terminal=3, drop_actions=True, rng=5)
    m = mdp.arrays
    pi = kernels.greedy(m, np.where(mdp.action_mask, 0.0, -np.inf))
    rhs = mdp.features
    dense = kernels.evaluate_dense(m, pi, rhs)
    # dense reference of the same linear system
    P = dense_transitions(mdp)[np.arange(40), pi]
    P[mdp.terminal] = 0.0
    b = np.where(mdp.terminal[:, None], 0.0, rhs[np.arange(40), pi])
    np.testing.assert_allclose(dense, np.linalg.solve(np.eye(40) - 0.9 * P, b), atol=1e-12)
    assert np.all(dense[mdp.terminal] == 0.0)
    for tol in (1e-3, 1e-8, 1e-12):
        X, n = kernels.evaluate_iterative(m, pi, rhs, tol, 1_000_000, np.zeros((40, 4)))
        assert np.max(np.abs(X - dense)) <= tol
        assert n >= 1
    # the dispatcher picks dense at S <= dense_max_states; above, the cost model picks the
    # envelope's direct solve for this small world, and Gauss-Seidel runs when asked for
    X_dense = kernels.evaluate(m, pi, rhs, settings(40, 1e-3), np.zeros((40, 4)))
    np.testing.assert_array_equal(X_dense, dense)
    assert kernels.choose_solver(m, pi, rhs, settings(39, 1e-3)) == kernels.DIRECT
    X_auto = kernels.evaluate(m, pi, rhs, settings(39, 1e-3), np.zeros((40, 4)))
    np.testing.assert_allclose(X_auto, dense, rtol=0, atol=1e-12)
    gs = settings(39, 1e-3, solver=kernels.GAUSS_SEIDEL)
    assert kernels.choose_solver(m, pi, rhs, gs) == kernels.GAUSS_SEIDEL
    X_gs = kernels.evaluate(m, pi, rhs, gs, np.zeros((40, 4)))
    assert 0 < np.max(np.abs(X_gs - dense)) <= 1e-3


@pytest.mark.parametrize("dense_max_states", [1_000, 1])
def test_successor_features_kernel_and_q_from_psi(dense_max_states):
    mdp = random_mdp(15, 3, 3, discount=0.8, n_terminal=2, drop_actions=True, rng=8)
    pi = kernels.greedy(mdp.arrays, mdp.features[..., 0])
    psi = kernels.successor_features(mdp.arrays, pi, settings(dense_max_states, 1e-13))
    # psi(s, a) = phi(s, a) + gamma * sum_s' P(s'|s,a) psi(s', pi(s'))
    P = dense_transitions(mdp)
    psi_pi = psi[np.arange(15), pi]
    rhs = mdp.features + 0.8 * np.einsum("sat,tk->sak", P, psi_pi)
    live = mdp.action_mask & ~mdp.terminal[:, None]
    np.testing.assert_allclose(psi[live], rhs[live], atol=1e-11)
    assert np.all(psi[~live] == 0.0)
    w = np.array([1.0, -1.0, 0.5])
    Q = kernels.q_from_psi(mdp.arrays, psi, w)
    np.testing.assert_allclose(Q[live], (psi @ w)[live])
    assert np.all(np.isneginf(Q[~mdp.action_mask & ~mdp.terminal[:, None]]))
    assert np.all(Q[mdp.terminal] == 0.0)


@pytest.mark.parametrize("dense_max_states", [1_000, 1])
def test_policy_iteration_kernel_repairs_an_invalid_start(dense_max_states):
    mdp = random_mdp(20, 4, 3, discount=0.9, n_terminal=2, drop_actions=True, rng=4)
    w = np.array([0.3, -1.0, 2.0])
    pi0 = np.full(20, -1, dtype=np.int64)  # out of range everywhere: replaced by a valid slot
    pi, psi, Q, n = kernels.policy_iteration(mdp.arrays, w, pi0, settings(dense_max_states, 1e-12))
    assert np.all(pi0 == -1)  # not modified in place
    Q_ref = dense_optimal_q(mdp, w)
    live = mdp.action_mask & ~mdp.terminal[:, None]
    np.testing.assert_allclose(Q[live], Q_ref[live], atol=1e-9)
    assert kernels.is_greedy(mdp.arrays, Q, pi, 1e-9)
    np.testing.assert_allclose((psi @ w)[live], Q[live], atol=1e-12)
    assert 1 <= n < 10_000


# --- warm start -------------------------------------------------------------------------------
def test_warm_start_uses_the_new_weights_and_matches_the_planner():
    """Q^pi is taken at the new w: the cheap path and the re-solve both give Q*(w')."""
    world = pm_birl.GridWorld(size=5, n_features=3, slip=0.1, seed=2)
    mdp = world.mdp
    m, st = mdp.arrays, settings()
    rng = np.random.default_rng(3)
    delta = 0.25
    n_resolved = n_cheap = 0
    live = ~mdp.terminal
    for _ in range(60):
        w = rng.integers(-4, 5, size=3) * delta
        pi, psi, _, _ = kernels.policy_iteration(m, w, np.zeros(mdp.n_states, np.int64), st)
        k = rng.integers(3)
        w_new = w.copy()
        w_new[k] += delta * rng.choice([-1, 1])
        pi1, _, Q1, steps = kernels.warm_start(m, w_new, pi, psi, st)
        resolved = steps > 0
        Q_ref = pm_birl.optimal_q(mdp, w_new)
        np.testing.assert_allclose(Q1[mdp.action_mask], Q_ref[mdp.action_mask], atol=1e-9)
        # pi1 is optimal at the new w (ties allowed) and matches optimal_policy off ties
        V_ref = Q_ref.max(axis=1)
        assert np.all(Q_ref[np.arange(mdp.n_states), pi1][live] >= V_ref[live] - 1e-9)
        ref_pi = pm_birl.optimal_policy(mdp, w_new)
        gaps = np.sort(np.where(mdp.action_mask, Q_ref, -np.inf), axis=1)
        untied = live & (gaps[:, -1] - gaps[:, -2] > 1e-8)
        np.testing.assert_array_equal(pi1[untied], ref_pi[untied])
        # a re-solve happens exactly when the old policy is no longer optimal
        old_is_optimal = np.all(Q_ref[np.arange(mdp.n_states), pi][live] >= V_ref[live] - 1e-9)
        assert resolved != old_is_optimal
        if not resolved:
            # the cheap path keeps the policy off ties, and hands the same array back unless
            # the canonical choice among tied actions (kernels.canonical) changed it
            np.testing.assert_array_equal(pi1[untied], pi[untied])
            assert (pi1 is pi) == np.array_equal(pi1, pi)
        n_resolved += resolved
        n_cheap += not resolved
    assert n_resolved >= 5 and n_cheap >= 5  # both paths were exercised


def test_warm_start_ties_within_the_one_tie_tolerance():
    """A gain below ``tie_tolerance`` keeps the policy; the iterative solver's ``tol`` counts.

    State 0 goes (feature 0) to the terminal state 1 or stays (feature 1). Under "go",
    ``Q(0, go) = w0`` and ``Q(0, stay) = w1 + 0.5 w0``: with ``w = (1, 0.5 + 5e-4)``
    staying gains 5e-4, a tie for the Gauss-Seidel evaluation at ``tol = 1e-3`` but a
    clear gain for the exact one.
    """
    features = np.zeros((2, 2, 2))
    features[0, 0, 0] = features[0, 1, 1] = 1.0
    mdp = CompiledMDP(
        indptr=np.array([0, 1, 2, 2, 2]),
        indices=np.array([1, 0]),
        probs=np.array([1.0, 1.0]),
        features=features,
        discount=0.5,
        terminal=np.array([False, True]),
    )
    go = np.zeros(2, np.int64)
    w = np.array([1.0, 0.5 + 5e-4])
    for dense_max, expect_steps in ((1, 0), (256, 1)):
        st = settings(dense_max, 1e-3)
        psi = kernels.successor_features(mdp.arrays, go, st)
        Q = kernels.q_from_psi(mdp.arrays, psi, w)
        assert Q[0, 1] - Q[0, 0] == pytest.approx(5e-4)
        pi, _, _, steps = kernels.warm_start(mdp.arrays, w, go, psi, st)
        assert (steps > 0) == (expect_steps > 0)
        assert pi[0] == (0 if expect_steps == 0 else 1)
