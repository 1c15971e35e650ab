"""Demonstrations: validation, world checks, containers, and the demonstrate() simulator."""

import numpy as np
import pytest
import xarray as xr

from pm_birl import (
    DemonstrationError,
    Demonstrations,
    GridWorld,
    ParameterError,
    demonstrate,
    planning,
)
from pm_birl.mdp import CompiledMDP
from pm_birl.testing import away_from_ties, dense_transitions, random_mdp


def world_with_terminals(seed=0, S=30, n_terminal=6):
    return random_mdp(
        S, 4, 3, successors=3, discount=0.9, n_terminal=n_terminal, drop_actions=True, rng=seed
    )


# --- the container --------------------------------------------------------------------------


def test_pairs_are_stored_as_read_only_int64():
    d = Demonstrations([3, 1, 4], [0, 2, 1], trajectory=[0, 0, 1])
    assert len(d) == 3 and d.n_trajectories == 2
    for arr in (d.states, d.actions, d.trajectory):
        assert arr.dtype == np.int64 and not arr.flags.writeable
    np.testing.assert_array_equal(d.states, [3, 1, 4])
    np.testing.assert_array_equal(d.actions, [0, 2, 1])
    # every pair is its own trajectory by default
    d = Demonstrations(np.array([0, 1], dtype=np.int32), np.array([1, 1], dtype=np.uint8))
    np.testing.assert_array_equal(d.trajectory, [0, 1])
    assert d.n_trajectories == 2
    assert "n_pairs=2" in repr(d) and "n_states_visited=2" in repr(d)


def test_the_callers_array_is_not_aliased():
    states = np.array([0, 1, 2])
    d = Demonstrations(states, np.array([0, 0, 0]))
    states[0] = 2
    assert d.states[0] == 0 and states.flags.writeable


@pytest.mark.parametrize(
    ("states", "actions", "trajectory", "match"),
    [
        ([], [], None, "demonstrations are empty"),
        (np.array([], dtype=np.int64), np.array([], dtype=np.int64), None, "empty"),
        ([0, -1], [0, 0], None, r"`states`\[1\] = -1 is out of range"),
        ([0, 1], [0, -2], None, r"`actions`\[1\] = -2 is out of range"),
        ([0, 1], [0, 0], [0, -1], r"`trajectory`\[1\] = -1 is out of range"),
        ([0, 1.5], [0, 0], None, "`states` must hold integer states"),
        ([0.0, 2.0], [0, 0], None, "`states` must hold integer states, got dtype float64"),
        ([0, 1], np.array([1.0, 0.0]), None, "`actions` must hold integer actions"),
        ([0, 1], [0, 0], [0.0, 1.0], "`trajectory` must hold integer ids"),
        ([0, 1], [True, False], None, "`actions` must hold integer actions"),
        ([0, 1, 2], [0, 0], None, "`actions` has 2 entries but `states` has 3"),
        ([0, 1], [0, 0, 1], None, "`actions` has 3 entries but `states` has 2"),
        ([0, 1], [0, 0], [0], "`trajectory` has 1 entries but `states` has 2"),
        ([[0, 1]], [[0, 0]], None, "`states` must be a 1-D array"),
        (["a"], [0], None, "`states` must hold integer states"),
    ],
)
def test_malformed_demonstrations_are_refused(states, actions, trajectory, match):
    with pytest.raises(DemonstrationError, match=match) as info:
        Demonstrations(states, actions, trajectory)
    assert isinstance(info.value, ValueError)


def test_from_trajectories_round_trips():
    trajectories = [[(0, 1), (2, 0), (5, 1)], [(3, 0)], [(4, 1), (0, 0)]]
    d = Demonstrations.from_trajectories(trajectories)
    assert len(d) == 6 and d.n_trajectories == 3
    np.testing.assert_array_equal(d.trajectory, [0, 0, 0, 1, 2, 2])
    back = [
        [
            (int(s), int(a))
            for s, a in zip(d.states[d.trajectory == i], d.actions[d.trajectory == i], strict=True)
        ]
        for i in np.unique(d.trajectory)
    ]
    assert back == trajectories
    # numpy integers and tuples/lists are accepted; floats are not
    d = Demonstrations.from_trajectories([[(np.int64(1), np.int32(2))], [[3, 0]]])
    np.testing.assert_array_equal(d.states, [1, 3])
    with pytest.raises(DemonstrationError, match="`states` must hold integer states"):
        Demonstrations.from_trajectories([[(1.5, 0)]])
    with pytest.raises(DemonstrationError, match="`states` must hold integer states"):
        Demonstrations.from_trajectories([[(2.0, 0)]])
    with pytest.raises(DemonstrationError, match=r"trajectory 1 holds \(1, 2, 3\)"):
        Demonstrations.from_trajectories([[(0, 0)], [(1, 2, 3)]])
    with pytest.raises(DemonstrationError, match="empty"):
        Demonstrations.from_trajectories([[], []])


def test_from_trajectories_then_to_xarray():
    d = Demonstrations.from_trajectories([[(0, 1), (2, 0)], [(3, 1)]])
    ds = d.to_xarray()
    assert isinstance(ds, xr.Dataset)
    assert set(ds.data_vars) == {"state", "action", "trajectory"}
    for name in ds.data_vars:
        assert ds[name].dims == ("demo",)
    np.testing.assert_array_equal(ds["demo"], [0, 1, 2])
    np.testing.assert_array_equal(ds["state"], d.states)
    np.testing.assert_array_equal(ds["action"], d.actions)
    np.testing.assert_array_equal(ds["trajectory"], [0, 0, 1])


# --- check(world) ---------------------------------------------------------------------------


def small_world():
    """3 states, 2 actions: state 1 lacks action 1, state 2 is terminal."""
    return CompiledMDP(
        indptr=np.array([0, 1, 2, 3, 3, 3, 3]),
        indices=np.array([1, 2, 0]),
        probs=np.ones(3),
        features=np.zeros((3, 2, 1)),
        discount=0.9,
        action_mask=np.array([[True, True], [True, False], [False, False]]),
        terminal=np.array([False, False, True]),
    )


def test_check_accepts_valid_pairs_and_returns_self():
    d = Demonstrations([0, 0, 1], [0, 1, 0])
    assert d.check(small_world()) is d
    world = GridWorld(size=3, n_features=2)
    assert d.check(world) is d  # a world with .mdp works as well


@pytest.mark.parametrize(
    ("states", "actions", "match"),
    [
        ([0, 3], [0, 0], r"`states`\[1\] = 3 is out of range: the world has 3 states"),
        ([0, 1], [0, 2], r"`actions`\[1\] = 2 is out of range: the world has 2 action slots"),
        ([0, 1], [1, 1], r"pair 1: action 1 is not available in state 1 \(available: \[0\]\)"),
        ([2], [0], "pair 0 demonstrates an action in terminal state 2"),
    ],
)
def test_check_refuses_pairs_that_do_not_fit_the_world(states, actions, match):
    with pytest.raises(DemonstrationError, match=match):
        Demonstrations(states, actions).check(small_world())


def test_check_refuses_a_terminal_pair_whose_action_slot_is_available():
    world = GridWorld(size=3, n_features=2, goals=[4])  # a grid goal has no action slot
    mdp = random_mdp(6, 2, 1, n_terminal=2, rng=0)  # terminals keep every action slot
    assert mdp.action_mask[5].all()
    with pytest.raises(DemonstrationError, match="terminal state 5"):
        Demonstrations([0, 5], [0, 1]).check(mdp)
    with pytest.raises(DemonstrationError, match="terminal state 4"):
        Demonstrations([4], [0]).check(world)


# --- demonstrate: state coverage ------------------------------------------------------------


@pytest.mark.parametrize("n_live", [24, 36])
@pytest.mark.parametrize("coverage", [0.25, 0.5, 1.0])
def test_coverage_demonstrates_that_fraction_of_the_live_states(coverage, n_live):
    mdp = world_with_terminals(seed=n_live, S=n_live + 5, n_terminal=5)
    w = np.array([1.0, -0.5, 0.2])
    d = demonstrate(mdp, w, coverage=coverage, rng=1)
    expected = round(coverage * n_live)
    assert len(d) == expected
    assert np.unique(d.states).size == expected  # distinct states, one pair each
    assert not mdp.terminal[d.states].any()
    assert np.all(np.diff(d.states) > 0)  # sorted
    np.testing.assert_array_equal(d.trajectory, np.arange(expected))
    d.check(mdp)


def test_default_coverage_is_every_live_state_and_at_least_one_pair():
    mdp = world_with_terminals(S=30, n_terminal=6)
    w = np.array([1.0, -0.5, 0.2])
    d = demonstrate(mdp, w, rng=0)
    np.testing.assert_array_equal(d.states, np.flatnonzero(~mdp.terminal))
    assert len(demonstrate(mdp, w, coverage=1e-6, rng=0)) == 1


@pytest.mark.parametrize("seed", range(4))
def test_the_optimal_expert_takes_the_argmax_of_optimal_q(seed):
    mdp = world_with_terminals(seed=seed)
    w = np.random.default_rng(seed).normal(size=3)
    Q = planning.optimal_q(mdp, w)
    d = demonstrate(mdp, w, coverage=1.0, rng=seed)
    np.testing.assert_array_equal(d.actions, np.argmax(Q[d.states], axis=1))
    np.testing.assert_array_equal(d.actions, planning.optimal_policy(mdp, w)[d.states])
    assert mdp.action_mask[d.states, d.actions].all()


def boltzmann_sample(beta, n_repeats=40):
    mdp = random_mdp(40, 4, 3, successors=3, discount=0.9, rng=12)
    w = np.array([1.0, -1.0, 0.5])
    assert away_from_ties(mdp, w, margin=1e-3)
    Q = planning.optimal_q(mdp, w)
    states, actions = [], []
    rng = np.random.default_rng(2024)
    for _ in range(n_repeats):
        d = demonstrate(mdp, w, beta=beta, rng=rng)
        states.append(d.states)
        actions.append(d.actions)
    return mdp, Q, np.concatenate(states), np.concatenate(actions)


def test_a_near_rational_boltzmann_expert_mostly_acts_optimally():
    mdp, Q, s, a = boltzmann_sample(beta=50.0)
    p = planning.boltzmann_policy(Q, 50.0, mdp.action_mask)
    best = np.argmax(Q[s], axis=1)
    match = np.mean(a == best)
    expected = p[s, best].mean()
    assert expected > 0.8
    sd = np.sqrt(expected * (1 - expected) / s.size)
    assert abs(match - expected) < 5 * sd + 0.01
    assert match > 0.8


def test_a_nearly_random_boltzmann_expert_is_close_to_uniform():
    mdp, Q, s, a = boltzmann_sample(beta=0.01)
    p = planning.boltzmann_policy(Q, 0.01, mdp.action_mask)
    assert np.max(np.abs(p[~mdp.terminal] - 0.25)) < 0.05  # 4 actions everywhere
    counts = np.bincount(a, minlength=4) / a.size  # 1600 draws
    np.testing.assert_allclose(counts, 0.25, atol=0.05)
    assert abs(np.mean(a == np.argmax(Q[s], axis=1)) - 0.25) < 0.06


def test_the_same_seed_gives_the_same_demonstrations():
    mdp = world_with_terminals()
    w = np.array([0.3, 1.0, -1.0])
    for kwargs in (
        {"coverage": 0.5, "beta": 2.0},
        {"n_trajectories": 5, "horizon": 8, "beta": 1.0},
    ):
        d1 = demonstrate(mdp, w, rng=7, **kwargs)
        d2 = demonstrate(mdp, w, rng=np.random.default_rng(7), **kwargs)
        for name in ("states", "actions", "trajectory"):
            np.testing.assert_array_equal(getattr(d1, name), getattr(d2, name))
        d3 = demonstrate(mdp, w, rng=8, **kwargs)
        assert not (
            np.array_equal(d1.states, d3.states) and np.array_equal(d1.actions, d3.actions)
        )


# --- demonstrate: trajectories --------------------------------------------------------------


@pytest.mark.parametrize("beta", [None, 1.0])
def test_trajectories_follow_the_transitions_and_stop_at_terminal_states(beta):
    mdp = world_with_terminals(seed=3, S=30, n_terminal=6)
    w = np.array([1.0, -0.5, 0.2])
    P = dense_transitions(mdp)
    horizon = 12
    d = demonstrate(mdp, w, n_trajectories=40, horizon=horizon, beta=beta, rng=5)
    d.check(mdp)  # in range, available, never in a terminal state
    assert d.n_trajectories == 40
    np.testing.assert_array_equal(np.unique(d.trajectory), np.arange(40))
    assert np.all(np.diff(d.trajectory) >= 0)  # contiguous, in order
    stopped_early = 0
    for i in range(40):
        s = d.states[d.trajectory == i]
        a = d.actions[d.trajectory == i]
        assert 1 <= s.size <= horizon
        assert s[0] in mdp.start_states
        assert np.all(P[s[:-1], a[:-1], s[1:]] > 0)  # every step is a possible transition
        if s.size < horizon:  # ended early: the last action can reach a terminal state
            stopped_early += 1
            assert P[s[-1], a[-1], mdp.terminal].sum() > 0
    assert stopped_early > 0  # the case is exercised


def chain(n=4, start_states=None):
    """Deterministic chain 0 -> 1 -> ... -> n-1 (terminal), one action."""
    S = n
    return CompiledMDP(
        indptr=np.concatenate([np.arange(S), [S - 1]]),
        indices=np.arange(1, S),
        probs=np.ones(S - 1),
        features=np.ones((S, 1, 1)),
        discount=0.9,
        terminal=np.arange(S) == S - 1,
        start_states=start_states,
    )


def test_trajectories_on_a_chain_end_on_arrival_or_at_the_horizon():
    d = demonstrate(chain(4, start_states=np.array([0])), [1.0], n_trajectories=2, horizon=10)
    np.testing.assert_array_equal(d.states, [0, 1, 2, 0, 1, 2])
    np.testing.assert_array_equal(d.actions, 0)
    np.testing.assert_array_equal(d.trajectory, [0, 0, 0, 1, 1, 1])
    d = demonstrate(chain(4, start_states=np.array([0])), [1.0], n_trajectories=1, horizon=2)
    np.testing.assert_array_equal(d.states, [0, 1])
    d = demonstrate(
        chain(4, start_states=np.array([1, 2])), [1.0], n_trajectories=30, horizon=5, rng=0
    )
    assert set(d.states[np.r_[True, np.diff(d.trajectory) > 0]]) == {1, 2}
    with pytest.raises(DemonstrationError, match="every rollout started in a terminal state"):
        demonstrate(chain(4, start_states=np.array([3])), [1.0], n_trajectories=3, horizon=5)


# --- demonstrate: bad arguments -------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"coverage": 0}, "`coverage` must lie in"),
        ({"coverage": 1.5}, "`coverage` must lie in"),
        ({"coverage": -0.1}, "`coverage` must lie in"),
        ({"coverage": "all"}, "`coverage` must be a number"),
        ({"beta": 0}, "`beta` must be a finite number > 0"),
        ({"beta": -1}, "`beta` must be a finite number > 0"),
        ({"beta": np.nan}, "`beta` must be a finite number > 0"),
        ({"beta": np.inf}, "`beta` must be a finite number > 0"),
        ({"n_trajectories": 0, "horizon": 5}, "`n_trajectories` must be an integer >= 1"),
        ({"n_trajectories": 1.5, "horizon": 5}, "`n_trajectories` must be an integer >= 1"),
        ({"n_trajectories": True, "horizon": 5}, "`n_trajectories` must be an integer >= 1"),
        ({"n_trajectories": 3}, "`horizon` must be an integer >= 1 with `n_trajectories`"),
        ({"n_trajectories": 3, "horizon": 0}, "`horizon` must be an integer >= 1"),
        ({"n_trajectories": 3, "horizon": 2.0}, "`horizon` must be an integer >= 1"),
        ({"horizon": 5}, "`horizon` applies to trajectories"),
        ({"coverage": 0.5, "n_trajectories": 3, "horizon": 5}, "`coverage` applies to state"),
        ({"coverage": 1.0, "n_trajectories": 3, "horizon": 5}, "`coverage` applies to state"),
    ],
)
def test_bad_arguments_raise_a_parameter_error_naming_them(kwargs, match):
    world = GridWorld(size=3, n_features=2)
    with pytest.raises(ParameterError, match=match) as info:
        demonstrate(world, [1.0, -1.0], rng=0, **kwargs)
    assert isinstance(info.value, ValueError)


def test_bad_weights_are_refused():
    world = GridWorld(size=3, n_features=2)
    with pytest.raises(ParameterError, match="`w` must have shape"):
        demonstrate(world, [1.0, 2.0, 3.0])
    with pytest.raises(TypeError, match="world"):
        demonstrate("grid", [1.0, 2.0])


# --- split() and feature_counts() -----------------------------------------------------------


def test_split_returns_trajectories_in_id_order_keeping_step_order():
    d = Demonstrations([3, 1, 4, 5, 2], [0, 2, 1, 1, 3], trajectory=[7, 2, 7, 2, 9])
    np.testing.assert_array_equal(d.trajectory_ids, [2, 7, 9])
    parts = d.split()
    assert len(parts) == 3
    np.testing.assert_array_equal(parts[0], [[1, 2], [5, 1]])
    np.testing.assert_array_equal(parts[1], [[3, 0], [4, 1]])
    np.testing.assert_array_equal(parts[2], [[2, 3]])
    assert all(p.dtype == np.int64 for p in parts)
    assert sum(len(p) for p in parts) == len(d)


def test_feature_counts_sum_the_features_of_each_trajectory():
    world = world_with_terminals(seed=3)
    rng = np.random.default_rng(4)
    live = np.flatnonzero(~world.terminal)
    states = rng.choice(live, size=9)
    actions = np.array([rng.choice(np.flatnonzero(world.action_mask[s])) for s in states])
    traj = np.array([5, 5, 1, 5, 1, 1, 1, 8, 5])
    d = Demonstrations(states, actions, trajectory=traj)
    counts = d.feature_counts(world)
    disc = d.feature_counts(world, discount=0.5)
    assert counts.shape == disc.shape == (3, world.n_features)
    for row, tid in enumerate([1, 5, 8]):
        idx = np.flatnonzero(traj == tid)
        phi = world.features[states[idx], actions[idx]]
        np.testing.assert_allclose(counts[row], phi.sum(axis=0), rtol=1e-14)
        weights = 0.5 ** np.arange(idx.size)
        np.testing.assert_allclose(disc[row], weights @ phi, rtol=1e-14)
    np.testing.assert_allclose(d.feature_counts(world, discount=1.0), counts, rtol=0)


@pytest.mark.parametrize("discount", [0.0, -0.5, 1.5, np.nan, "0.9", True])
def test_feature_counts_refuse_a_bad_discount(discount):
    d = Demonstrations([0, 1], [0, 0])
    with pytest.raises(ParameterError, match="`discount` must be None or"):
        d.feature_counts(GridWorld(size=3, n_features=2), discount=discount)


def test_feature_counts_validate_the_pairs_against_the_world():
    d = Demonstrations([0, 20], [0, 0])
    with pytest.raises(DemonstrationError, match=r"`states`\[1\] = 20 is out of range"):
        d.feature_counts(GridWorld(size=3, n_features=2))
