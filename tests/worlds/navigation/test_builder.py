"""Building navigation controller graphs: structure, determinism, reachability, bad input,
paths and rollouts, on a test-double scene and on the lobby / corridor / airport presets."""

import math

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402

from pm_birl.errors import DemonstrationError, ParameterError, WorldError  # noqa: E402
from pm_birl.planning import as_mdp, optimal_policy, policy_evaluation  # noqa: E402
from pm_birl.planning.rollout import simulate  # noqa: E402
from pm_birl.testing import DiskScene  # noqa: E402
from pm_birl.worlds.navigation.builder import (  # noqa: E402
    NavigationGraph,
    build_navigation_graph,
)
from pm_birl.worlds.navigation.controllers import POSQController, wrap_angle  # noqa: E402
from pm_birl.worlds.navigation.presets import airport, corridor, lobby  # noqa: E402

# 60 vertices bridge the 10 m scene with 2.2 m controllers (the 1.8 m default needs ~150)
SMALL = {"max_vertices": 60, "n_initial": 20, "connection_radius": 2.2}


@pytest.fixture(scope="module")
def nav() -> NavigationGraph:
    return build_navigation_graph(DiskScene(), rng=0, **SMALL)


def test_graph_structure(nav):
    scene = nav.scene
    c = POSQController()
    mdp = as_mdp(nav)
    assert mdp is nav.mdp
    S, A = nav.n_states, nav.n_actions
    assert 10 < S <= SMALL["max_vertices"]
    assert A <= 12
    assert mdp.terminal.tolist() == [s == nav.goal_vertex for s in range(S)]
    np.testing.assert_array_equal(nav.poses[nav.start_vertex], scene.start)
    np.testing.assert_array_equal(nav.poses[nav.goal_vertex, :2], scene.goal)
    assert scene.is_free(nav.poses[:, :2]).all()
    assert mdp.start_states.tolist() == [nav.start_vertex]
    assert nav.feature_names == scene.feature_names
    assert nav.discount == 0.99
    g = nav.graph
    for u in range(S):
        slots = sorted(d["action"] for _, _, d in g.out_edges(u, data=True))
        assert slots == list(range(g.out_degree(u)))
        assert mdp.action_mask[u].sum() == g.out_degree(u)
    for u, v, d in g.edges(data=True):
        traj = d["trajectory"]
        np.testing.assert_allclose(traj[0], nav.poses[u], rtol=0, atol=1e-12)
        end = np.hypot(*(traj[-1, :2] - nav.poses[v, :2]))
        if v == nav.goal_vertex:
            assert end <= scene.goal_radius + 1e-12
        else:
            assert end <= c.position_tolerance + 1e-12
            assert abs(wrap_angle(traj[-1, 2] - nav.poses[v, 2])) <= c.heading_tolerance
        assert scene.is_free(traj[:, :2]).all()
        assert 0.5 <= d["probability"] <= 1.0
        assert d["duration"] == pytest.approx((traj.shape[0] - 1) * c.dt)
        np.testing.assert_allclose(d["features"], scene.path_features(traj, c.dt))
        a = d["action"]
        assert nav.targets[u, a] == v
        np.testing.assert_array_equal(nav.trajectory(u, a), traj)
        assert mdp.features[u, a].tolist() == pytest.approx(list(d["features"]))
    # headings of sampled vertices point at the goal (heading="goal")
    sampled = [s for s in range(S) if s not in (nav.start_vertex, nav.goal_vertex)]
    d = scene.goal[None, :] - nav.poses[sampled, :2]
    np.testing.assert_allclose(nav.poses[sampled, 2], np.arctan2(d[:, 1], d[:, 0]))


def test_every_vertex_reaches_the_goal_and_the_policy_path(nav):
    w = np.array([0.0, -1.0])  # shortest expected time
    pi = optimal_policy(nav, w)
    V = policy_evaluation(nav, pi, w)
    assert np.all(np.isfinite(V))
    assert np.all(V[np.arange(nav.n_states) != nav.goal_vertex] < 0)
    verts, acts = nav.vertex_path(pi)
    assert verts[0] == nav.start_vertex and verts[-1] == nav.goal_vertex
    assert len(acts) == len(verts) - 1
    path = nav.path(pi)
    assert path.shape[1] == 3
    np.testing.assert_array_equal(path[0], nav.scene.start)
    assert np.hypot(*(path[-1, :2] - nav.scene.goal)) <= nav.scene.goal_radius
    assert path.shape[0] == 1 + sum(
        nav.trajectory(u, a).shape[0] - 1 for u, a in zip(verts, acts, strict=False)
    )
    np.testing.assert_array_equal(nav.path(vertices=verts), path)
    # a straight-line lower bound on the travel time
    dist = np.hypot(*(nav.scene.goal - nav.scene.start[:2]))
    total = sum(nav.durations[u, a] for u, a in zip(verts, acts, strict=False))
    assert total >= (dist - nav.scene.goal_radius) / POSQController().v_max


def test_rollout_is_reproducible_and_ends_at_the_goal(nav):
    pi = optimal_policy(nav, [0.0, -1.0])
    s1, a1 = nav.rollout(pi, rng=5)
    s2, a2 = nav.rollout(pi, rng=5)
    np.testing.assert_array_equal(s1, s2)
    np.testing.assert_array_equal(a1, a2)
    assert s1[0] == nav.start_vertex and s1[-1] == nav.goal_vertex
    assert len(a1) == len(s1) - 1
    for s, a, t in zip(s1[:-1], a1, s1[1:], strict=True):
        assert t in (s, nav.targets[s, a])  # success, or the failed controller stays


def test_path_and_rollout_errors(nav):
    with pytest.raises(WorldError, match="exactly one"):
        nav.path()
    with pytest.raises(WorldError, match="not joined"):
        nav.path(vertices=[nav.start_vertex, nav.start_vertex])
    with pytest.raises(WorldError, match="`policy`"):
        nav.vertex_path(np.zeros(3, dtype=np.int64))
    with pytest.raises(WorldError, match="not available"):
        nav.trajectory(nav.goal_vertex, 0)
    pi = optimal_policy(nav, [0.0, -1.0])
    with pytest.raises(ParameterError, match="`rng`"):
        nav.rollout(pi, rng=None)
    with pytest.raises(ParameterError, match="`max_steps`"):
        nav.rollout(pi, rng=0, max_steps=0)


def test_same_seed_same_graph_other_seed_other_graph(nav, capsys):
    # the progress bar, asked for, draws the growth and changes nothing of the graph
    again = build_navigation_graph(DiskScene(), rng=0, progressbar=True, **SMALL)
    lines = capsys.readouterr().err.splitlines()
    assert lines and all(line.startswith("navigation graph") for line in lines)
    assert "connecting the initial vertices" in lines[0]
    assert "/60 " in lines[-1] and "controllers" in lines[-1]  # of max_vertices
    np.testing.assert_array_equal(again.poses, nav.poses)
    np.testing.assert_array_equal(again.mdp.features, nav.mdp.features)
    np.testing.assert_array_equal(again.mdp.probs, nav.mdp.probs)
    np.testing.assert_array_equal(again.mdp.indices, nav.mdp.indices)
    other = build_navigation_graph(DiskScene(), rng=1, **SMALL)
    assert other.poses.shape != nav.poses.shape or not np.array_equal(other.poses, nav.poses)


def test_progressbar_must_be_a_bool_or_none():
    with pytest.raises(ParameterError, match="`progressbar` must be True, False or None"):
        build_navigation_graph(DiskScene(), rng=0, progressbar="on", **SMALL)


def test_goal_unreachable_names_the_parameters():
    with pytest.raises(WorldError, match="goal unreachable.*max_vertices.*connection_radius"):
        build_navigation_graph(DiskScene(wall=True), rng=0, max_vertices=40, n_initial=20)


def test_demonstrations_seed_the_vertices():
    scene = DiskScene()
    t = np.linspace(0, 1, 200)
    xs, ys = 1.0 + 7.5 * t, 1.0 + 0.5 * t
    demo = np.column_stack([xs, ys, np.full_like(t, math.atan2(0.5, 7.5))])
    nav = build_navigation_graph(
        scene, rng=2, demonstrations=[demo], max_vertices=60, connection_radius=2.2
    )
    # every demonstration vertex kept its pose: some vertex lies on the demo line
    on_line = [
        s
        for s in range(nav.n_states)
        if s != nav.start_vertex and np.min(np.hypot(*(demo[:, :2] - nav.poses[s, :2]).T)) < 1e-9
    ]
    assert len(on_line) >= 8
    np.testing.assert_allclose(nav.poses[on_line, 2], demo[0, 2])
    with pytest.raises(DemonstrationError, match=r"`demonstrations`\[0\]"):
        build_navigation_graph(scene, rng=0, demonstrations=[demo[:, :2]])
    through = np.column_stack([np.linspace(2, 8, 50), np.full(50, 5.0), np.zeros(50)])
    with pytest.raises(DemonstrationError, match="not free"):
        build_navigation_graph(scene, rng=0, demonstrations=[through])


def test_time_feature_and_weights():
    scene = DiskScene()
    scene.feature_names = ("proximity",)
    scene.path_features = lambda path, dt: DiskScene.path_features(scene, path, dt)[:1]
    nav = build_navigation_graph(scene, rng=3, time_feature="time", weights=[-1.0, -1.0], **SMALL)
    assert nav.feature_names == ("proximity", "time")
    for _u, _v, d in nav.graph.edges(data=True):
        assert d["features"][1] == d["duration"]
    with pytest.raises(ParameterError, match="`time_feature`"):
        build_navigation_graph(scene, rng=0, time_feature="proximity")
    with pytest.raises(ParameterError, match="`weights`"):
        build_navigation_graph(scene, rng=0, weights=[1.0, 2.0, 3.0])


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"connection_radius": 0.0}, "connection_radius"),
        ({"min_separation": -1.0}, "min_separation"),
        ({"exploration_threshold": float("nan")}, "exploration_threshold"),
        ({"best_policy_probability": 1.5}, "best_policy_probability"),
        ({"min_success": 0.0}, "min_success"),
        ({"max_vertices": 2}, "max_vertices"),
        ({"samples_per_round": 0}, "samples_per_round"),
        ({"vertices_per_round": 1.0}, "vertices_per_round"),
        ({"max_edges": 0}, "max_edges"),
        ({"max_out_degree": 0}, "max_out_degree"),
        ({"duration_range": (5.0, 1.0)}, "duration_range"),
        ({"duration_range": (0.0, 50.0)}, "duration_range"),
        ({"heading": "north"}, "heading"),
        ({"controller": "posq"}, "controller"),
        ({"demo_spacing": 0}, "demo_spacing"),
        ({"n_initial": -1}, "n_initial"),
        ({"rng": None}, "rng"),
    ],
)
def test_bad_build_parameters(kwargs, name):
    kwargs = {"rng": 0, **kwargs}
    with pytest.raises(ParameterError, match=f"`{name}`"):
        build_navigation_graph(DiskScene(), **kwargs)


@pytest.mark.parametrize("discount", [1.0, -0.1, 1.5])
def test_a_bad_discount_is_a_world_error_as_in_every_world(discount):
    # one class for a world's discount: GridWorld, ControllerGraph, CompiledMDP, OptimalQ
    with pytest.raises(WorldError, match=r"`discount` must lie in \[0, 1\)"):
        build_navigation_graph(DiskScene(), rng=0, discount=discount)


def test_exploitation_concentrates_samples_on_the_best_path():
    """With best_policy_probability = 1 new vertices lie nearer the straight start-goal line
    (the best path around a disc centred off it) than with pure exploration."""
    scene = DiskScene()

    def spread(p):
        nav = build_navigation_graph(scene, rng=4, best_policy_probability=p, **SMALL)
        verts, _ = nav.vertex_path(optimal_policy(nav, [0.0, -1.0]))
        best = nav.poses[verts, :2]
        d = np.hypot(*(nav.poses[:, None, :2] - best[None, :, :]).transpose(2, 0, 1))
        return np.median(d.min(axis=1))

    assert spread(1.0) < spread(0.0)


def test_plot_draws_vertices_edges_and_policy(nav):
    pi = optimal_policy(nav, [0.0, -1.0])
    ax = nav.plot(policy=pi)
    assert isinstance(ax, Axes)
    assert len(ax.collections) >= 2  # trajectories and heading arrows
    assert any(line.get_label() == "policy" for line in ax.lines)
    plt.close(ax.figure)


@pytest.mark.parametrize("preset", [lobby, airport])
def test_presets_build_a_small_reachable_graph(preset):
    scene = preset(rng=0)
    nav = build_navigation_graph(scene, rng=0, max_vertices=60)
    assert nav.n_states <= 60
    w = np.zeros(len(nav.feature_names))
    w[nav.feature_names.index("time")] = -1.0
    verts, _ = nav.vertex_path(optimal_policy(nav, w))
    assert verts[-1] == nav.goal_vertex
    ax = nav.plot(policy=optimal_policy(nav, w))
    plt.close(ax.figure)


@pytest.mark.slow
@pytest.mark.parametrize("preset", [lobby, corridor, airport])
def test_presets_default_build_is_small(preset):
    # its speed target (under 120 s) is in benchmarks/bench_worlds.py --builds
    nav = build_navigation_graph(preset(rng=0), rng=0)
    assert 100 <= nav.n_states <= 300
    w = np.zeros(len(nav.feature_names))
    w[nav.feature_names.index("time")] = -1.0
    verts, _ = nav.vertex_path(optimal_policy(nav, w))
    assert verts[-1] == nav.goal_vertex


def test_rollout_is_the_one_rollout_loop(nav):
    # the same seed and policy give the same episode as planning.rollout.simulate
    pi = optimal_policy(nav, [0.0, -1.0])
    onehot = np.zeros((1, nav.n_states, nav.n_actions))
    live = np.flatnonzero(~nav.mdp.terminal)
    onehot[0, live, pi[live]] = 1.0
    run = simulate(
        nav.mdp.arrays,
        onehot,
        np.array([nav.start_vertex]),
        n_trajectories=1,
        horizon=1000,
        rng=np.random.default_rng(11),
    )
    states, actions = nav.rollout(pi, rng=11)
    np.testing.assert_array_equal(states, np.append(run.states, run.last_states))
    np.testing.assert_array_equal(actions, run.actions)
