"""Preferences (validation, feature counts, views), rollouts() and rank_by_return()."""

import logging

import numpy as np
import pytest
import xarray as xr

import pm_birl
from pm_birl.data.preferences import TIE_RTOL, Preferences, rank_by_return, rollouts
from pm_birl.errors import DemonstrationError, ParameterError, PMBirlError
from pm_birl.planning import boltzmann_policy, optimal_policy, optimal_q
from pm_birl.testing import dense_transitions, random_mdp


def grid(slip=0.0, goals=None, size=4, seed=0):
    return pm_birl.GridWorld(size=size, n_features=3, slip=slip, seed=seed, goals=goals)


def dropped():
    """Terminal states and dropped actions."""
    return random_mdp(12, 3, 3, n_terminal=2, drop_actions=True, discount=0.9, rng=5)


TRAJS = [[(0, 1), (1, 2), (5, 1)], [(4, 0), (0, 1)], [(10, 3)]]


# --- the container ------------------------------------------------------------------------
def test_feature_counts_are_the_sums_of_the_features():
    world = grid()
    prefs = Preferences(world, TRAJS, [(0, 1), (2, 1), (0, 2)])
    F = world.mdp.features
    for i, traj in enumerate(TRAJS):
        expect = sum(F[s, a] for s, a in traj)
        np.testing.assert_allclose(prefs.feature_counts[i], expect, rtol=1e-15)
    np.testing.assert_array_equal(prefs.worse, [0, 2, 0])
    np.testing.assert_array_equal(prefs.better, [1, 1, 2])
    np.testing.assert_array_equal(prefs.phi_better, prefs.feature_counts[[1, 1, 2]])
    np.testing.assert_array_equal(prefs.phi_worse, prefs.feature_counts[[0, 2, 0]])
    assert len(prefs) == prefs.n_pairs == 3 and prefs.n_trajectories == 3
    assert prefs.feature_names == ("f0", "f1", "f2") and prefs.discount is None
    for arr in (prefs.pairs, prefs.feature_counts, *prefs.trajectories):
        assert not arr.flags.writeable
    w = np.array([1.0, -2.0, 0.5])
    np.testing.assert_allclose(prefs.returns(w), prefs.feature_counts @ w)


def test_discounted_feature_counts():
    world = grid()
    prefs = Preferences(world, TRAJS, [(0, 1)], discount=0.9)
    F = world.mdp.features
    for i, traj in enumerate(TRAJS):
        expect = sum(0.9**t * F[s, a] for t, (s, a) in enumerate(traj))
        np.testing.assert_allclose(prefs.feature_counts[i], expect, rtol=1e-14)
    assert prefs.discount == 0.9 and "discount=0.9" in repr(prefs)


def test_demonstrations_give_trajectories_in_id_order():
    world = grid()
    # ids 4 and 2, pairs interleaved: index 0 is id 2, index 1 is id 4
    d = pm_birl.Demonstrations([0, 4, 1, 0, 5], [1, 0, 2, 1, 1], trajectory=[4, 2, 4, 2, 4])
    prefs = Preferences(world, d, [(1, 0)])
    np.testing.assert_array_equal(prefs.trajectories[0], [[4, 0], [0, 1]])
    np.testing.assert_array_equal(prefs.trajectories[1], [[0, 1], [1, 2], [5, 1]])
    as_list = Preferences(world, TRAJS[:2][::-1], [(1, 0)])
    np.testing.assert_array_equal(prefs.feature_counts, as_list.feature_counts)


def test_repeated_and_contradictory_pairs_are_kept():
    prefs = Preferences(grid(), TRAJS, [(0, 1), (0, 1), (1, 0)])
    assert prefs.n_pairs == 3


def test_xarray_view_and_repr():
    prefs = Preferences(grid(), TRAJS, [(0, 1), (2, 1)])
    ds = prefs.to_xarray()
    assert isinstance(ds, xr.Dataset)
    assert ds["feature_counts"].dims == ("trajectory", "feature")
    assert list(ds["feature"].values) == ["f0", "f1", "f2"]
    np.testing.assert_array_equal(ds["length"].values, [3, 2, 1])
    np.testing.assert_array_equal(ds["worse"].values, [0, 2])
    np.testing.assert_array_equal(ds["better"].values, [1, 1])
    np.testing.assert_array_equal(ds["feature_counts"].values, prefs.feature_counts)
    r = repr(prefs)
    assert "n_pairs=2" in r and "n_trajectories=3" in r and "steps=1..3" in r


def test_check_refuses_another_world():
    prefs = Preferences(grid(seed=0), TRAJS, [(0, 1)])
    assert prefs.check(grid(seed=0)) is prefs
    with pytest.raises(DemonstrationError, match="do not match this world: trajectory"):
        prefs.check(grid(seed=3))
    with pytest.raises(DemonstrationError, match=r"\(S, A, K\) = \(16, 4, 3\)"):
        prefs.check(pm_birl.GridWorld(size=5, n_features=3))


def _bad_preferences():
    w = dropped()
    s_bad = int(np.flatnonzero((~w.action_mask).any(axis=1) & ~w.terminal)[0])
    a_bad = int(np.flatnonzero(~w.action_mask[s_bad])[0])
    s_ok = int(np.flatnonzero(~w.terminal)[0])
    a_ok = int(np.flatnonzero(w.action_mask[s_ok])[0])
    ok = [(s_ok, a_ok)]
    D = DemonstrationError
    return [
        ("pair-missing-trajectory", w, [ok, ok], [(0, 2)], D, r"`pairs`\[0, 1\] = 2 .*missing"),
        ("pair-negative", w, [ok, ok], [(0, 1), (-1, 0)], D, r"`pairs`\[2\] = -1"),
        ("self-pair", w, [ok, ok], [(0, 1), (1, 1)], D, r"`pairs`\[1\] = \(1, 1\).*itself"),
        ("no-pairs", w, [ok, ok], [], D, "`pairs` is empty"),
        ("no-pairs-2d", w, [ok, ok], np.zeros((0, 2), int), D, "`pairs` is empty"),
        ("pairs-shape", w, [ok, ok], [(0, 1, 1)], D, r"shape \(n_pairs, 2\)"),
        ("pairs-float", w, [ok, ok], [(0.0, 1.0)], D, "integer trajectory index"),
        ("no-trajectories", w, [], [(0, 1)], D, "`trajectories` is empty"),
        ("empty-trajectory", w, [ok, []], [(0, 1)], D, "trajectory 1 is empty"),
        ("state-out-of-range", w, [ok, [ok[0], (12, 0)]], [(0, 1)], D,
         "trajectory 1, step 1: state 12 is out of range"),
        ("state-negative", w, [[(-1, 0)], ok], [(0, 1)], D,
         "trajectory 0, step 0: state -1 is out of range"),
        ("action-out-of-range", w, [ok, ok + [(s_ok, 3)]], [(0, 1)], D,
         "trajectory 1, step 1: action 3 is out of range"),
        ("action-unavailable", w, [ok, [(s_bad, a_bad)]], [(0, 1)], D,
         f"trajectory 1, step 0: action {a_bad} is not available in state {s_bad}"),
        ("terminal-state", w, [ok + [(11, 0)], ok], [(0, 1)], D,
         "trajectory 0, step 1: state 11 is terminal"),
        ("step-not-a-pair", w, [ok, [(0, 1, 2)]], [(0, 1)], D, "trajectory 1, step 0 is"),
        ("step-float", w, [ok, [(0.0, 1)]], [(0, 1)], D, "pair of integers"),
        ("not-a-sequence", w, np.zeros((2, 1, 2), int), [(0, 1)], D, "list of sequences"),
        ("discount", w, [ok, ok], [(0, 1)], ParameterError, "`discount`"),
    ]  # fmt: skip


@pytest.mark.parametrize("case", _bad_preferences(), ids=lambda c: c[0])
def test_bad_preferences_raise_a_named_error(case):
    _, world, trajs, pairs, error, match = case
    assert issubclass(error, PMBirlError)
    kw = {"discount": 1.5} if case[0] == "discount" else {}
    with pytest.raises(error, match=match):
        Preferences(world, trajs, pairs, **kw)


def test_demonstrations_out_of_range_name_the_trajectory_id_and_step():
    d = pm_birl.Demonstrations([0, 1, 99], [0, 0, 0], trajectory=[3, 8, 8])
    with pytest.raises(DemonstrationError, match="trajectory 8, step 1: state 99"):
        Preferences(grid(), d, [(0, 1)])


# --- rollouts -----------------------------------------------------------------------------
def test_rollouts_of_the_optimal_policy_follow_it_in_a_deterministic_world():
    world = grid(slip=0.0, goals=[(3, 3)])
    w = np.array([-0.1, -0.3, -0.2])
    pi = optimal_policy(world, w)
    d = rollouts(world, w, n_trajectories=12, horizon=30, rng=1)
    assert d.n_trajectories == 12
    np.testing.assert_array_equal(d.trajectory_ids, np.arange(12))
    P = dense_transitions(world.mdp)
    for traj in d.split():
        s, a = traj[:, 0], traj[:, 1]
        np.testing.assert_array_equal(a, pi[s])
        for t in range(len(traj) - 1):  # each step moves where the action leads
            assert P[s[t], a[t], s[t + 1]] == 1.0
        assert not world.mdp.terminal[s].any()
        # every step costs, so the optimal policy walks to the goal and the rollout ends there
        last = np.flatnonzero(P[s[-1], a[-1]])[0]
        assert world.mdp.terminal[last] and len(traj) <= 6
    # the same policy given as an array gives the same trajectories
    again = rollouts(world, pi, n_trajectories=12, horizon=30, rng=1)
    np.testing.assert_array_equal(again.states, d.states)


def test_boltzmann_and_stochastic_rollouts_match_their_probabilities():
    world = grid(slip=0.2, size=3)
    mdp = world.mdp
    w = np.array([1.0, -1.0, 0.3])
    p = boltzmann_policy(optimal_q(world, w), 0.7, mdp.action_mask)
    for kw, pol in ((dict(beta=0.7), w), ({}, p)):
        d = rollouts(world, pol, n_trajectories=400, horizon=25, rng=2, **kw)
        counts = np.zeros((mdp.n_states, mdp.n_actions))
        np.add.at(counts, (d.states, d.actions), 1)
        freq = counts / counts.sum(axis=1, keepdims=True)
        n = counts.sum(axis=1, keepdims=True)
        assert (n > 300).all()
        assert (np.abs(freq - p) < 4 * np.sqrt(p * (1 - p) / n) + 1e-12).all(), kw
    # the next states follow P[s, a, .] (slip 0.2): pool (s, a) -> s' counts
    P = dense_transitions(mdp)
    nxt = np.zeros_like(P)
    for traj in d.split():
        for t in range(len(traj) - 1):
            nxt[traj[t, 0], traj[t, 1], traj[t + 1, 0]] += 1
    m = nxt.sum(axis=2, keepdims=True)
    ok = m[..., 0] > 50
    emp = nxt[ok] / m[ok]
    assert (np.abs(emp - P[ok]) < 4 * np.sqrt(P[ok] * (1 - P[ok]) / m[ok]) + 1e-12).all()


def test_a_sequence_of_betas_cycles_over_the_trajectories():
    world = grid(slip=0.0, size=5)
    w = np.array([1.0, -1.0, 0.3])
    pi = optimal_policy(world, w)
    d = rollouts(world, w, n_trajectories=40, horizon=20, beta=[None, 0.05], rng=3)
    parts = d.split()
    greedy = [np.mean(t[:, 1] == pi[t[:, 0]]) for t in parts]
    assert all(g == 1.0 for g in greedy[0::2])  # None: the optimal actor
    assert np.mean(greedy[1::2]) < 0.5  # beta 0.05: close to uniform


def test_epsilon_greedy_rollouts():
    world = grid(slip=0.0, size=5)
    w = np.array([1.0, -1.0, 0.3])
    pi = optimal_policy(world, w)
    d = rollouts(world, w, n_trajectories=60, horizon=20, epsilon=[0.0, 1.0, 0.5], rng=4)
    parts = d.split()
    frac = [
        np.mean(np.concatenate([t[:, 1] == pi[t[:, 0]] for t in parts[k::3]])) for k in range(3)
    ]
    assert frac[0] == 1.0
    assert abs(frac[1] - 0.25) < 0.05  # uniform over 4 actions
    assert abs(frac[2] - (0.5 + 0.5 * 0.25)) < 0.06


def test_rollouts_start_where_asked_and_are_reproducible():
    world = dropped()
    w = np.array([0.5, -1.0, 1.0])
    d = rollouts(world, w, n_trajectories=15, horizon=10, start_states=[3, 4], rng=7)
    assert set(s[0, 0] for s in d.split()) <= {3, 4}
    assert not world.terminal[d.states].any()
    assert world.action_mask[d.states, d.actions].all()
    assert all(len(t) <= 10 for t in d.split())
    d2 = rollouts(world, w, n_trajectories=15, horizon=10, start_states=[3, 4], rng=7)
    np.testing.assert_array_equal(d.states, d2.states)
    np.testing.assert_array_equal(d.actions, d2.actions)


@pytest.mark.parametrize(
    ("policy", "kwargs", "match"),
    [
        ("w", dict(n_trajectories=0), "`n_trajectories` must be an integer >= 1"),
        ("w", dict(n_trajectories=2.0), "`n_trajectories` must be an integer >= 1"),
        ("w", dict(horizon=0), "`horizon` must be an integer >= 1"),
        ("w", dict(horizon=True), "`horizon` must be an integer >= 1"),
        ("w", dict(beta=0.0), "`beta` must be a finite number > 0"),
        ("w", dict(beta=[1.0, -1.0]), "`beta` must be a finite number > 0"),
        ("w", dict(beta=[]), "non-empty sequence"),
        ("w", dict(epsilon=1.5), r"`epsilon` must be a number in \[0, 1\]"),
        ("w", dict(beta=1.0, epsilon=0.1), "not both"),
        ("w", dict(start_states=[16]), r"`start_states`\[0\] = 16 is out of range"),
        ("w", dict(start_states=[]), "at least one state"),
        ("w", dict(start_states=[15]), r"`start_states`\[0\] = 15 is terminal"),
        ("pi", dict(beta=1.0), "apply to reward weights"),
        ([1.0, 2.0], {}, r"shape \(3,\)"),
        ([0, 1, 2], {}, r"deterministic policy and must have shape \(S,\) = \(16,\)"),
        (np.full((16, 4), 0.3), {}, r"sums to 1.2"),
        (np.full((16, 3), 0.25), {}, r"shape \(S, A\) = \(16, 4\)"),
        (-np.full((16, 4), 0.25), {}, "is negative"),
        (np.zeros((2, 2, 2)), {}, "got shape"),
    ],
)
def test_rollouts_refuse_bad_arguments(policy, kwargs, match):
    world = grid(goals=[(3, 3)])
    w = np.array([1.0, -1.0, 0.0])
    if isinstance(policy, str):
        policy = w if policy == "w" else optimal_policy(world, w)
    kw = dict(n_trajectories=3, horizon=5, rng=0)
    kw.update(kwargs)
    with pytest.raises(ParameterError, match=match):
        rollouts(world, policy, **kw)


def test_rollouts_refuse_a_policy_taking_an_unavailable_action():
    world = dropped()
    s = int(np.flatnonzero((~world.action_mask).any(axis=1) & ~world.terminal)[0])
    pi = optimal_policy(world, [1.0, 0.0, 0.0])
    pi[s] = int(np.flatnonzero(~world.action_mask[s])[0])
    msg = rf"`policy_or_weights`\[{s}\] = .* not an available action"
    with pytest.raises(ParameterError, match=msg):
        rollouts(world, pi, n_trajectories=2, horizon=3)
    probs = np.where(world.action_mask, 1.0, 0.0)
    probs /= np.maximum(probs.sum(axis=1, keepdims=True), 1)
    probs[s] = 0.0
    probs[s, pi[s]] = 1.0
    with pytest.raises(ParameterError, match="not available in state"):
        rollouts(world, probs, n_trajectories=2, horizon=3)


# --- rank_by_return -----------------------------------------------------------------------
def test_rank_by_return_orders_every_pair_by_the_true_return():
    world = pm_birl.GridWorld(size=6, n_features=3, slip=0.1, seed=1)
    w = np.array([0.8, -0.4, 0.1])
    d = rollouts(world, w, n_trajectories=12, horizon=15, beta=[None, 1.0, 0.1], rng=5)
    prefs = rank_by_return(d, w, world)
    R = d.feature_counts(world) @ w
    untied = {(i, j) for i in range(12) for j in range(i + 1, 12) if R[i] != R[j]}
    assert 60 <= len(untied) < 66  # the test covers a tie (two identical optimal rollouts)
    assert prefs.n_pairs == len(untied)
    assert (R[prefs.worse] < R[prefs.better]).all()
    assert {tuple(sorted(p)) for p in prefs.pairs.tolist()} == untied
    np.testing.assert_allclose(prefs.returns(w), R, rtol=1e-14)
    disc = rank_by_return(d, w, world, discount=0.9)
    Rd = disc.returns(w)
    assert (Rd[disc.worse] < Rd[disc.better]).all()
    np.testing.assert_allclose(Rd, d.feature_counts(world, discount=0.9) @ w, rtol=1e-14)


def test_rank_by_return_samples_n_pairs():
    world = grid(size=4)
    w = np.array([0.8, -0.4, 0.1])
    d = rollouts(world, w, n_trajectories=10, horizon=12, beta=[None, 0.2], rng=6)
    full = rank_by_return(d, w, world)
    a = rank_by_return(d, w, world, n_pairs=10, rng=8)
    b = rank_by_return(d, w, world, n_pairs=10, rng=8)
    assert a.n_pairs == 10
    np.testing.assert_array_equal(a.pairs, b.pairs)
    assert {tuple(p) for p in a.pairs.tolist()} <= {tuple(p) for p in full.pairs.tolist()}
    msg = rf"`n_pairs` must be an integer in \[1, {full.n_pairs}\]"
    with pytest.raises(ParameterError, match=msg):
        rank_by_return(d, w, world, n_pairs=full.n_pairs + 1)
    with pytest.raises(ParameterError, match="`n_pairs`"):
        rank_by_return(d, w, world, n_pairs=0)


def test_ties_are_excluded_and_logged(caplog):
    world = grid()
    w = np.array([1.0, 1.0, 1.0])  # one-hot features: every step is worth 1
    trajs = [[(0, 0)], [(1, 0)], [(2, 0), (3, 0)]]
    with caplog.at_level(logging.INFO, logger="pm_birl.data.preferences"):
        prefs = rank_by_return(trajs, w, world)
    np.testing.assert_array_equal(prefs.pairs, [[0, 2], [1, 2]])
    assert "1 of 3 pairs tie" in caplog.text
    # within the tolerance is a tie too
    eps = 0.1 * TIE_RTOL
    with pytest.raises(DemonstrationError, match="every one of the 1 pairs .* ties"):
        rank_by_return(trajs[:2], np.array([1.0, 1.0 + eps, 1.0 - eps]), world)


def test_rank_by_return_refuses_bad_input():
    world = grid()
    with pytest.raises(DemonstrationError, match="at least two"):
        rank_by_return([[(0, 0)]], [1.0, 0.0, 0.0], world)
    with pytest.raises(ParameterError, match=r"`w` must have shape \(3,\)"):
        rank_by_return(TRAJS, [1.0, 0.0], world)
    with pytest.raises(DemonstrationError, match="trajectory 1, step 0: state 16"):
        rank_by_return([[(0, 0)], [(16, 0)]], [1.0, 0.0, 0.0], world)
