"""Closed-loop runs in moving crowds and demonstrations from them (experiments.closed_loop)."""

from __future__ import annotations

import numpy as np
import pytest

from pm_birl.data import Demonstrations
from pm_birl.errors import ParameterError
from pm_birl.experiments.behaviours import behaviour_weights
from pm_birl.experiments.closed_loop import (
    ClosedLoopRun,
    closed_loop_demonstrations,
    run_closed_loop,
)
from pm_birl.worlds.navigation import (
    People,
    POSQController,
    Scene,
    SocialForceModel,
    build_navigation_graph,
    presets,
)
from pm_birl.worlds.navigation.timed import Replanner, build_timed_graph

#: social, goal_deviation, time
RUDE = np.array([0.0, -0.5, -0.1])
POLITE = np.array([-3.0, -0.05, -0.1])
#: relation, social, goal_deviation, time (the lobby's features)
POLITE_LOBBY = np.array([-2.0, -1.35, -0.002, -0.1])


@pytest.fixture(scope="module")
def airport():
    scene = presets.airport(rng=0)
    nav = build_navigation_graph(scene, rng=1, n_initial=80, progressbar=False)
    return build_timed_graph(nav)


def _line_scene() -> Scene:
    """Three people standing on the robot's straight line from (1, 5) to (9, 5)."""
    pos = np.array([[3.5, 5.0], [5.5, 5.05], [7.0, 4.95]])
    return Scene(
        (10.0, 10.0), (1.0, 5.0, 0.0), (9.0, 5.0),
        people=People(pos, np.array([np.pi / 2, -np.pi / 2, np.pi]), np.zeros(3)),
        feature_names=("social", "goal_deviation", "time"), crowd=SocialForceModel(),
    )  # fmt: skip


@pytest.fixture(scope="module")
def line():
    nav = build_navigation_graph(
        _line_scene(), rng=0, max_vertices=70, n_initial=45, progressbar=False
    )
    return build_timed_graph(nav)


def _onsets(run: ClosedLoopRun, contact: float) -> int:
    d = np.hypot(*(run.people - run.poses[:, None, :2]).transpose(2, 0, 1))
    inside = d < contact
    return int(inside[0].sum() * 0 + np.sum(inside[1:] & ~inside[:-1]))


def test_optimal_policy_reaches_the_goal_in_the_moving_airport(airport):
    timed = airport
    w = behaviour_weights("polite", timed.feature_names)
    run = run_closed_loop(timed, w, rng=0)
    assert isinstance(run, ClosedLoopRun)
    assert run.reached and not run.timed_out
    scene = timed.scene
    assert np.hypot(*(run.poses[-1, :2] - scene.goal)) <= scene.goal_radius
    assert np.hypot(*(run.poses[-2, :2] - scene.goal)) > scene.goal_radius
    T, P = run.times.shape[0], len(scene.people)
    assert run.poses.shape == (T, 3) and run.people.shape == (T, P, 2)
    assert run.people_velocities.shape == (T, P, 2) and run.people_headings.shape == (T, P)
    np.testing.assert_allclose(np.diff(run.times), timed.nav.dt)
    np.testing.assert_allclose(run.poses[0], scene.start)
    np.testing.assert_allclose(run.people[0], scene.people.positions)
    # the people moved (the flow walks at 1 m/s)
    assert np.abs(run.people[-1] - run.people[0]).max() > 5.0
    n = run.n_decisions
    assert n >= 2 and run.replan_seconds.shape == (n,) and (run.replan_seconds > 0).all()
    for arr in (run.states, run.actions, run.segments, run.decision_times, run.arrived):
        assert arr.shape == (n,)
    assert run.states[0] == timed.start_state
    free = scene.is_free(run.poses[:, :2])
    assert run.obstacle_contacts == int(np.sum(~free[1:] & free[:-1])) + int(not free[0])
    # each decision's state is in the slice of its time, give or take the clock's drift
    k = run.states // timed.n_vertices
    drift = run.decision_times - (timed.t_origin + k * timed.slice)
    assert (drift >= -timed.slice - 1e-9).all() and (drift < 2 * timed.slice).all()


def test_runs_are_deterministic_for_a_seed(airport):
    timed = airport
    w = behaviour_weights("sociable", timed.feature_names)
    a = run_closed_loop(timed, w, rng=3, rationality=20.0)
    b = run_closed_loop(timed, w, rng=np.random.default_rng(3), rationality=20.0)
    c = run_closed_loop(timed, w, rng=4, rationality=20.0)
    for name in ("times", "poses", "people", "states", "actions"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.collisions == b.collisions and a.reached == b.reached
    assert a.poses.shape != c.poses.shape or not np.array_equal(a.poses, c.poses)


def test_rude_robot_collides_and_collisions_are_counted(line):
    timed = line
    contact = timed.scene.robot_radius + timed.scene.crowd.person_radius
    rude = run_closed_loop(timed, RUDE, rng=0, react=False)
    assert rude.collisions >= 1
    assert rude.collisions == _onsets(rude, contact)
    polite = run_closed_loop(timed, POLITE, rng=0, react=False)
    assert polite.collisions == _onsets(polite, contact) < rude.collisions
    d = np.hypot(*(polite.people - polite.poses[:, None, :2]).transpose(2, 0, 1))
    assert d.min() > np.hypot(*(rude.people - rude.poses[:, None, :2]).transpose(2, 0, 1)).min()
    # people who react to the robot step aside: it touches them less
    reacting = run_closed_loop(timed, RUDE, rng=0)
    assert reacting.collisions == _onsets(reacting, contact) <= rude.collisions
    n = min(rude.times.size, polite.times.size, reacting.times.size)
    # people who do not react move the same whatever the robot does; reacting ones do not
    np.testing.assert_allclose(rude.people[:n], polite.people[:n], atol=1e-12)
    assert np.abs(reacting.people[:n] - rude.people[:n]).max() > 0.1


def test_time_out_is_reported(line):
    run = run_closed_loop(line, RUDE, rng=0, max_time=2.0)
    assert run.timed_out and not run.reached
    assert run.times[-1] == pytest.approx(line.t_origin + 2.0)
    assert run.n_decisions >= 1 and not run.finished[-1]


def test_a_wait_stands_still():
    # a walker crosses the straight line when the robot would: a polite robot waits
    scene = Scene(
        (10.0, 10.0), (1.0, 5.0, 0.0), (9.0, 5.0),
        people=People(np.array([[5.0, 0.5]]), np.array([np.pi / 2]), np.array([0.7])),
        feature_names=("social", "goal_deviation", "time"), crowd=SocialForceModel(),
    )  # fmt: skip
    nav = build_navigation_graph(scene, rng=0, max_vertices=80, n_initial=50, progressbar=False)
    timed = build_timed_graph(nav, wait_time=1.0)
    rp = Replanner(timed, POLITE)
    run = run_closed_loop(timed, POLITE, rng=0, replanner=rp)
    waits = np.flatnonzero(run.actions == timed.wait_action)
    assert waits.size and run.reached
    for i in waits:
        t0 = np.searchsorted(run.times, run.decision_times[i] - 1e-9)
        seg = run.poses[t0 : t0 + int(round(timed.slice / timed.nav.dt)) + 1]
        np.testing.assert_allclose(seg, np.broadcast_to(seg[0], seg.shape))


def test_closed_loop_demonstrations_are_paths_of_the_timed_graph(line):
    timed = line
    demos, runs = closed_loop_demonstrations(
        timed, POLITE, 3, rng=0, rationality=10.0, return_runs=True
    )
    assert isinstance(demos, Demonstrations) and len(runs) == 3
    assert len(demos) == sum(r.n_decisions for r in runs)
    assert demos.n_trajectories == sum(int(r.segments.max()) + 1 for r in runs)
    np.testing.assert_array_equal(demos.states[: runs[0].n_decisions], runs[0].states)
    demos.check(timed.world)  # pairs available and consecutive pairs connected
    again = closed_loop_demonstrations(timed, POLITE, 3, rng=0, rationality=10.0)
    np.testing.assert_array_equal(again.states, demos.states)
    np.testing.assert_array_equal(again.actions, demos.actions)


def test_fit_trajectory_birl_on_closed_loop_demonstrations():
    from pm_birl.fitting.trajectory import fit_trajectory_birl

    nav = build_navigation_graph(
        _line_scene(), rng=0, max_vertices=50, n_initial=40, progressbar=False
    )
    timed = build_timed_graph(nav, n_slices=20)
    demos = closed_loop_demonstrations(timed, POLITE, 2, rng=1, max_time=19.0)
    fit = fit_trajectory_birl(
        timed.world, demos, iterations=2, n_initial=1, random_seed=0, progressbar=False,
        maxiter=30,
    )  # fmt: skip
    assert fit.w.shape == (3,) and np.isfinite(fit.w).all()
    assert fit.history.sizes["iteration"] == 2


def test_busy_airport_runs():
    scene = presets.busy_airport(rng=0)
    nav = build_navigation_graph(scene, rng=0, n_initial=40, max_vertices=70, progressbar=False)
    timed = build_timed_graph(nav)
    w = np.zeros(len(timed.feature_names))
    w[timed.feature_names.index("time")] = -0.1
    run = run_closed_loop(timed, w, rng=0, max_time=15.0)
    assert run.people.shape[1] == len(scene.people) and run.n_decisions >= 1


def test_static_scene_and_no_people():
    lobby = presets.lobby(rng=0)  # static: the people stand still
    nav = build_navigation_graph(lobby, rng=0, max_vertices=60, progressbar=False)
    run = run_closed_loop(build_timed_graph(nav), POLITE_LOBBY, rng=0)
    assert run.reached
    np.testing.assert_array_equal(run.people, np.broadcast_to(run.people[0], run.people.shape))
    empty = Scene(
        (10.0, 10.0), (1.0, 5.0, 0.0), (9.0, 5.0), feature_names=("goal_deviation", "time")
    )
    nav = build_navigation_graph(empty, rng=0, max_vertices=60, progressbar=False)
    run = run_closed_loop(build_timed_graph(nav), [-0.5, -0.1], rng=0)
    assert run.reached and run.collisions == 0
    assert run.people.shape == (run.times.size, 0, 2)


def test_bad_input(line):
    timed = line
    with pytest.raises(ParameterError, match="TimedGraph"):
        run_closed_loop(timed.nav, RUDE, rng=0)
    with pytest.raises(ParameterError, match="rng"):
        run_closed_loop(timed, RUDE, rng=None)
    with pytest.raises(ParameterError, match="weights"):
        run_closed_loop(timed, RUDE[:2], rng=0)
    with pytest.raises(ParameterError, match="rationality"):
        run_closed_loop(timed, RUDE, rng=0, rationality=0.0)
    with pytest.raises(ParameterError, match="max_time"):
        run_closed_loop(timed, RUDE, rng=0, max_time=-1.0)
    with pytest.raises(ParameterError, match="react"):
        run_closed_loop(timed, RUDE, rng=0, react="yes")
    with pytest.raises(ParameterError, match="dt"):
        run_closed_loop(timed, RUDE, rng=0, controller=POSQController(dt=0.05))
    with pytest.raises(ParameterError, match="replanner"):
        run_closed_loop(timed, RUDE, rng=0, replanner=object())
    with pytest.raises(ParameterError, match="replanner"):
        run_closed_loop(timed, RUDE, rng=0, replanner=Replanner(timed, POLITE))
    with pytest.raises(ParameterError, match="`n`"):
        closed_loop_demonstrations(timed, RUDE, 0, rng=0)
