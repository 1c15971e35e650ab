"""GridWorld: moves, slips, walls, cell types, lazy graph, planning."""

import re

import networkx as nx
import numpy as np
import pytest

from pm_birl import planning
from pm_birl.errors import ParameterError, WorldError
from pm_birl.testing import dense_optimal_q, dense_transitions
from pm_birl.worlds import ControllerGraph, GridWorld
from pm_birl.worlds.grid import MAX_WORLD_BYTES, grid_bytes

UP, RIGHT, DOWN, LEFT = range(4)


def test_shapes_rows_sum_to_one_and_index_conventions():
    world = GridWorld(size=5, n_features=3, slip=0.2, discount=0.9, seed=1)
    assert (world.n_states, world.n_actions, world.n_features) == (25, 4, 3)
    assert world.ACTIONS == ("up", "right", "down", "left")
    P = dense_transitions(world.mdp)
    np.testing.assert_allclose(P.sum(axis=2), 1.0, atol=1e-12)
    assert world.mdp.action_mask.all() and not world.mdp.terminal.any()
    assert world.state(2, 3) == 13 and world.position(13) == (2, 3)
    for s in range(25):
        assert world.state(*world.position(s)) == s
    assert world.size == 5 and world.slip == 0.2 and world.seed == 1 and world.discount == 0.9
    assert world.feature_names == ("f0", "f1", "f2")


def test_deterministic_moves_in_the_middle_and_walls_stay_put():
    world = GridWorld(size=4, slip=0.0)
    P = dense_transitions(world.mdp)
    s = world.state(1, 2)
    expected = {UP: (0, 2), RIGHT: (1, 3), DOWN: (2, 2), LEFT: (1, 1)}
    for a, (r, c) in expected.items():
        assert P[s, a, world.state(r, c)] == 1.0
    corner = world.state(0, 0)
    assert P[corner, UP, corner] == 1.0 and P[corner, LEFT, corner] == 1.0
    far = world.state(3, 3)
    assert P[far, DOWN, far] == 1.0 and P[far, RIGHT, far] == 1.0
    assert world.mdp.nnz == 16 * 4  # one successor per pair


def test_slip_moves_mass_exactly_as_specified_in_the_middle():
    slip = 0.3
    world = GridWorld(size=5, slip=slip)
    P = dense_transitions(world.mdp)
    s = world.state(2, 2)
    nbr = {
        UP: world.state(1, 2),
        RIGHT: world.state(2, 3),
        DOWN: world.state(3, 2),
        LEFT: world.state(2, 1),
    }
    for a in range(4):
        row = P[s, a]
        assert np.count_nonzero(row) == 4
        for d, t in nbr.items():
            assert row[t] == pytest.approx(1 - slip if d == a else slip / 3, abs=1e-15)


def test_slip_at_a_corner_piles_wall_mass_on_the_cell_itself():
    slip = 0.3
    world = GridWorld(size=3, slip=slip)
    P = dense_transitions(world.mdp)
    c, right, down = world.state(0, 0), world.state(0, 1), world.state(1, 0)
    # up hits the wall; slipping left does too
    np.testing.assert_allclose(
        P[c, UP, [c, right, down]], [1 - slip + slip / 3, slip / 3, slip / 3]
    )
    np.testing.assert_allclose(
        P[c, LEFT, [c, right, down]], [1 - slip + slip / 3, slip / 3, slip / 3]
    )
    # right succeeds w.p. 1 - slip; slipping up or left stays put
    np.testing.assert_allclose(P[c, RIGHT, [c, right, down]], [2 * slip / 3, 1 - slip, slip / 3])
    np.testing.assert_allclose(P[c, DOWN, [c, right, down]], [2 * slip / 3, slip / 3, 1 - slip])
    assert P[c].sum(axis=1) == pytest.approx(np.ones(4))


def test_cell_types_cover_every_type_and_are_one_hot():
    for seed in range(5):
        world = GridWorld(size=3, n_features=9, seed=seed)
        assert sorted(world.cell_type) == list(range(9))  # S == K: a permutation
    world = GridWorld(size=6, n_features=5, seed=3)
    assert set(world.cell_type) == set(range(5)) and world.cell_type.shape == (36,)
    F = world.mdp.features
    np.testing.assert_array_equal(F[np.arange(36), 0, world.cell_type], 1.0)
    assert (F.sum(axis=2) == 1.0).all()
    assert (F == F[:, :1, :]).all()  # state features, broadcast over actions
    np.testing.assert_array_equal(
        GridWorld(size=6, n_features=5, seed=3).cell_type, world.cell_type
    )
    assert not np.array_equal(GridWorld(size=6, n_features=5, seed=4).cell_type, world.cell_type)
    small = GridWorld(size=2, n_features=7, seed=0)  # fewer cells than types
    assert small.n_features == 7 and small.cell_type.max() < 7


def test_features_dataarray_has_grid_coords():
    world = GridWorld(size=3, n_features=2)
    da = world.features
    assert da.dims == ("state", "action", "feature") and da.shape == (9, 4, 2)
    assert list(da.coords["action_name"].values) == list(GridWorld.ACTIONS)
    np.testing.assert_array_equal(da.coords["row"].values, np.repeat(np.arange(3), 3))
    np.testing.assert_array_equal(da.coords["col"].values, np.tile(np.arange(3), 3))


def test_reward_grid_is_state_features_at_w():
    world = GridWorld(size=4, n_features=3, seed=2)
    w = np.array([0.5, -1.0, 2.0])
    expected = (world.mdp.features[:, 0, :] @ w).reshape(4, 4)
    np.testing.assert_array_equal(world.reward_grid(w), expected)
    draws = np.stack([w, 2 * w])
    got = world.reward_grid(draws)
    assert got.shape == (2, 4, 4)
    np.testing.assert_array_equal(got[1], 2 * expected)
    with pytest.raises(ParameterError, match=r"`w` must have shape \(K,\).*K = 3.*\(2,\)"):
        world.reward_grid([1.0, 2.0])
    with pytest.raises(ParameterError, match=r"`w` must be finite"):
        world.reward_grid([1.0, np.nan, 2.0])


def test_goals_are_terminal_with_no_edges():
    world = GridWorld(size=3, goals=[(2, 2), 0])
    assert world.goals == [0, 8]
    assert world.mdp.terminal[[0, 8]].all() and world.mdp.terminal.sum() == 2
    assert not world.mdp.action_mask[[0, 8]].any()
    assert np.diff(world.mdp.indptr).reshape(9, 4)[[0, 8]].sum() == 0
    assert world.graph.out_degree(8) == 0 and world.graph.in_degree(8) > 0
    assert "goals=[(0, 0), (2, 2)]" in repr(world)


def test_lazy_graph_edges_attributes_and_round_trip():
    world = GridWorld(size=3, n_features=2, slip=0.3, seed=5, goals=[(2, 2)])
    assert world._graph is None  # built on first access only
    G = world.graph
    assert isinstance(G, nx.MultiDiGraph) and world.graph is G
    assert G.number_of_nodes() == 9 and G.number_of_edges() == 8 * 4
    assert G.nodes[5]["x"] == (1, 2)
    np.testing.assert_array_equal(G.nodes[5]["features"], world.mdp.features[5, 0])
    c = world.state(0, 0)
    keys = {k: (t, d) for _, t, k, d in G.out_edges(c, keys=True, data=True)}
    assert set(keys) == set(GridWorld.ACTIONS)
    t, d = keys["up"]  # into the wall: the edge is a self-loop
    assert t == c and d["action"] == UP
    assert d["probability"] == pytest.approx(1 - 0.3 + 0.1)
    assert d["outcomes"] == pytest.approx({1: 0.1, 3: 0.1})
    t, d = keys["right"]
    assert t == 1 and d["probability"] == pytest.approx(0.7)
    assert d["outcomes"] == pytest.approx({0: 0.2, 3: 0.1})
    again = ControllerGraph(G, discount=world.discount, goals=world.goals)
    for attr in ("indptr", "indices", "probs", "action_mask", "terminal"):
        np.testing.assert_array_equal(
            getattr(again.mdp, attr), getattr(world.mdp, attr), err_msg=attr
        )
    np.testing.assert_array_equal(again.mdp.features[:8], world.mdp.features[:8])


def test_optimal_policy_points_toward_the_one_rewarding_cell():
    world = GridWorld(size=4, n_features=16, slip=0.0, discount=0.9, seed=0)
    target = world.state(1, 2)
    w = np.zeros(16)
    w[world.cell_type[target]] = 1.0
    pi = planning.optimal_policy(world, w)
    tr, tc = world.position(target)
    P = dense_transitions(world.mdp)
    for s in range(16):
        if s == target:
            continue
        r, c = world.position(s)
        nxt = int(np.argmax(P[s, pi[s]]))
        nr, nc = world.position(nxt)
        assert abs(nr - tr) + abs(nc - tc) == abs(r - tr) + abs(c - tc) - 1, (s, pi[s])


def test_planner_matches_reference_on_a_slippery_grid_with_a_goal():
    world = GridWorld(size=4, n_features=3, slip=0.2, discount=0.9, seed=4, goals=[15])
    w = np.array([-0.1, 0.3, -1.0])
    ref = dense_optimal_q(world.mdp, w)
    np.testing.assert_allclose(planning.optimal_q(world, w), ref, atol=1e-8)
    np.testing.assert_allclose(
        planning.optimal_q(world, w, method="value_iteration"), ref, atol=1e-8
    )


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"size": 1}, ParameterError, r"`size` must be an int >= 2, got 1"),
        ({"size": 2.5}, ParameterError, r"`size` must be an int >= 2, got 2.5"),
        ({"size": True}, ParameterError, r"`size` must be an int >= 2, got True"),
        ({"n_features": 0}, ParameterError, r"`n_features` must be an int >= 1, got 0"),
        ({"n_features": "4"}, ParameterError, r"`n_features` must be an int >= 1, got '4'"),
        ({"slip": 1.0}, ParameterError, r"`slip` must lie in \[0, 1\), got 1.0"),
        ({"slip": -0.1}, ParameterError, r"`slip` must lie in \[0, 1\), got -0.1"),
        ({"slip": float("nan")}, ParameterError, r"`slip` must lie in \[0, 1\), got nan"),
        ({"slip": "low"}, ParameterError, r"`slip` must be a number"),
        ({"discount": 1.0}, WorldError, r"`discount` must lie in \[0, 1\), got 1.0"),
        ({"seed": -1}, ParameterError, r"`seed` must be an int >= 0, got -1"),
        ({"goals": [9]}, WorldError, r"goal state 9 is outside the grid"),
        ({"goals": [(3, 0)]}, WorldError, r"goal cell \(3, 0\) is outside the grid"),
        ({"goals": ["corner"]}, WorldError, r"`goals` must hold state indices.*'corner'"),
    ],
)
def test_bad_parameters(kwargs, error, match):
    kwargs = {"size": 3, **kwargs}
    with pytest.raises(error, match=match):
        GridWorld(**kwargs)


@pytest.mark.parametrize(("size", "n_features"), [(1_000_000_000, 4), (20_000, 4), (64, 10**6)])
def test_a_grid_too_large_for_memory_is_refused_before_allocation(size, n_features):
    # issue 9: a card with size = 1000000000 died in a MemoryError
    need = grid_bytes(size, n_features) / 2**30
    assert need > MAX_WORLD_BYTES / 2**30
    with pytest.raises(
        ParameterError,
        match=rf"a GridWorld of `size` = {size} \({size * size} states\) and `n_features` = "
        rf"{n_features} would need about {re.escape(f'{need:.3g}')} GiB for its arrays, above "
        r"the limit of 4 GiB",
    ):
        GridWorld(size=size, n_features=n_features)


def test_the_memory_estimate_covers_the_arrays_of_a_grid():
    world = GridWorld(size=16, n_features=3)
    m = planning.as_mdp(world)
    held = sum(getattr(m, a).nbytes for a in ("indptr", "indices", "probs", "features"))
    assert held <= grid_bytes(16, 3) <= 20 * held


def test_a_world_whose_every_cell_is_a_goal_is_refused():
    # issue 9: accepted, then `demonstrate` failed in numpy
    with pytest.raises(WorldError, match=r"`terminal` marks all 4 states terminal"):
        GridWorld(size=2, goals=[0, 1, 2, 3])


def test_bad_positions_and_from_arrays():
    world = GridWorld(size=3)
    with pytest.raises(WorldError, match=r"`s` = 9 is not a state"):
        world.position(9)
    with pytest.raises(WorldError, match=r"`col` = -1 is outside the grid"):
        world.state(0, -1)
    with pytest.raises(TypeError, match="ControllerGraph.from_arrays"):
        GridWorld.from_arrays(np.zeros((1, 1, 1)), np.zeros((1, 1)))


def test_repr():
    assert repr(GridWorld(size=3, n_features=2, slip=0.1, seed=7)) == (
        "GridWorld(size=3, n_features=2, slip=0.1, discount=0.95, seed=7)"
    )


# --- named features and labels ------------------------------------------------------------
def test_feature_names_name_the_features_and_the_model_coords():
    import pm_birl

    names = ["water", "grass", "road"]
    world = GridWorld(size=3, n_features=3, seed=0, feature_names=names)
    assert world.feature_names == tuple(names)
    assert list(world.features["feature"].values) == names
    assert "feature_names=['water', 'grass', 'road']" in repr(world)
    demos = pm_birl.demonstrate(world, [1.0, -1.0, 0.5], coverage=0.5, rng=0)
    model = pm_birl.boltzmann_model(world, demos)
    assert list(model.coords["feature"]) == names
    assert list(model.coords["action"]) == list(GridWorld.ACTIONS)
    trajs = pm_birl.rollouts(world, [1.0, -1.0, 0.5], n_trajectories=4, horizon=4, rng=0)
    prefs = pm_birl.rank_by_return(trajs, [1.0, -1.0, 0.5], world)
    assert list(pm_birl.preference_model(world, prefs).coords["feature"]) == names
    # the same layout and arrays as the unnamed world
    plain = GridWorld(size=3, n_features=3, seed=0)
    assert np.array_equal(plain.cell_type, world.cell_type)
    assert np.array_equal(plain.mdp.features, world.mdp.features)
    assert "feature_names" not in repr(plain)


@pytest.mark.parametrize(
    ("names", "match"),
    [
        ("abc", "must be a sequence of 3 distinct strings"),
        (["a", "b"], "has 2 names but `n_features` = 3"),
        (["a", "b", "a"], r"must be distinct, but \['a'\] appear more than once"),
        (["a", "", "c"], "must hold non-empty strings, got ''"),
        (["a", 1, "c"], "must hold non-empty strings, got 1"),
    ],
)
def test_bad_feature_names_are_named(names, match):
    with pytest.raises(ParameterError, match=match):
        GridWorld(size=3, n_features=3, feature_names=names)


def test_grid_labels():
    world = GridWorld(size=3, n_features=2, seed=0)
    assert world.state_labels[5] == (1, 2) == world.position(5)
    assert world.state_index((1, 2)) == 5 == world.state_index(5)
    assert (
        world.action_labels == list(GridWorld.ACTIONS) and world.action_names == GridWorld.ACTIONS
    )
    assert world.action_index("down") == 2
    with pytest.raises(WorldError, match="`row` = 3 is outside the grid"):
        world.state_index((3, 0))
    with pytest.raises(WorldError, match="is not a state of the grid"):
        world.state_index("a1")
    with pytest.raises(WorldError, match="'jump' is not an action label.*'up', 'right'"):
        world.action_index("jump")
