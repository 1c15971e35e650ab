"""pm_birl.testing: the random MDP fixture, the dense transitions and the reference solver."""

import numpy as np
import pytest

from pm_birl.mdp import CompiledMDP
from pm_birl.testing import away_from_ties, dense_optimal_q, dense_transitions, random_mdp

ARRAYS = ("indptr", "indices", "probs", "features", "action_mask", "terminal", "start_states")


@pytest.mark.parametrize("kwargs", [{}, {"n_terminal": 3, "drop_actions": True, "successors": 2}])
def test_random_mdp_is_deterministic_per_seed(kwargs):
    a = random_mdp(15, 3, 2, rng=4, **kwargs)
    b = random_mdp(15, 3, 2, rng=np.random.default_rng(4), **kwargs)
    c = random_mdp(15, 3, 2, rng=5, **kwargs)
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.features, c.features)
    assert a.discount == b.discount == 0.9


@pytest.mark.parametrize("seed", range(5))
def test_random_mdp_is_valid_with_the_requested_structure(seed):
    S, A, K, m, T = 20, 4, 3, 3, 4
    mdp = random_mdp(
        S, A, K, successors=m, discount=0.7, n_terminal=T, drop_actions=True, rng=seed
    )
    assert isinstance(mdp, CompiledMDP)
    assert (mdp.n_states, mdp.n_actions, mdp.n_features) == (S, A, K)
    assert mdp.discount == 0.7
    np.testing.assert_array_equal(mdp.terminal, np.arange(S) >= S - T)  # the last T states
    assert mdp.action_mask.any(axis=1).all()  # every state keeps an action
    assert (~mdp.action_mask).any()  # and some are dropped
    counts = np.diff(mdp.indptr).reshape(S, A)
    live = mdp.action_mask & ~mdp.terminal[:, None]
    assert np.all(counts[live] == m) and np.all(counts[~live] == 0)
    for r in np.flatnonzero(live.ravel()):  # m distinct successors per available pair
        assert np.unique(mdp.indices[mdp.indptr[r] : mdp.indptr[r + 1]]).size == m
    assert np.all(mdp.probs > 0)
    np.testing.assert_array_equal(mdp.start_states, np.arange(S - T))


def test_random_mdp_defaults_and_more_successors_than_states():
    mdp = random_mdp(rng=0)
    assert (mdp.n_states, mdp.n_actions, mdp.n_features) == (12, 3, 4)
    assert mdp.action_mask.all() and not mdp.terminal.any()
    small = random_mdp(2, 2, 1, successors=5, rng=0)  # capped at S
    assert np.all(np.diff(small.indptr) == 2)


def test_dense_transitions_match_the_csr_arrays_and_rows_sum_to_one():
    mdp = random_mdp(10, 3, 2, successors=4, n_terminal=2, drop_actions=True, rng=1)
    P = dense_transitions(mdp)
    assert P.shape == (10, 3, 10)
    live = mdp.action_mask & ~mdp.terminal[:, None]
    np.testing.assert_allclose(P.sum(axis=2)[live], 1.0, atol=1e-12)
    assert np.all(P[~live] == 0.0)
    np.testing.assert_array_equal(P.reshape(30, 10), mdp.transition_matrix().toarray())


def test_dense_transitions_add_up_duplicate_successors():
    mdp = CompiledMDP(
        indptr=np.array([0, 2, 3]),
        indices=np.array([1, 1, 0]),
        probs=np.array([0.25, 0.75, 1.0]),
        features=np.zeros((2, 1, 1)),
        discount=0.5,
    )
    np.testing.assert_array_equal(dense_transitions(mdp)[:, 0], [[0.0, 1.0], [1.0, 0.0]])


@pytest.mark.parametrize("seed", range(4))
def test_dense_optimal_q_satisfies_the_bellman_optimality_equation(seed):
    mdp = random_mdp(15, 3, 2, discount=0.9, n_terminal=2, drop_actions=True, rng=seed)
    w = np.random.default_rng(seed).normal(size=2)
    Q = dense_optimal_q(mdp, w)
    V = np.where(mdp.terminal, 0.0, Q.max(axis=1))
    backup = mdp.features @ w + 0.9 * dense_transitions(mdp) @ V
    live = mdp.action_mask & ~mdp.terminal[:, None]
    np.testing.assert_allclose(Q[live], backup[live], atol=1e-10)
    assert np.all(np.isneginf(Q[~mdp.action_mask & ~mdp.terminal[:, None]]))
    assert np.all(Q[mdp.terminal] == 0.0)
    # a plain value-iteration loop, sharing nothing with the function, agrees
    P = dense_transitions(mdp)
    R = np.where(live, mdp.features @ w, -np.inf)
    U = np.zeros(15)
    for _ in range(400):
        U = np.where(mdp.terminal, 0.0, (R + 0.9 * P @ U).max(axis=1))
    np.testing.assert_allclose(V, U, atol=1e-10)


def two_action_mdp(gap):
    """One state, two self-loop actions whose rewards differ by ``gap``."""
    return CompiledMDP(
        indptr=np.array([0, 1, 2]),
        indices=np.array([0, 0]),
        probs=np.ones(2),
        features=np.array([[[1.0], [1.0 + gap]]]),
        discount=0.5,
    )


def test_away_from_ties():
    # Q = R + 0.5 * V, so the Q gap equals the reward gap
    assert not away_from_ties(two_action_mdp(0.0), [1.0])  # an exact tie
    assert not away_from_ties(two_action_mdp(1e-6), [1.0])
    assert away_from_ties(two_action_mdp(1e-3), [1.0])
    assert not away_from_ties(two_action_mdp(1e-3), [1.0], margin=1e-2)
    assert away_from_ties(two_action_mdp(-1e-3), [1.0])  # either action may be the best
    assert not away_from_ties(two_action_mdp(1.0), [0.0])  # w = 0 ties everything
    # states with a single available action never count as ties
    single = random_mdp(6, 1, 2, rng=0)
    assert away_from_ties(single, [0.0, 0.0])
    # random continuous features are generically away from ties
    mdp = random_mdp(20, 3, 3, rng=2)
    assert away_from_ties(mdp, np.array([1.0, -0.5, 2.0]), margin=1e-6)


def test_disk_scene_is_a_small_navigation_scene():
    from pm_birl.testing import DiskScene

    scene = DiskScene()
    assert scene.is_free([[1.0, 1.0], [5.0, 5.0], [-1.0, 2.0]]).tolist() == [True, False, False]
    assert DiskScene(wall=True).is_free([[5.2, 9.5]]).tolist() == [False]
    pts = scene.sample_free(50, rng=0)
    assert pts.shape == (50, 2) and scene.is_free(pts).all()
    path = np.column_stack([np.linspace(1, 3, 11), np.ones(11), np.zeros(11)])
    proximity, time = scene.path_features(path, 0.1)
    assert time == pytest.approx(1.0)  # 10 steps of 0.1 s
    assert 0.0 < proximity < 1.0


def test_tie_free_weights_are_seeded_and_away_from_ties():
    from pm_birl.testing import tie_free_weights

    mdp = random_mdp(10, 3, 3, n_terminal=1, drop_actions=True, rng=5)
    ws = tie_free_weights(mdp, 4, rng=7, scale=2.0, margin=1e-3)
    assert len(ws) == 4 and all(away_from_ties(mdp, w, margin=1e-3) for w in ws)
    again = tie_free_weights(mdp, 4, rng=7, scale=2.0, margin=1e-3)
    np.testing.assert_array_equal(np.array(ws), np.array(again))


def test_branching_graph_has_two_routes_to_its_goal():
    from pm_birl.testing import branching_graph

    mdp = branching_graph().mdp
    assert (mdp.n_states, mdp.n_actions, mdp.n_features) == (6, 2, 2)
    assert mdp.terminal.tolist() == [False] * 5 + [True]
    assert mdp.action_mask[0].all() and not mdp.action_mask[2, 1]
