"""The time-expanded controller graph of a moving scene (pm_birl.worlds.navigation.timed)."""

from __future__ import annotations

import numpy as np
import pytest

from pm_birl.errors import ParameterError, WorldError
from pm_birl.planning import optimal_policy, optimal_q, policy_iteration
from pm_birl.worlds.graph import ControllerGraph
from pm_birl.worlds.navigation import (
    NavigationGraph,
    People,
    Scene,
    SocialForceModel,
    build_navigation_graph,
    presets,
)
from pm_birl.worlds.navigation.timed import (
    Replanner,
    TimedGraph,
    build_timed_graph,
    fastest_time,
    predict_crowd,
)

W = np.array([-3.0, -0.1, -0.1])  # social, goal_deviation, time


def _walker_scene(*, moving: bool = True) -> Scene:
    """A walker crossing the robot's straight line (y = 5) at x = 5 about when the robot
    gets there: from (5, 0.5) walking +y at 0.7 m/s, at the line after about 6.4 s."""
    return Scene(
        (10.0, 10.0),
        (1.0, 5.0, 0.0),
        (9.0, 5.0),
        people=People(np.array([[5.0, 0.5]]), np.array([np.pi / 2]), np.array([0.7])),
        feature_names=("social", "goal_deviation", "time"),
        crowd=SocialForceModel() if moving else None,
    )


@pytest.fixture(scope="module")
def walker():
    scene = _walker_scene()
    nav = build_navigation_graph(scene, rng=0, max_vertices=80, n_initial=50, progressbar=False)
    return nav, build_timed_graph(nav)


@pytest.fixture(scope="module")
def static():
    scene = _walker_scene(moving=False)
    nav = build_navigation_graph(scene, rng=0, max_vertices=60, n_initial=40, progressbar=False)
    return nav, build_timed_graph(nav, n_slices=6)


def _greedy_pairs(timed: TimedGraph, Q: np.ndarray) -> list[tuple[int, int]]:
    s, pairs = timed.start_state, []
    while not timed.mdp.terminal[s] and len(pairs) < 200:
        a = int(np.argmax(Q[s]))
        pairs.append((timed.vertex_of(s), a))
        s = timed.successor(s, a)
    return pairs


def _cost_in_moving_scene(timed: TimedGraph, pairs) -> tuple[np.ndarray, float]:
    """Features of a sequence of (vertex, action) driven at their real times."""
    scene, dt, t, total = timed.scene, timed.nav.dt, 0.0, 0.0
    for v, a in pairs:
        tr = timed.trajectory(v, a)
        total = total + scene.path_features(tr, dt, t0=t)
        t += (tr.shape[0] - 1) * dt
    return total, t


def test_is_a_controller_graph_with_time_in_the_state(walker):
    nav, timed = walker
    assert isinstance(timed.world, ControllerGraph)
    S, K = nav.n_states, timed.n_slices
    assert timed.n_states == K * S == timed.mdp.n_states
    assert timed.n_actions == nav.n_actions + 1 and timed.wait_action == nav.n_actions
    assert timed.feature_names == nav.feature_names
    # the default horizon: twice the fastest path, at least 20 slices
    assert timed.horizon >= 2 * fastest_time(nav) - timed.slice
    # (vertex, time) <-> state
    s = timed.state(7, 3.4)
    assert s == 3 * S + 7 and timed.vertex_of(s) == 7 and timed.slice_index(s) == 3
    assert timed.time_of(s) == 3.0
    assert timed.state(7, 1e6) == (K - 1) * S + 7  # later times are the last slice
    # the goal is terminal at every slice, the start is the start vertex at slice 0
    assert timed.mdp.terminal[np.arange(K) * S + nav.goal_vertex].all()
    assert timed.mdp.terminal.sum() == K
    assert timed.start_state == nav.start_vertex
    np.testing.assert_array_equal(timed.mdp.start_states, [nav.start_vertex])


def test_transitions_go_forward_in_time(walker):
    nav, timed = walker
    S = nav.n_states
    v = nav.start_vertex
    for a in np.flatnonzero(nav.mdp.action_mask[v]):
        n = max(1, round(nav.durations[v, a] / timed.slice))
        assert timed.steps[v, a] == n
        s2 = timed.successor(2 * S + v, int(a))
        assert s2 == (2 + n) * S + nav.targets[v, a]
        assert timed.successor(2 * S + v, int(a), arrived=False) == (2 + n) * S + v
        row = timed.mdp.transition_matrix()[[(2 * S + v) * timed.n_actions + int(a)]]
        p = nav.mdp.transition_matrix()[[v * nav.n_actions + int(a)]].toarray().ravel()
        got = row.toarray().ravel()
        np.testing.assert_allclose(got[(2 + n) * S : (3 + n) * S], p)
    # wait: wait_slices later (the median controller's duration), same vertex; none in
    # the last slice (which is frozen)
    wa = timed.wait_action
    d = nav.durations
    assert timed.wait_slices == max(1, round(np.median(d[np.isfinite(d)]) / timed.slice))
    assert timed.successor(v, wa) == timed.wait_slices * S + v
    last = (timed.n_slices - 1) * S + v
    assert not timed.mdp.action_mask[last, wa]
    with pytest.raises(WorldError, match="not available"):
        timed.successor(last, wa)
    # the last slice loops on itself
    a = int(np.flatnonzero(nav.mdp.action_mask[v])[0])
    assert timed.successor(last, a) == (timed.n_slices - 1) * S + nav.targets[v, a]


def test_features_are_scored_at_the_slice_time(walker):
    nav, timed = walker
    scene, S = timed.scene, nav.n_states
    v = nav.start_vertex
    a = int(np.flatnonzero(nav.mdp.action_mask[v])[0])
    tr = nav.trajectory(v, a)
    for k in (0, 3, 9):
        want = scene.path_features(tr, nav.dt, t0=float(k))
        np.testing.assert_allclose(timed.mdp.features[k * S + v, a], want, rtol=1e-12)
    # the wait stands at the vertex pose for its slices
    n = timed.wait_slices
    stand = np.repeat(nav.poses[v][None], 10 * n + 1, axis=0)
    want = scene.path_features(stand, nav.dt, t0=4.0)
    np.testing.assert_allclose(timed.mdp.features[4 * S + v, timed.wait_action], want)
    assert timed.mdp.features[4 * S + v, timed.wait_action, 2] == pytest.approx(n)
    # the last slice is the scene frozen at its time
    t_last = timed.time_of_slice(timed.n_slices - 1)
    frozen = Scene(
        scene.area, scene.start, scene.goal,
        people=scene.at_time(t_last).people, feature_names=scene.feature_names,
    )  # fmt: skip
    np.testing.assert_allclose(
        timed.mdp.features[(timed.n_slices - 1) * S + v, a], frozen.path_features(tr, nav.dt)
    )


def test_static_scene_values_equal_the_navigation_graph_at_every_slice(static):
    nav, timed = static
    Qs = policy_iteration(nav, W).V
    Vt = policy_iteration(timed, W).V.reshape(timed.n_slices, nav.n_states)
    np.testing.assert_allclose(Vt, np.broadcast_to(Qs, Vt.shape), atol=1e-9)


def test_optimal_policy_waits_or_detours_for_a_crossing_walker(walker):
    nav, timed = walker
    # the time-invariant graph's policy drives the straight line into the walker
    verts, acts = nav.vertex_path(optimal_policy(nav, W))
    static_cost, _ = _cost_in_moving_scene(timed, zip(verts[:-1], acts, strict=True))
    pairs = _greedy_pairs(timed, optimal_q(timed, W))
    timed_cost, _ = _cost_in_moving_scene(timed, pairs)
    waits = sum(a == timed.wait_action for _, a in pairs)
    path = [v for v, a in pairs if a != timed.wait_action]
    assert waits > 0 or path != list(verts[:-1])
    assert timed_cost[0] < 0.5 * static_cost[0]  # far less social disturbance
    assert pairs and timed.vertex_of(timed.successor(
        timed.state(pairs[-1][0], 0.0), pairs[-1][1])) == nav.goal_vertex  # fmt: skip


def test_with_features_plans_like_the_world(walker):
    nav, timed = walker
    mdp = timed.with_features(timed.features)
    np.testing.assert_allclose(optimal_q(mdp, W), optimal_q(timed, W))
    with pytest.raises(WorldError, match="shape"):
        timed.with_features(timed.features[:, :, :2])


def test_without_wait(walker):
    nav, _ = walker
    one = build_timed_graph(nav, wait_time=0.2)
    assert one.wait_slices == 1 and one.successor(0, one.wait_action) == nav.n_states
    timed = build_timed_graph(nav, slice=2.0, n_slices=5, wait=False)
    assert timed.n_actions == nav.n_actions and timed.wait_action is None
    assert timed.n_states == 5 * nav.n_states and timed.horizon == 8.0


def test_bad_input(walker):
    nav, timed = walker
    with pytest.raises(WorldError, match="NavigationGraph"):
        build_timed_graph(timed.world)
    with pytest.raises(ParameterError, match="slice"):
        build_timed_graph(nav, slice=0.0)
    with pytest.raises(ParameterError, match="slice"):
        build_timed_graph(nav, slice=0.05)
    with pytest.raises(ParameterError, match="n_slices"):
        build_timed_graph(nav, n_slices=1)
    with pytest.raises(ParameterError, match="wait"):
        build_timed_graph(nav, wait="yes")
    with pytest.raises(ParameterError, match="wait_time"):
        build_timed_graph(nav, wait_time=0.0)
    with pytest.raises(WorldError, match="vertex"):
        timed.state(nav.n_states, 0.0)
    with pytest.raises(WorldError, match="before"):
        timed.state(0, -1.0)
    with pytest.raises(WorldError, match="state"):
        timed.vertex_of(timed.n_states)
    with pytest.raises(WorldError, match="not available"):
        timed.trajectory(nav.goal_vertex, 0)


# --- re-scoring from an observed crowd ------------------------------------------------
def _crowd_reference(scene, step, n_steps):
    from pm_birl.worlds.navigation.crowd import crowd_trajectory, exempt_pairs

    desired = np.array(scene.people.desired_velocities)
    for fl in scene.flows:
        desired[fl.members] = fl.speed * fl.direction
    return crowd_trajectory(
        scene.people.positions, scene.people.velocities, desired,
        model=scene.crowd, obstacles=scene.obstacles,
        exempt=exempt_pairs(len(scene.people), scene.relations), step=step, n_steps=n_steps,
        flow_members=[fl.members for fl in scene.flows],
        flow_regions=np.array([fl.region.bounds for fl in scene.flows]).reshape(-1, 4),
        flow_directions=np.array([fl.direction for fl in scene.flows]).reshape(-1, 2),
    )  # fmt: skip


@pytest.mark.parametrize("which", ["airport", "corridor"])
def test_predict_crowd_is_the_scenes_crowd_model(which):
    from pm_birl.worlds.navigation.crowd import headings_of

    scene = presets.airport(rng=3) if which == "airport" else presets.corridor(rng=1)
    p = scene.people
    pred = predict_crowd(scene, p.positions, p.velocities, time=2.0, duration=6.0, step=0.05)
    pos, vel = _crowd_reference(scene, 0.05, 120)
    assert pred.positions.shape == (121, len(p), 2) and pred.duration == pytest.approx(6.0)
    np.testing.assert_allclose(pred.positions, pos, atol=1e-9)
    np.testing.assert_allclose(pred.velocities, vel, atol=1e-9)
    np.testing.assert_allclose(pred.headings, headings_of(vel, p.headings), atol=1e-9)
    np.testing.assert_allclose(pred.speeds, np.hypot(vel[..., 0], vel[..., 1]))
    assert pred.time == 2.0 and pred.step == 0.05


def test_predict_crowd_of_a_static_scene_stays():
    scene = _walker_scene(moving=False)
    p = scene.people
    pred = predict_crowd(scene, p.positions + 1.0, p.velocities, time=0.0, duration=1.0)
    np.testing.assert_array_equal(pred.positions, np.broadcast_to(p.positions + 1.0, (6, 1, 2)))


def test_rescored_from_the_initial_crowd_reproduces_the_build(walker):
    nav, timed = walker
    p = timed.scene.people
    f = timed.rescored(p.positions, p.velocities, time=0.0, window=10.0, step=0.05)
    np.testing.assert_allclose(f, timed.features, atol=1e-9)


def test_rescored_changes_the_window_only(walker):
    nav, timed = walker
    S = nav.n_states
    p = timed.scene.people
    # the walker is observed 3 m further on at t = 2.5 s: it has crossed already
    pos = p.positions + [0.0, 3.0]
    f = timed.rescored(pos, p.velocities, time=2.5, window=4.0)
    base = timed.features
    changed = np.abs(f - base).max(axis=(1, 2)).reshape(timed.n_slices, S).max(axis=1) > 1e-9
    assert changed[2:7].all() and not changed[:2].any() and not changed[7:].any()
    # only the reachable ones, and those as in the full re-scoring
    s0 = timed.state(nav.start_vertex, 2.5)
    g = timed.rescored(pos, p.velocities, time=2.5, window=4.0, from_state=s0)
    diff = np.abs(g - base).max(axis=2) > 1e-12
    assert 0 < diff.sum() < (np.abs(f - base).max(axis=2) > 1e-12).sum()
    np.testing.assert_allclose(g[diff], f[diff])
    # the robot's own Q: the same from either
    np.testing.assert_allclose(
        timed.q_values(W, features=g)[s0], timed.q_values(W, features=f)[s0], rtol=1e-12
    )


def test_q_values_are_the_planners(walker):
    nav, timed = walker
    np.testing.assert_allclose(timed.q_values(W), optimal_q(timed, W), atol=1e-9)
    p = timed.scene.people
    f = timed.rescored(p.positions - [0.0, 2.0], p.velocities, time=1.0)
    np.testing.assert_allclose(
        timed.q_values(W, features=f), optimal_q(timed.with_features(f), W), atol=1e-9
    )


@pytest.mark.parametrize("t_now", [0.0, 3.7, 33.5, 80.0])
def test_replanner_gives_the_rescored_q_of_the_robots_state(walker, t_now):
    nav, timed = walker
    rp = Replanner(timed, W, window=5.0)
    np.testing.assert_allclose(rp.base_q, timed.q_values(W))
    p = timed.scene.at_time(min(t_now, 20.0)).people
    v = int(nav.targets[nav.start_vertex, 0])
    q = rp.q(v, t_now, p.positions, p.velocities, headings=p.headings)
    s = timed.state(v, t_now)
    f = timed.rescored(p.positions, p.velocities, time=t_now, window=5.0, headings=p.headings)
    np.testing.assert_allclose(q, timed.q_values(W, features=f)[s], rtol=1e-10)
    assert set(rp.timings) == {"predict", "score", "solve", "total", "n_pairs"}
    assert rp.timings["n_pairs"] > 0
    # at the goal there is nothing to choose
    assert (rp.q(nav.goal_vertex, t_now, p.positions, p.velocities) == 0).all()
    assert rp.timings["n_pairs"] == 0


def test_replanner_at_the_graph_clocks_slice(walker):
    nav, timed = walker
    rp = Replanner(timed, W, window=5.0)
    p = timed.scene.at_time(3.0).people
    v = int(nav.targets[nav.start_vertex, 0])
    q = rp.q(v, 3.0, p.positions, p.velocities)
    np.testing.assert_array_equal(rp.q(v, 3.0, p.positions, p.velocities, at_slice=3), q)
    # a slice ahead of the real time: the state of that slice, its window from there
    ahead = rp.q(v, 3.0, p.positions, p.velocities, at_slice=5)
    assert np.isfinite(ahead).sum() == np.isfinite(q).sum()
    assert not np.allclose(ahead[np.isfinite(ahead)], q[np.isfinite(q)])
    with pytest.raises(WorldError, match="at_slice"):
        rp.q(v, 3.0, p.positions, p.velocities, at_slice=timed.n_slices)


def test_rescoring_bad_input(walker):
    nav, timed = walker
    p = timed.scene.people
    with pytest.raises(WorldError, match="positions"):
        timed.rescored(np.zeros((2, 2)), p.velocities, time=0.0)
    with pytest.raises(WorldError, match="velocities"):
        timed.rescored(p.positions, np.zeros(2), time=0.0)
    with pytest.raises(ParameterError, match="window"):
        timed.rescored(p.positions, p.velocities, time=0.0, window=-1.0)
    with pytest.raises(WorldError, match="from_state"):
        timed.rescored(p.positions, p.velocities, time=0.0, from_state=timed.n_vertices)
    with pytest.raises(ParameterError, match="step"):
        timed.rescored(p.positions, p.velocities, time=0.0, step=0.0)
    with pytest.raises(WorldError, match="before"):
        timed.rescored(p.positions, p.velocities, time=-1.0)
    with pytest.raises(ParameterError, match="TimedGraph"):
        Replanner(nav, W)
    with pytest.raises(ParameterError, match="w"):
        Replanner(timed, W[:2])
    with pytest.raises(WorldError, match="headings"):
        predict_crowd(timed.scene, p.positions, p.velocities, time=0, duration=1, headings=[1, 2])
    with pytest.raises(WorldError, match="duration"):
        predict_crowd(timed.scene, p.positions, p.velocities, time=0, duration=-1)


def test_a_duration_feature_of_the_builder_is_kept():
    scene = _walker_scene()
    nav = build_navigation_graph(
        scene, rng=0, max_vertices=50, n_initial=40, time_feature="duration", progressbar=False
    )
    timed = build_timed_graph(nav, n_slices=6)
    assert timed.feature_names == (*scene.feature_names, "duration")
    S, f = nav.n_states, timed.features
    mask = nav.mdp.action_mask
    for k in (0, 5):
        got = f[k * S : (k + 1) * S, : nav.n_actions, -1]
        np.testing.assert_allclose(got[mask], nav.durations[mask])
    live = ~nav.mdp.terminal
    np.testing.assert_allclose(f[:S, timed.wait_action, -1][live], timed.wait_slices)
    p = scene.people
    g = timed.rescored(p.positions + 1.0, p.velocities, time=0.0)
    np.testing.assert_array_equal(g[..., -1], f[..., -1])
    # a graph whose features are not its scene's
    other = NavigationGraph(nav.world, scene=presets.lobby(rng=0), start_vertex=0,
                            goal_vertex=1, dt=0.1)  # fmt: skip
    with pytest.raises(WorldError, match="features"):
        build_timed_graph(other)
