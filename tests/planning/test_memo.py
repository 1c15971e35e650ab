"""The memo of evaluated policies (dense worlds): a look-up instead of a solve, the same bits.

:func:`~pm_birl.planning.kernels.memo_warm_start` must return bitwise what
:func:`~pm_birl.planning.kernels.warm_start` returns, from any memo content of the same
world, and :func:`~pm_birl.planning.kernels.memo_evaluate` bitwise what a dense solve gives.
"""

import numpy as np
import pytest

import pm_birl
from pm_birl.planning import evaluation, kernels
from pm_birl.planning.kernels import SolverSettings
from pm_birl.testing import random_mdp

SETTINGS = SolverSettings(256, 1e-12, 1_000_000, 10_000)


def empty_memo(mdp, n):
    S, A, K = mdp.features.shape
    return np.zeros((n, 2 + S)), np.zeros((n, S, A, K))


def dense_psi(m, pi):
    return evaluation.lift(m, evaluation.evaluate_dense(m, pi, m.features), m.features)


WORLDS = {
    "grid 6x6, slip 0.2": lambda: (
        pm_birl.GridWorld(size=6, n_features=3, slip=0.2, discount=0.95, seed=2).mdp
    ),
    "random graph, terminals, missing actions": lambda: random_mdp(
        20, 4, 3, n_terminal=3, drop_actions=True, discount=0.9, rng=11
    ),
    "random graph, 5 successors": lambda: random_mdp(15, 3, 2, successors=5, rng=12),
}


@pytest.mark.parametrize("name", list(WORLDS))
@pytest.mark.parametrize("n_memo", [2, 5, 64])
def test_memo_warm_start_is_bitwise_warm_start_along_a_random_walk(name, n_memo):
    mdp = WORLDS[name]()
    m = mdp.arrays
    S, K = mdp.n_states, mdp.n_features
    meta, mpsi = empty_memo(mdp, n_memo)
    rng = np.random.default_rng(3)
    w = rng.normal(size=K)
    pi, psi, _, _ = kernels.policy_iteration(m, w, np.zeros(S, np.int64), SETTINGS)
    found = solved = misses = 0
    for step in range(300):
        # small steps (few states change), large ones, and returns to earlier points
        scale = (0.02, 0.1, 1.0)[step % 3]
        w = w + rng.normal(scale=scale, size=K) if step % 7 else -w
        ref = kernels.warm_start(m, w, pi, psi, SETTINGS)
        out = kernels.memo_warm_start(m, w, pi, psi, SETTINGS, meta, mpsi)
        for a, b in zip(ref, out[:4], strict=True):
            np.testing.assert_array_equal(a, b)
        assert out[4] + out[5] >= out[3]  # every improvement step evaluated once, or more
        found, solved, misses = found + out[5], solved + out[4], misses + (out[3] > 0)
        pi, psi = out[0].copy(), out[1].copy()
    assert misses > 20 and found > 0 and solved > 0
    # every memoised policy holds the successor features a dense solve gives it
    for j in range(n_memo):
        if meta[j, 0] != 0.0:
            pij = meta[j, 2:].astype(np.int64)
            assert meta[j, 1] == kernels.policy_hash(pij)
            np.testing.assert_array_equal(mpsi[j], dense_psi(m, pij))


def test_memo_evaluate_finds_a_stored_policy_and_replaces_the_least_recent():
    mdp = WORLDS["random graph, terminals, missing actions"]()
    m = mdp.arrays
    meta, mpsi = empty_memo(mdp, 3)
    rng = np.random.default_rng(4)
    pols = []
    for _ in range(4):
        pi, _, _, _ = kernels.policy_iteration(
            m, rng.normal(size=mdp.n_features), np.zeros(mdp.n_states, np.int64), SETTINGS
        )
        pols.append(pi)
    assert len({p.tobytes() for p in pols}) == 4
    for p in pols[:3]:
        psi, found = kernels.memo_evaluate(m, p, SETTINGS, meta, mpsi)
        assert not found
        np.testing.assert_array_equal(psi, dense_psi(m, p))
    psi, found = kernels.memo_evaluate(m, pols[0], SETTINGS, meta, mpsi)  # pols[0]: most recent
    assert found
    np.testing.assert_array_equal(psi, dense_psi(m, pols[0]))
    kernels.memo_evaluate(m, pols[3], SETTINGS, meta, mpsi)  # replaces pols[1], the oldest
    held = {meta[j, 2:].astype(np.int64).tobytes() for j in range(3)}
    assert held == {pols[i].tobytes() for i in (0, 2, 3)}
    # a policy that differs in one state only is not taken for a stored one
    other = pols[0].copy()
    s = int(np.flatnonzero(mdp.action_mask.sum(axis=1) > 1 & ~mdp.terminal)[0])
    other[s] = int(np.flatnonzero(mdp.action_mask[s] & (np.arange(mdp.n_actions) != other[s]))[0])
    psi, found = kernels.memo_evaluate(m, other, SETTINGS, meta, mpsi)
    assert not found
    np.testing.assert_array_equal(psi, dense_psi(m, other))


def test_policy_hash_is_exact_as_a_float():
    rng = np.random.default_rng(5)
    for _ in range(20):
        pi = rng.integers(0, 10, size=256)
        h = kernels.policy_hash(pi)
        assert 0 <= h < 2**52 and float(h) == h
    assert kernels.policy_hash(np.array([0, 1])) != kernels.policy_hash(np.array([1, 0]))
