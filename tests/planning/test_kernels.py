"""The numba kernels on the raw CSR arrays: hand-solved MDPs and kernel-to-kernel identities."""

import numpy as np
import pytest

from pm_birl.mdp import CompiledMDP
from pm_birl.planning import kernels
from pm_birl.testing import dense_optimal_q, dense_transitions, random_mdp


def arrays(mdp):
    return mdp.indptr, mdp.indices, mdp.probs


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
    V, Q, n = kernels.value_iteration(
        *arrays(mdp), R, mdp.action_mask, mdp.terminal, mdp.discount, 1e-12, 100_000, np.zeros(2)
    )
    np.testing.assert_allclose(V, [5.0, 0.0], atol=1e-11)
    np.testing.assert_allclose(Q, [[1.0, 5.0], [0.0, 0.0]], atol=1e-11)
    assert n > 100  # the contraction bound needs many sweeps at discount 0.9
    # with a low discount going is better: Q(0, stay) = 0.5 + 0.3 * 1
    mdp = stay_or_go(0.3)
    V, Q, _ = kernels.value_iteration(
        *arrays(mdp), R, mdp.action_mask, mdp.terminal, mdp.discount, 1e-12, 100_000, np.zeros(2)
    )
    np.testing.assert_allclose(Q, [[1.0, 0.8], [0.0, 0.0]], atol=1e-11)


def test_value_iteration_stopping_rule_bounds_the_error():
    mdp = random_mdp(25, 3, 2, discount=0.95, n_terminal=2, drop_actions=True, rng=3)
    w = np.array([1.0, -2.0])
    R = mdp.features @ w
    Q_ref = dense_optimal_q(mdp, w)
    V_ref = np.where(mdp.terminal, 0.0, Q_ref.max(axis=1))
    for tol in (1e-2, 1e-5, 1e-9):
        V, Q, n = kernels.value_iteration(
            *arrays(mdp),
            R,
            mdp.action_mask,
            mdp.terminal,
            mdp.discount,
            tol,
            1_000_000,
            np.zeros(25),
        )
        assert np.max(np.abs(V - V_ref)) <= tol
        assert n >= 1
    # warm-started at the fix point, one sweep suffices
    _, _, n = kernels.value_iteration(
        *arrays(mdp), R, mdp.action_mask, mdp.terminal, mdp.discount, 1e-9, 1_000_000, V_ref
    )
    assert n == 1
    # discount 0: a single sweep, V = max_a R
    mdp0 = random_mdp(25, 3, 2, discount=0.0, n_terminal=2, drop_actions=True, rng=3)
    V, Q, n = kernels.value_iteration(
        *arrays(mdp0), R, mdp0.action_mask, mdp0.terminal, 0.0, 1e-9, 1_000_000, np.zeros(25)
    )
    assert n == 1
    expected = np.where(mdp0.terminal, 0.0, np.where(mdp0.action_mask, R, -np.inf).max(axis=1))
    np.testing.assert_allclose(V, expected)
    # max_iter caps the sweeps
    _, _, n = kernels.value_iteration(
        *arrays(mdp), R, mdp.action_mask, mdp.terminal, mdp.discount, 1e-12, 3, np.zeros(25)
    )
    assert n == 3


def test_backup_is_one_bellman_step():
    mdp = random_mdp(9, 3, 2, discount=0.8, n_terminal=2, drop_actions=True, rng=1)
    R = mdp.features @ np.array([0.5, 1.5])
    V = np.random.default_rng(0).normal(size=9)
    Q = kernels.backup(*arrays(mdp), R, mdp.action_mask, mdp.terminal, mdp.discount, V)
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
    pi = kernels.greedy(Q, mask, terminal)
    np.testing.assert_array_equal(pi, [1, 1, 0, 1])  # tie -> first; masked 9.0 ignored
    assert kernels.is_greedy(Q, pi, mask, terminal, 0.0)
    assert not kernels.is_greedy(Q, np.array([0, 1, 0, 1]), mask, terminal, 0.0)
    assert kernels.is_greedy(Q, np.array([0, 1, 0, 1]), mask, terminal, 2.5)  # within atol


def test_improve_switches_only_on_a_clear_gain_and_leaves_unavailable_actions():
    Q = np.array([[1.0, 1.0 + 1e-13, 0.5], [0.0, 2.0, 1.0], [0.0, 0.0, 0.0], [0.0, 4.0, 3.0]])
    mask = np.array([[True] * 3, [True] * 3, [True] * 3, [False, True, True]])
    terminal = np.array([False, False, True, False])
    pi = np.array([0, 0, 2, 0])  # state 3 starts on an unavailable slot
    changed = kernels.improve(Q, pi, mask, terminal, 1e-10)
    assert changed == 2
    np.testing.assert_array_equal(pi, [0, 1, 2, 1])  # in place; a 1e-13 gain is a tie
    assert kernels.improve(Q, pi, mask, terminal, 1e-10) == 0


def test_dense_and_gauss_seidel_evaluation_agree_within_tol():
    mdp = random_mdp(40, 3, 4, discount=0.9, n_terminal=3, drop_actions=True, rng=5)
    pi = kernels.greedy(np.where(mdp.action_mask, 0.0, -np.inf), mdp.action_mask, mdp.terminal)
    rhs = mdp.features
    dense = kernels.evaluate_dense(pi, *arrays(mdp), rhs, mdp.terminal, mdp.discount)
    # dense reference of the same linear system
    P = dense_transitions(mdp)[np.arange(40), pi]
    P[mdp.terminal] = 0.0
    b = np.where(mdp.terminal[:, None], 0.0, rhs[np.arange(40), pi])
    np.testing.assert_allclose(dense, np.linalg.solve(np.eye(40) - 0.9 * P, b), atol=1e-12)
    assert np.all(dense[mdp.terminal] == 0.0)
    for tol in (1e-3, 1e-8, 1e-12):
        X, n = kernels.evaluate_iterative(
            pi, *arrays(mdp), rhs, mdp.terminal, mdp.discount, tol, 1_000_000, np.zeros((40, 4))
        )
        assert np.max(np.abs(X - dense)) <= tol
        assert n >= 1
    # the dispatcher picks dense at S <= dense_max_states, Gauss-Seidel above
    X_dense = kernels.evaluate(
        pi, *arrays(mdp), rhs, mdp.terminal, mdp.discount, 40, 1e-3, 1_000_000, np.zeros((40, 4))
    )
    np.testing.assert_array_equal(X_dense, dense)
    X_gs = kernels.evaluate(
        pi, *arrays(mdp), rhs, mdp.terminal, mdp.discount, 39, 1e-3, 1_000_000, np.zeros((40, 4))
    )
    assert 0 < np.max(np.abs(X_gs - dense)) <= 1e-3


@pytest.mark.parametrize("dense_max_states", [1_000, 1])
def test_successor_features_kernel_and_q_from_psi(dense_max_states):
    mdp = random_mdp(15, 3, 3, discount=0.8, n_terminal=2, drop_actions=True, rng=8)
    pi = kernels.greedy(mdp.features[..., 0], mdp.action_mask, mdp.terminal)
    psi = kernels.successor_features(
        pi,
        *arrays(mdp),
        mdp.features,
        mdp.action_mask,
        mdp.terminal,
        mdp.discount,
        dense_max_states,
        1e-13,
        1_000_000,
    )
    # psi(s, a) = phi(s, a) + gamma * sum_s' P(s'|s,a) psi(s', pi(s'))
    P = dense_transitions(mdp)
    psi_pi = psi[np.arange(15), pi]
    rhs = mdp.features + 0.8 * np.einsum("sat,tk->sak", P, psi_pi)
    live = mdp.action_mask & ~mdp.terminal[:, None]
    np.testing.assert_allclose(psi[live], rhs[live], atol=1e-11)
    assert np.all(psi[~live] == 0.0)
    w = np.array([1.0, -1.0, 0.5])
    Q = kernels.q_from_psi(psi, w, mdp.action_mask, mdp.terminal)
    np.testing.assert_allclose(Q[live], (psi @ w)[live])
    assert np.all(np.isneginf(Q[~mdp.action_mask & ~mdp.terminal[:, None]]))
    assert np.all(Q[mdp.terminal] == 0.0)


@pytest.mark.parametrize("dense_max_states", [1_000, 1])
def test_policy_iteration_kernel_repairs_an_invalid_start(dense_max_states):
    mdp = random_mdp(20, 4, 3, discount=0.9, n_terminal=2, drop_actions=True, rng=4)
    w = np.array([0.3, -1.0, 2.0])
    pi0 = np.full(20, -1, dtype=np.int64)  # out of range everywhere: replaced by a valid slot
    pi, psi, Q, n = kernels.policy_iteration(
        w,
        pi0,
        *arrays(mdp),
        mdp.features,
        mdp.action_mask,
        mdp.terminal,
        mdp.discount,
        dense_max_states,
        1e-12,
        1_000_000,
        10_000,
    )
    assert np.all(pi0 == -1)  # not modified in place
    Q_ref = dense_optimal_q(mdp, w)
    live = mdp.action_mask & ~mdp.terminal[:, None]
    np.testing.assert_allclose(Q[live], Q_ref[live], atol=1e-9)
    assert kernels.is_greedy(Q, pi, mdp.action_mask, mdp.terminal, 1e-9)
    np.testing.assert_allclose((psi @ w)[live], Q[live], atol=1e-12)
    assert 1 <= n < 10_000
