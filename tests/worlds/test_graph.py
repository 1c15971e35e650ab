"""ControllerGraph: compiling networkx graphs and arrays to CompiledMDP."""

import networkx as nx
import numpy as np
import pytest
import scipy.sparse as sp

from pm_birl import planning
from pm_birl.errors import WorldError
from pm_birl.testing import dense_optimal_q, dense_transitions, random_mdp
from pm_birl.worlds import ControllerGraph


def failure_graph() -> nx.DiGraph:
    """a -> b (p 0.8, fails in place), a -> c (p 0.7, fails to b), b -> c, c goal."""
    g = nx.DiGraph()
    g.add_node("a", features=[1.0, 0.0], x=(0.0, 0.0))
    g.add_node("b", features=[0.0, 1.0])
    g.add_node("c", features=[0.0, 0.0])
    g.add_edge("a", "b", probability=0.8)
    g.add_edge("a", "c", probability=0.7, outcomes={"b": 0.3}, features=[2.0, 2.0])
    g.add_edge("b", "c")
    return g


def test_failure_outcomes_compile_to_expected_P():
    world = ControllerGraph(failure_graph(), discount=0.9, goals=["c"])
    P = dense_transitions(world.mdp)
    expected = np.zeros((3, 2, 3))
    expected[0, 0] = [0.2, 0.8, 0.0]  # failed controller stays at a
    expected[0, 1] = [0.0, 0.3, 0.7]  # outcomes send the failure to b
    expected[1, 0] = [0.0, 0.0, 1.0]
    np.testing.assert_allclose(P, expected, atol=1e-15)
    np.testing.assert_array_equal(
        world.mdp.action_mask, [[True, True], [True, False], [False, False]]
    )
    np.testing.assert_array_equal(world.mdp.terminal, [False, False, True])
    # edge features override the vertex's; the vertex's are broadcast otherwise
    F = world.mdp.features
    np.testing.assert_array_equal(F[0, 0], [1.0, 0.0])
    np.testing.assert_array_equal(F[0, 1], [2.0, 2.0])
    np.testing.assert_array_equal(F[1, 0], [0.0, 1.0])
    assert world.n_states == 3 and world.n_actions == 2 and world.n_features == 2
    assert world.vertices == ["a", "b", "c"] and world.goals == ["c"]
    assert world.vertex_index("b") == 1
    assert world.discount == 0.9
    assert world.feature_names == ("f0", "f1")


def test_properties_features_xarray_and_repr():
    world = ControllerGraph(failure_graph(), goals=["c"], feature_names=["near", "far"])
    da = world.features
    assert da.dims == ("state", "action", "feature")
    assert list(da.coords["feature"].values) == ["near", "far"]
    np.testing.assert_array_equal(da.values, world.mdp.features)
    r = repr(world)
    assert r.startswith("ControllerGraph(") and "n_states=3" in r and "n_goals=1" in r
    assert world.graph.has_edge("a", "b")
    with pytest.raises(WorldError, match="'zzz' is not a vertex"):
        world.vertex_index("zzz")


def test_start_states_are_vertices():
    world = ControllerGraph(failure_graph(), goals=["c"], start_states=["b"])
    np.testing.assert_array_equal(world.mdp.start_states, [1])
    with pytest.raises(WorldError, match="start state 'q'"):
        ControllerGraph(failure_graph(), goals=["c"], start_states=["q"])


def test_auto_slots_follow_out_edge_order_and_explicit_slots_may_leave_gaps():
    g = nx.DiGraph()
    g.add_node(0, features=[1.0])
    g.add_node(1, features=[2.0])
    g.add_edge(0, 1)
    g.add_edge(0, 0)
    g.add_edge(1, 0)
    P = dense_transitions(ControllerGraph(g).mdp)
    np.testing.assert_array_equal(P[0, 0], [0, 1])  # first out-edge 0 -> 1 is slot 0
    np.testing.assert_array_equal(P[0, 1], [1, 0])

    g2 = nx.DiGraph()
    g2.add_node(0, features=[1.0])
    g2.add_node(1, features=[2.0])
    g2.add_edge(0, 1, action=2)
    g2.add_edge(1, 0, action=0)
    world = ControllerGraph(g2)
    assert world.n_actions == 3
    np.testing.assert_array_equal(
        world.mdp.action_mask, [[False, False, True], [True, False, False]]
    )


def test_multidigraph_with_several_self_loops():
    g = nx.MultiDiGraph()
    g.add_node("s", features=[0.0, 1.0])
    g.add_node("t", features=[1.0, 0.0])
    g.add_edge("s", "s", key="wait", action=0, features=[0.0, 0.0])
    g.add_edge("s", "s", key="spin", action=1, features=[1.0, 1.0])
    g.add_edge("s", "t", key="go", action=2, probability=0.5)
    g.add_edge("t", "s", key="back", action=0)
    world = ControllerGraph(g)
    P = dense_transitions(world.mdp)
    np.testing.assert_array_equal(P[0, 0], [1, 0])
    np.testing.assert_array_equal(P[0, 1], [1, 0])
    np.testing.assert_array_equal(P[0, 2], [0.5, 0.5])
    np.testing.assert_array_equal(world.mdp.features[0, 1], [1.0, 1.0])


def test_optimal_q_on_a_graph_matches_reference():
    world = ControllerGraph(failure_graph(), discount=0.9, goals=["c"])
    w = np.array([1.0, -0.5])
    np.testing.assert_allclose(
        planning.optimal_q(world, w), dense_optimal_q(world.mdp, w), atol=1e-9
    )


# --- errors -------------------------------------------------------------------------
def _graph_with(edge_attrs=None, vertex_features=((1.0, 0.0), (0.0, 1.0))):
    g = nx.DiGraph()
    g.add_node("a", features=list(vertex_features[0]))
    g.add_node("b", features=list(vertex_features[1]))
    g.add_edge("a", "b", **(edge_attrs or {}))
    g.add_edge("b", "a")
    return g


@pytest.mark.parametrize(
    ("attrs", "match"),
    [
        ({"probability": 1.5}, r"`probability` of edge \('a', 'b'\).*1.5"),
        ({"probability": -0.1}, r"`probability` of edge \('a', 'b'\).*-0.1"),
        ({"probability": float("nan")}, r"`probability` of edge \('a', 'b'\).*nan"),
        ({"probability": "high"}, r"`probability` of edge \('a', 'b'\).*'high'"),
        (
            {"features": [np.nan, 0.0]},
            r"`features` of edge \('a', 'b'\) must be finite.*features\[0\] = nan",
        ),
        ({"features": [1.0, 2.0, 3.0]}, r"`features` of edge \('a', 'b'\) have length 3"),
        ({"probability": 0.6, "outcomes": {"b": 0.1}}, r"edge \('a', 'b'\).*sum to 0.7"),
        (
            {"probability": 0.6, "outcomes": {"nowhere": 0.4}},
            r"`outcomes` of edge \('a', 'b'\): key 'nowhere' is not a vertex",
        ),
        ({"probability": 0.6, "outcomes": {"a": 1.4}}, r"`outcomes`\['a'\] of edge"),
        ({"probability": 0.6, "outcomes": [("a", 0.4)]}, r"`outcomes` of edge .* must be a dict"),
    ],
)
def test_bad_edges_raise_world_error_naming_the_edge(attrs, match):
    with pytest.raises(WorldError, match=match):
        ControllerGraph(_graph_with(attrs))


def test_bad_vertex_features():
    with pytest.raises(WorldError, match=r"`features` of vertex 'b' must be finite.*inf"):
        ControllerGraph(_graph_with(vertex_features=((1.0, 0.0), (np.inf, 0.0))))
    with pytest.raises(WorldError, match=r"`features` of vertex 'b' have length 3.*vertex 'a'.*2"):
        ControllerGraph(_graph_with(vertex_features=((1.0, 0.0), (0.0, 1.0, 2.0))))
    g = nx.DiGraph()
    g.add_node("a", features=[1.0])
    g.add_node("b")
    g.add_edge("a", "b")
    g.add_edge("b", "a")
    with pytest.raises(WorldError, match=r"edge \('b', 'a'\) has no `features`.*vertex 'b'"):
        ControllerGraph(g)


def test_dead_end_goal_with_edges_and_unknown_goal():
    g = _graph_with()
    g.add_node("c", features=[0.0, 0.0])
    with pytest.raises(WorldError, match=r"vertex 'c' has no outgoing edge and is not a goal"):
        ControllerGraph(g)
    assert ControllerGraph(g, goals=["c"]).mdp.terminal[2]
    with pytest.raises(WorldError, match=r"goal 'a' has 1 outgoing edge.*\('a', 'b'\)"):
        ControllerGraph(g, goals=["a", "c"])
    with pytest.raises(WorldError, match=r"goal 'z' is not a vertex"):
        ControllerGraph(g, goals=["z"])


@pytest.mark.parametrize("discount", [1.0, -0.1, float("nan"), "x"])
def test_bad_discount(discount):
    with pytest.raises(WorldError, match=r"`discount`.*\[0, 1\)"):
        ControllerGraph(_graph_with(), discount=discount)


def test_action_slot_errors():
    g = _graph_with({"action": 0})
    with pytest.raises(
        WorldError, match=r"edge \('b', 'a'\) has no `action`.*\('a', 'b'\) has one"
    ):
        ControllerGraph(g)
    g = _graph_with({"action": -1})
    g.edges["b", "a"]["action"] = 0
    with pytest.raises(WorldError, match=r"edge \('a', 'b'\) has `action` = -1"):
        ControllerGraph(g)
    g = nx.MultiDiGraph()
    g.add_node(0, features=[1.0])
    g.add_edge(0, 0, key="x", action=1)
    g.add_edge(0, 0, key="y", action=1)
    with pytest.raises(WorldError, match=r"key='x'.*key='y'.*both have `action` = 1 at vertex 0"):
        ControllerGraph(g)


def test_not_a_directed_graph_or_empty():
    with pytest.raises(TypeError, match="networkx.DiGraph.*got Graph"):
        ControllerGraph(nx.Graph())
    with pytest.raises(WorldError, match="no vertices"):
        ControllerGraph(nx.DiGraph())


def test_bad_feature_names():
    with pytest.raises(WorldError, match="`feature_names` must be 2 distinct strings"):
        ControllerGraph(_graph_with(), feature_names=["x"])


# --- from_arrays --------------------------------------------------------------------
def test_from_arrays_round_trips_a_dense_random_mdp():
    mdp = random_mdp(15, 4, 3, successors=4, drop_actions=True, n_terminal=2, rng=3)
    P = dense_transitions(mdp)
    world = ControllerGraph.from_arrays(
        P, mdp.features, mdp.discount, terminal=mdp.terminal, feature_names=["x", "y", "z"]
    )
    np.testing.assert_allclose(dense_transitions(world.mdp), P, atol=1e-15)
    np.testing.assert_array_equal(
        world.mdp.action_mask & ~mdp.terminal[:, None], mdp.action_mask & ~mdp.terminal[:, None]
    )
    np.testing.assert_array_equal(world.mdp.terminal, mdp.terminal)
    np.testing.assert_array_equal(world.mdp.features, mdp.features)
    assert world.feature_names == ("x", "y", "z")
    assert world.goals == [13, 14]
    w = np.array([0.5, -1.0, 0.2])
    np.testing.assert_allclose(planning.optimal_q(world, w), dense_optimal_q(mdp, w), atol=1e-8)


def test_sparse_and_dense_inputs_give_identical_arrays():
    mdp = random_mdp(20, 3, 2, successors=3, drop_actions=True, rng=7)
    P = dense_transitions(mdp)
    S, A = 20, 3
    flat = P.reshape(S * A, S)
    inputs = {
        "dense": P,
        "csr_matrix": sp.csr_matrix(flat),
        "csr_array": sp.csr_array(flat),
        "coo_array": sp.coo_array(flat),
        "list_sparse": [sp.csr_array(P[:, a, :]) for a in range(A)],
        "list_dense": [P[:, a, :] for a in range(A)],
    }
    ref = ControllerGraph.from_arrays(P, mdp.features, 0.9).mdp
    for name, T in inputs.items():
        got = ControllerGraph.from_arrays(T, mdp.features, 0.9).mdp
        for attr in ("indptr", "indices", "probs", "action_mask", "features"):
            np.testing.assert_array_equal(getattr(got, attr), getattr(ref, attr), err_msg=name)
    np.testing.assert_array_equal(ref.action_mask, mdp.action_mask)


def test_from_arrays_state_features_broadcast_and_terminal_rows_dropped():
    P = np.zeros((3, 2, 3))
    P[0, 0, 1] = 1.0
    P[0, 1, [0, 2]] = [0.25, 0.75]
    P[1, 0, 2] = 1.0
    P[2, :, 2] = 1.0  # absorbing self-loop of the terminal state is ignored
    feats = np.array([[1.0, 0.0], [0.0, 1.0], [5.0, 5.0]])
    world = ControllerGraph.from_arrays(P, feats, 0.5, terminal=np.array([False, False, True]))
    assert world.mdp.terminal[2] and not world.mdp.action_mask[2].any()
    assert world.mdp.indptr[-1] == 4 and np.diff(world.mdp.indptr)[4:].sum() == 0
    np.testing.assert_array_equal(world.mdp.features[:, 1], feats)
    np.testing.assert_array_equal(world.mdp.action_mask[:2], [[True, True], [True, False]])


def test_lazy_graph_has_the_right_edges_and_rebuilds_the_same_mdp():
    mdp = random_mdp(10, 3, 2, successors=3, drop_actions=True, n_terminal=1, rng=11)
    world = ControllerGraph.from_arrays(
        dense_transitions(mdp), mdp.features, 0.9, terminal=mdp.terminal
    )
    assert world._graph is None  # not built until asked for
    G = world.graph
    assert world.graph is G  # cached
    assert isinstance(G, nx.MultiDiGraph) and list(G.nodes) == list(range(10))
    assert G.number_of_edges() == int((mdp.action_mask & ~mdp.terminal[:, None]).sum())
    assert G.out_degree(9) == 0
    P = dense_transitions(mdp)
    for s, t, key, d in G.edges(keys=True, data=True):
        assert key == d["action"] and mdp.action_mask[s, key]
        assert t == int(np.argmax(P[s, key]))
        assert d["probability"] == pytest.approx(P[s, key, t])
        assert d["outcomes"] == pytest.approx(
            {int(x): P[s, key, x] for x in np.flatnonzero(P[s, key]) if x != t}
        )
        np.testing.assert_array_equal(d["features"], mdp.features[s, key])
    again = ControllerGraph(G, discount=world.discount, goals=world.goals)
    for attr in ("indptr", "indices", "probs", "action_mask", "terminal"):
        np.testing.assert_array_equal(
            getattr(again.mdp, attr), getattr(world.mdp, attr), err_msg=attr
        )
    live = world.mdp.action_mask & ~world.mdp.terminal[:, None]  # no edge carries the others
    np.testing.assert_array_equal(again.mdp.features[live], world.mdp.features[live])


def test_from_arrays_large_world_builds_no_graph():
    # its speed target (under 10 s) is in benchmarks/bench_worlds.py
    S, A, m = 100_000, 10, 3
    rng = np.random.default_rng(0)
    rows = np.repeat(np.arange(S * A), m)
    cols = (np.arange(S * A)[:, None] // A + np.arange(m)).ravel() % S  # distinct successors
    vals = np.full(S * A * m, 1.0 / m)
    T = sp.csr_array((vals, (rows, cols)), shape=(S * A, S))
    feats = rng.normal(size=(S, 2))
    world = ControllerGraph.from_arrays(T, feats, 0.9)
    assert world.n_states == S and world.n_actions == A and world.mdp.nnz == S * A * m
    assert world._graph is None


def test_from_arrays_errors():
    P = np.zeros((2, 2, 2))
    P[0, 0, 1] = 1.0
    P[1, 0, 0] = 1.0
    F = np.ones((2, 1))
    # the arrays are validated once, by CompiledMDP, whose messages name the row
    with pytest.raises(WorldError, match=r"row P\[s=0, a=1, :\] sums to 0"):
        ControllerGraph.from_arrays(P, F, action_mask=np.ones((2, 2), dtype=bool))
    with pytest.raises(
        WorldError, match=r"row P\[s=1, a=0, :\] has 1 entries.*action_mask is False"
    ):
        ControllerGraph.from_arrays(P, F, action_mask=np.array([[True, False], [False, False]]))
    bad = P.copy()
    bad[0, 0, 1] = 0.9
    with pytest.raises(WorldError, match=r"row P\[s=0, a=0, :\] sums to 0.9"):
        ControllerGraph.from_arrays(bad, F)
    bad = P.copy()
    bad[0, 0] = [1.5, -0.5]
    with pytest.raises(WorldError, match=r"P\[s=0, a=0, s'=1\] = -0.5 is negative"):
        ControllerGraph.from_arrays(bad, F)
    bad = P.copy()
    bad[1, 0, 0] = np.nan
    with pytest.raises(WorldError, match=r"`transitions` must be finite.*\[1, 0, 0\]"):
        ControllerGraph.from_arrays(bad, F)
    sparse_nan = sp.csr_array(np.array([[0.0, np.nan], [1.0, 0.0]]))
    with pytest.raises(WorldError, match=r"`probs` must be finite.*nan"):
        ControllerGraph.from_arrays(sparse_nan, F)
    with pytest.raises(WorldError, match=r"shape \(S \* A, S\).*\(3, 2\)"):
        ControllerGraph.from_arrays(sp.csr_array(np.ones((3, 2)) / 2), F)
    with pytest.raises(
        WorldError, match=r"`transitions`\[1\] must have shape \(S, S\) = \(2, 2\)"
    ):
        ControllerGraph.from_arrays([sp.eye_array(2), sp.eye_array(3)], F)
    with pytest.raises(WorldError, match=r"`features` of shape \(S, K\) must have S = 2"):
        ControllerGraph.from_arrays(P, np.ones((3, 1)))
    with pytest.raises(WorldError, match=r"\(S, A\) = \(2, 2\)"):
        ControllerGraph.from_arrays(P, np.ones((2, 3, 1)))
    with pytest.raises(WorldError, match=r"`features` must be finite"):
        ControllerGraph.from_arrays(P, np.array([[np.inf], [0.0]]))
    dead = P.copy()
    dead[1] = 0.0
    with pytest.raises(WorldError, match=r"state 1 has no outgoing edge \(no available action\)"):
        ControllerGraph.from_arrays(dead, F)
    with pytest.raises(WorldError, match=r"`terminal` must be a boolean array"):
        ControllerGraph.from_arrays(P, F, terminal=[1])
    with pytest.raises(WorldError, match=r"`discount` must lie in \[0, 1\), got 1.5"):
        ControllerGraph.from_arrays(P, F, 1.5)


# --- state and action labels --------------------------------------------------------------
def _named_graph(**kwargs):
    g = nx.DiGraph()
    g.add_edge("home", "dock", action=0, features=[1.0, 0.0])
    g.add_edge("home", "home", action=1, features=[0.0, 1.0])
    g.add_edge("dock", "home", action=0, features=[0.0, 0.0])
    return ControllerGraph(g, discount=0.9, **kwargs)


def test_state_and_action_labels():
    world = _named_graph(action_names=["go", "stay"])
    assert world.state_labels == ["home", "dock"] and world.state_index("dock") == 1
    assert world.action_names == ("go", "stay") and world.action_labels == ["go", "stay"]
    assert world.action_index("stay") == 1
    with pytest.raises(WorldError, match=r"'pier' is not a state label.*'home', 'dock'$"):
        world.state_index("pier")
    with pytest.raises(WorldError, match="'jump' is not an action label"):
        world.action_index("jump")
    with pytest.raises(WorldError, match=r"\[0\] is not a state label"):
        world.state_index([0])  # unhashable
    unnamed = _named_graph()
    assert unnamed.action_names is None and unnamed.action_labels == [0, 1]
    assert unnamed.action_index(1) == 1


def test_state_labels_are_truncated_in_messages():
    world = ControllerGraph.from_arrays(np.full((20, 1, 20), 1 / 20), np.ones((20, 1)), 0.9)
    assert world.state_labels == list(range(20))
    with pytest.raises(WorldError, match=r"0, 1, 2, 3, 4, 5, 6, 7, \.\.\. \(20 in all\)"):
        world.state_index(20)


@pytest.mark.parametrize("names", [["go"], ["go", "go"], ["go", ""], "go", ["go", 1]], ids=repr)
def test_bad_action_names(names):
    with pytest.raises(WorldError, match="`action_names` must be 2 distinct non-empty strings"):
        _named_graph(action_names=names)
    P = np.zeros((2, 2, 2))
    P[:, :, 0] = 1.0
    with pytest.raises(WorldError, match="`action_names` must be 2 distinct"):
        ControllerGraph.from_arrays(P, np.ones((2, 1)), 0.9, action_names=names)


def test_action_names_become_the_model_action_coords():
    import pm_birl

    world = _named_graph(action_names=["go", "stay"])
    demos = pm_birl.Demonstrations([0, 1], [1, 0])
    model = pm_birl.boltzmann_model(world, demos)
    assert list(model.coords["action"]) == ["go", "stay"]
