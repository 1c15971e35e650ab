"""The profile-restricted elimination of the dense evaluation against LAPACK."""

import numpy as np
import pytest

import pm_birl
from pm_birl.planning import evaluation
from pm_birl.testing import dense_transitions, random_mdp


@pytest.mark.parametrize("seed", range(6))
def test_profile_solve_equals_lapack_on_sparse_dominant_matrices(seed):
    """Random sparsity (so that elimination fills in and widens the profile) and rows
    without entries left of the diagonal (multipliers 0, skipped)."""
    rng = np.random.default_rng(seed)
    n, c = int(rng.integers(5, 60)), int(rng.integers(1, 5))
    M = np.where(rng.random((n, n)) < rng.uniform(0.03, 0.3), -rng.random((n, n)), 0.0)
    np.fill_diagonal(M, 0.0)
    M[: n // 4, : n // 4] = np.triu(M[: n // 4, : n // 4])
    np.fill_diagonal(M, np.abs(M).sum(axis=1) + rng.uniform(0.05, 1.0, size=n))
    B = rng.normal(size=(n, c))
    rowmax, colmax = evaluation.matrix_profile(M)
    X = evaluation.profile_solve(M.copy(), B.copy(), np.maximum(rowmax, np.arange(n)),
                                 np.maximum(colmax, np.arange(n)))  # fmt: skip
    np.testing.assert_allclose(X, np.linalg.solve(M, B), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    "mdp",
    [
        pm_birl.GridWorld(size=7, n_features=3, slip=0.3, discount=0.95, seed=4).mdp,
        random_mdp(25, 4, 2, n_terminal=3, drop_actions=True, discount=0.9, rng=7),
    ],
    ids=["grid with slip", "random graph with terminals"],
)
def test_evaluate_dense_solves_the_policy_system(mdp):
    m = mdp.arrays
    S = mdp.n_states
    rng = np.random.default_rng(8)
    P = dense_transitions(mdp)
    live = ~mdp.terminal
    for _ in range(5):
        pi = np.array([rng.choice(np.flatnonzero(row)) if row.any() else 0
                       for row in mdp.action_mask])  # fmt: skip
        pi[mdp.terminal] = 0
        X = evaluation.evaluate_dense(m, pi, mdp.features)
        Ppi = P[np.arange(S), pi] * live[:, None] * live[None, :]
        b = mdp.features[np.arange(S), pi] * live[:, None]
        ref = np.linalg.solve(np.eye(S) - mdp.discount * Ppi, b)
        np.testing.assert_allclose(X, ref, rtol=1e-12, atol=1e-12)
        assert not X[mdp.terminal].any()
