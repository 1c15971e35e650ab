"""Behaviour weights, scenes, experts and behaviour metrics of navigation behaviours."""

import math

import numpy as np
import pandas as pd
import pytest

from pm_birl.errors import ParameterError, WorldError
from pm_birl.experiments.behaviours import (
    BEHAVIOURS,
    METRIC_NAMES,
    behaviour_scene,
    behaviour_weights,
    behaviours_for,
    demonstration_paths,
    expert_demonstrations,
    expert_policy,
    metric_distances,
    metrics_table,
    path_metrics,
    policy_metrics,
)
from pm_birl.experiments.navigation import SCENE_FEATURES
from pm_birl.worlds.navigation.builder import build_navigation_graph
from pm_birl.worlds.navigation.presets import corridor

LOBBY = SCENE_FEATURES["lobby"]


def test_behaviour_weights_are_negated_paper_costs_plus_time():
    np.testing.assert_allclose(behaviour_weights("polite", LOBBY), [-2.0, -1.35, -0.002, -0.1])
    np.testing.assert_allclose(behaviour_weights("rude", LOBBY, time_cost=0.0), [0, 0, -0.5, 0])
    w = behaviour_weights("merge", SCENE_FEATURES["corridor"], time_cost=0.25)
    np.testing.assert_allclose(w, [-0.0001, -12.75, -0.0023, -0.25])


def test_behaviour_weights_bad_input():
    with pytest.raises(ParameterError, match="`behaviour` must be one of"):
        behaviour_weights("shy", LOBBY)
    with pytest.raises(ParameterError, match="lacks"):
        behaviour_weights("polite", SCENE_FEATURES["corridor"])
    with pytest.raises(ParameterError, match="`time_cost` must be a finite number >= 0"):
        behaviour_weights("rude", LOBBY, time_cost=-1.0)
    with pytest.raises(ParameterError, match="needs a 'time' feature"):
        behaviour_weights("rude", ("relation", "social", "goal_deviation"), time_cost=0.1)


def test_behaviours_for_each_scene():
    assert behaviours_for(LOBBY) == ("polite", "sociable", "rude")
    assert behaviours_for(SCENE_FEATURES["corridor"]) == ("merge", "no_merge")
    # the airport has the paper's features, so the paper's five behaviours
    assert behaviours_for(SCENE_FEATURES["airport"]) == BEHAVIOURS[:5]
    assert BEHAVIOURS[:5] == ("polite", "sociable", "rude", "merge", "no_merge")
    assert behaviours_for(SCENE_FEATURES["street"]) == ("slipstream", "direct")


def test_street_behaviour_weights():
    street = SCENE_FEATURES["street"]  # social, slipstream, goal_deviation, time
    np.testing.assert_allclose(behaviour_weights("slipstream", street), [-0.5, -2.0, -0.05, -0.1])
    np.testing.assert_allclose(behaviour_weights("direct", street), [0.0, 0.0, -0.5, -0.1])
    with pytest.raises(ParameterError, match="lacks \\['slipstream'\\]"):
        behaviour_weights("slipstream", ("social", "goal_deviation", "time"))


@pytest.mark.parametrize("name", ["lobby", "corridor", "airport", "street"])
def test_behaviour_scene_is_static_and_has_the_declared_features(name):
    sc = behaviour_scene(name, rng=3, crossing_pair=name == "lobby")
    assert not sc.moving
    assert sc.feature_names == SCENE_FEATURES[name]


def test_lobby_crossing_pair_straddles_the_straight_line():
    with_pair = behaviour_scene("lobby", rng=0)
    without = behaviour_scene("lobby", rng=0, crossing_pair=False)
    assert len(with_pair.people) == len(without.people) + 2
    a, b = with_pair.relations[-1]
    np.testing.assert_allclose(with_pair.people.positions[[a, b]], [[5.0, 4.4], [5.0, 5.6]])
    # the straight line from start to goal cuts the pair's segment in the middle
    straight = np.column_stack([np.linspace(1, 9, 81), np.full(81, 5.0), np.zeros(81)])
    m = path_metrics(with_pair, straight, 0.1)
    assert m["group_time"] > 0
    assert m["min_distance"] <= 0.6 + 1e-9


def test_behaviour_scene_bad_input():
    with pytest.raises(ParameterError, match="`scene` must be one of"):
        behaviour_scene("mall", rng=0)
    with pytest.raises(ParameterError, match="`crossing_pair` must be True or False"):
        behaviour_scene("lobby", rng=0, crossing_pair=1)


def test_path_metrics_by_hand():
    sc = behaviour_scene("lobby", rng=0)
    # 2 m along y = 5 ending at x = 4.6, just in front of the crossing pair's segment
    path = np.column_stack([np.linspace(2.6, 4.6, 21), np.full(21, 5.0), np.zeros(21)])
    m = path_metrics(sc, path, 0.1)
    assert set(m) == set(METRIC_NAMES)
    assert m["path_length"] == pytest.approx(2.0)
    assert m["time_to_goal"] == pytest.approx(2.0)
    d = np.hypot(*(path[:, None, :2] - sc.people.positions[None]).transpose(2, 0, 1))
    assert m["min_distance"] == pytest.approx(d.min())
    assert math.isnan(m["flow_alignment"])  # the lobby has no flow: undefined, and says why
    assert set(m.undefined) == {"flow_alignment"}
    assert "no flow region" in m.undefined["flow_alignment"]
    # the wake is defined on every static scene: 0 here, where the path meets no walker's wake
    assert m["wake_time"] == 0.0
    single = path_metrics(sc, path[:1], 0.1)
    assert single["path_length"] == 0 and single["time_to_goal"] == 0
    assert single["intrusion_time"] == 0 and single["group_time"] == 0


def test_flow_alignment_with_and_against_the_flow():
    sc = corridor(rng=0, moving=False)
    along = np.column_stack([np.linspace(1, 8, 50), np.full(50, 3.75), np.zeros(50)])
    against = along.copy()
    against[:, 2] = np.pi
    assert path_metrics(sc, along, 0.1)["flow_alignment"] == pytest.approx(1.0)
    assert path_metrics(sc, against, 0.1)["flow_alignment"] == pytest.approx(-1.0)
    assert path_metrics(sc, along, 0.1).undefined == {}
    upper = along.copy()
    upper[:, 1] = 6.5  # the upper lane is outside the flow region
    m = path_metrics(sc, upper, 0.1)
    assert math.isnan(m["flow_alignment"])
    assert set(m.undefined) == {"flow_alignment"}
    assert "never enters a flow region" in m.undefined["flow_alignment"]


def test_metrics_table_keeps_the_reasons_of_its_nans():
    """NaN rows carry their reason into the table; a plain row (a mean over paths) takes
    the one scene-level reason given for the same metric."""
    from pm_birl.experiments.behaviour_metrics import BehaviourMetrics, undefined_notes

    sc = behaviour_scene("lobby", rng=0)
    path = np.column_stack([np.linspace(2.6, 4.6, 21), np.full(21, 5.0), np.zeros(21)])
    looping = BehaviourMetrics(
        dict.fromkeys(METRIC_NAMES, math.nan), dict.fromkeys(METRIC_NAMES, "it loops")
    )
    plain = dict(path_metrics(sc, path, 0.1))  # a dict: no reasons of its own
    table = metrics_table({"a": path_metrics(sc, path, 0.1), "mean": plain, "loop": looping})
    undefined = table.attrs["undefined"]
    assert set(undefined) == set(METRIC_NAMES)  # the looping row is NaN everywhere
    assert undefined["flow_alignment"]["a"] == undefined["flow_alignment"]["mean"]
    assert "no flow region" in undefined["flow_alignment"]["a"]
    assert undefined["wake_time"] == {"loop": "it loops"}
    notes = undefined_notes(table)
    assert any(
        n.startswith("flow_alignment is NaN (a, mean): the scene has no flow") for n in notes
    )
    assert "wake_time is NaN (loop): it loops" in notes
    assert undefined_notes(metrics_table({"a": dict.fromkeys(METRIC_NAMES, 1.0)})) == []


def test_wake_time_behind_the_street_walkers():
    sc = behaviour_scene("street", rng=0)
    x0, y0 = sc.people.positions[1]  # the middle walker, heading +x
    # 2 m straight along the walker's line, from 2.5 m to 0.5 m behind them
    behind = np.column_stack([np.linspace(x0 - 2.5, x0 - 0.5, 21), np.full(21, y0), np.zeros(21)])
    m = path_metrics(sc, behind, 0.1)
    wake = 1 - sc.feature_rates(behind)[:, sc.feature_names.index("slipstream")]
    inside = (wake >= math.exp(-0.5)).astype(float)
    assert m["wake_time"] == pytest.approx(0.1 * (inside.sum() - 0.5 * (inside[0] + inside[-1])))
    assert m["wake_time"] >= 0.8  # the wake is 1.5 m behind, 2 x 0.75 m sigma long
    backwards = behind.copy()
    backwards[:, 2] = np.pi  # the same poses facing against the walker: no wake
    assert path_metrics(sc, backwards, 0.1)["wake_time"] == 0.0


def test_path_metrics_bad_input():
    sc = behaviour_scene("lobby", rng=0)
    with pytest.raises(ParameterError, match="`path` must be a finite"):
        path_metrics(sc, np.zeros((4, 2)), 0.1)
    with pytest.raises(ParameterError, match="`dt` must be a finite number > 0"):
        path_metrics(sc, np.zeros((4, 3)), 0.0)
    with pytest.raises(WorldError, match="static scene"):
        path_metrics(corridor(rng=0, moving=True), np.zeros((4, 3)) + [1, 6.5, 0], 0.1)


def test_metric_distances_scale_by_spread_and_skip_constant_metrics():
    rows = {
        "a": dict.fromkeys(METRIC_NAMES, 0.0) | {"path_length": 10.0, "flow_alignment": np.nan},
        "b": dict.fromkeys(METRIC_NAMES, 0.0) | {"path_length": 20.0, "flow_alignment": np.nan},
    }
    rows["b"]["min_distance"] = 2.0
    experts = metrics_table(rows)
    assert isinstance(experts, pd.DataFrame) and list(experts.columns) == list(METRIC_NAMES)
    x = dict(rows["a"]) | {"path_length": 12.5, "min_distance": 0.5}
    d = metric_distances(x, experts)
    # two metrics vary: path_length (spread 10) and min_distance (spread 2)
    assert d["a"] == pytest.approx(math.sqrt((0.25**2 + 0.25**2) / 2))
    assert d["b"] == pytest.approx(math.sqrt((0.75**2 + 0.75**2) / 2))
    assert metric_distances(x | {"path_length": np.nan}, experts) == {
        "a": math.inf,
        "b": math.inf,
    }


def test_metric_distances_bad_input():
    one = metrics_table({"a": dict.fromkeys(METRIC_NAMES, 1.0)})
    with pytest.raises(ParameterError, match="at least two rows"):
        metric_distances(dict.fromkeys(METRIC_NAMES, 1.0), one)
    same = metrics_table(
        {"a": dict.fromkeys(METRIC_NAMES, 1.0), "b": dict.fromkeys(METRIC_NAMES, 1.0)}
    )
    with pytest.raises(ParameterError, match="no behaviour metric differs"):
        metric_distances(dict.fromkeys(METRIC_NAMES, 1.0), same)


@pytest.fixture(scope="module")
def nav():
    return build_navigation_graph(
        behaviour_scene("lobby", rng=0), rng=1, max_vertices=70, n_initial=40
    )


def test_expert_policy_rows(nav):
    w = behaviour_weights("sociable", nav.feature_names)
    pol = expert_policy(nav, w, rationality=5.0)
    live = ~nav.mdp.terminal
    np.testing.assert_allclose(pol[live].sum(axis=1), 1.0)
    assert (pol[~nav.mdp.action_mask] == 0).all()
    greedy = expert_policy(nav, w, rationality=None)
    assert set(np.unique(greedy)) <= {0.0, 1.0}
    with pytest.raises(ParameterError, match="`rationality` must be None"):
        expert_policy(nav, w, rationality=0.0)


def test_expert_demonstrations_reach_the_goal_and_differ_by_behaviour(nav):
    paths = {}
    for b in ("polite", "rude"):
        w = behaviour_weights(b, nav.feature_names)
        demos = expert_demonstrations(nav, w, n_demonstrations=4, rationality=20.0, rng=0)
        assert demos.n_trajectories == 4
        assert (
            demos.states[np.r_[True, np.diff(demos.trajectory) != 0]] == nav.start_vertex
        ).all()
        shown = demonstration_paths(nav, demos, horizon=100)
        assert all(ok for _, ok in shown)
        for p, _ in shown:
            assert np.hypot(*(p[-1, :2] - nav.scene.goal)) <= nav.scene.goal_radius + 1e-6
        paths[b] = policy_metrics(nav, w)[0]
    # polite keeps further from people than rude, and takes longer
    assert paths["polite"]["min_distance"] > paths["rude"]["min_distance"]
    assert paths["polite"]["time_to_goal"] > paths["rude"]["time_to_goal"]


@pytest.mark.parametrize("seed", range(5))
def test_slipstream_expert_follows_the_walkers_and_direct_does_not(seed):
    from pm_birl.experiments.navigation import NavigationExperiment

    exp = NavigationExperiment(behaviour="slipstream", scene="street", seed=seed)
    s_scene, s_graph, _, _ = np.random.SeedSequence(seed).spawn(4)
    sc = behaviour_scene("street", rng=np.random.default_rng(s_scene))
    nav = build_navigation_graph(sc, rng=np.random.default_rng(s_graph), **exp.graph_kwargs())
    slip = policy_metrics(nav, behaviour_weights("slipstream", nav.feature_names))[0]
    direct = policy_metrics(nav, behaviour_weights("direct", nav.feature_names))[0]
    assert slip["wake_time"] >= 2.0 and direct["wake_time"] == 0.0
    assert slip["path_length"] > direct["path_length"]


def test_expert_demonstrations_bad_input(nav):
    w = behaviour_weights("rude", nav.feature_names)
    with pytest.raises(ParameterError, match="`n_demonstrations` must be an integer >= 1"):
        expert_demonstrations(nav, w, n_demonstrations=0, rationality=1.0, rng=0)
    with pytest.raises(ParameterError, match="`horizon` must be an integer >= 1"):
        expert_demonstrations(nav, w, n_demonstrations=1, rationality=1.0, horizon=0, rng=0)
    with pytest.raises(ParameterError, match="`rng` must be"):
        expert_demonstrations(nav, w, n_demonstrations=1, rationality=1.0, rng=None)


def test_policy_metrics_of_a_looping_policy_are_nan(nav):
    m, path = policy_metrics(nav, np.zeros(nav.mdp.n_features))  # all ties: slot 0 loops
    if path is None:
        assert all(math.isnan(v) for v in m.values())
        assert set(m.undefined) == set(METRIC_NAMES)
        assert all("loops without reaching the goal" in w for w in m.undefined.values())
    else:  # ties happened to lead to the goal
        assert m["time_to_goal"] > 0


@pytest.mark.parametrize("name", ["lobby", "corridor", "airport", "street"])
def test_preset_graphs_are_small_and_reach_the_goal(name):
    from pm_birl.experiments.navigation import NavigationExperiment

    behaviour = {"corridor": "merge", "street": "slipstream"}.get(name, "rude")
    exp = NavigationExperiment(scene=name, behaviour=behaviour)
    sc = behaviour_scene(name, rng=0, crossing_pair=exp.crossing_pair)
    nav = build_navigation_graph(sc, rng=0, **exp.graph_kwargs())
    assert nav.n_states <= 300
    w = exp.generating_weights
    m, path = policy_metrics(nav, w)
    assert path is not None
    assert np.hypot(*(path[-1, :2] - sc.goal)) <= sc.goal_radius + 1e-6


def test_airport_weights_on_all_eight_features():
    from pm_birl.experiments.behaviours import AIRPORT_COSTS, airport_weights
    from pm_birl.worlds.navigation.features import ALL_FEATURE_NAMES

    W = {b: airport_weights(b) for b in AIRPORT_COSTS}
    assert tuple(W) == ("polite", "sociable", "rude", "merge", "no_merge", "slipstream", "direct")
    # relation, social, goal_deviation, density, flow_heading, goal_distance, time, slipstream
    np.testing.assert_allclose(W["polite"], [-2.0, -1.35, -0.002, 0, 0, 0, -0.1, 0])
    np.testing.assert_allclose(W["merge"], [0, 0, 0, -0.0001, -12.75, -0.0023, -0.1, 0])
    np.testing.assert_allclose(W["slipstream"], [0, -0.5, -0.05, 0, 0, 0, -0.1, -2.0])
    np.testing.assert_allclose(W["direct"], [0, -0.5, -0.05, 0, 0, 0, -2.1, 0])
    names = list(W)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            assert not np.allclose(W[a], W[b]), (a, b)
    # direct is slipstream without the wake: they pay the same outside every wake
    phi = np.random.default_rng(0).uniform(0, 3, size=8)
    phi[ALL_FEATURE_NAMES.index("slipstream")] = phi[ALL_FEATURE_NAMES.index("time")]
    assert W["direct"] @ phi == pytest.approx(W["slipstream"] @ phi)
    # the order of the features is the caller's; the time cost adds to direct's own
    order = ("time", "slipstream", "social", "relation", "goal_deviation")
    np.testing.assert_allclose(
        airport_weights("direct", order, time_cost=0.5), [-2.5, 0, -0.5, 0, -0.05]
    )
    with pytest.raises(ParameterError, match="`behaviour` must be one of"):
        airport_weights("shy")
    with pytest.raises(ParameterError, match="lacks \\['density', 'flow_heading'"):
        airport_weights("merge", ("relation", "social", "time"))
    with pytest.raises(ParameterError, match="lacks 'time'"):
        airport_weights("rude", ("goal_deviation",))
    with pytest.raises(ParameterError, match="`time_cost` must be"):
        airport_weights("rude", time_cost=-0.1)


@pytest.fixture(scope="module")
def airport_nav():
    from pm_birl.experiments.behaviours import airport_scene

    s_scene, s_graph = np.random.SeedSequence(0).spawn(2)
    sc = airport_scene(rng=np.random.default_rng(s_scene), moving=False)
    assert not sc.moving and len(sc.people) == 21
    return build_navigation_graph(
        sc, rng=np.random.default_rng(s_graph), n_initial=80, max_vertices=150
    )


def test_airport_behaviours_drive_different_paths(airport_nav):
    from pm_birl.experiments.behaviours import AIRPORT_COSTS, airport_weights

    names = airport_nav.feature_names
    m = {b: policy_metrics(airport_nav, airport_weights(b, names))[0] for b in AIRPORT_COSTS}
    # rude cuts through the crossing group, sociable and polite do not; polite keeps out of
    # personal spaces most, rude least
    assert m["rude"]["group_time"] > 1.0
    assert m["sociable"]["group_time"] == m["polite"]["group_time"] == 0.0
    assert m["polite"]["intrusion_time"] < m["sociable"]["intrusion_time"]
    assert m["sociable"]["intrusion_time"] < m["rude"]["intrusion_time"]
    # merge walks with the flow; slipstream spends seconds in wakes, direct none
    assert m["merge"]["flow_alignment"] > m["no_merge"]["flow_alignment"] + 0.1
    assert m["slipstream"]["wake_time"] > m["direct"]["wake_time"] + 2.0
    assert all(math.isfinite(r["time_to_goal"]) for r in m.values())
