"""Closed-loop runs in moving crowds and demonstrations from them (experiments.closed_loop)."""

from __future__ import annotations

import numpy as np
import pytest

from pm_birl.data import Demonstrations
from pm_birl.errors import ParameterError
from pm_birl.experiments.behaviours import behaviour_weights
from pm_birl.experiments.closed_loop import (
    DEFAULT_SAFETY_HORIZON,
    DEFAULT_SAFETY_MARGIN,
    ClosedLoopRun,
    closed_loop_demonstrations,
    make_replanner,
    predicted_clearance,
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
from pm_birl.worlds.navigation.timed import (
    LETHAL_PENALTY,
    Replanner,
    build_timed_graph,
    standing_people,
)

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
    rude = run_closed_loop(timed, RUDE, rng=0, react=False, safety=False)
    assert rude.collisions >= 1
    assert rude.collisions == _onsets(rude, contact)
    polite = run_closed_loop(timed, POLITE, rng=0, react=False, safety=False)
    assert polite.collisions == _onsets(polite, contact) < rude.collisions
    d = np.hypot(*(polite.people - polite.poses[:, None, :2]).transpose(2, 0, 1))
    assert d.min() > np.hypot(*(rude.people - rude.poses[:, None, :2]).transpose(2, 0, 1)).min()
    # people who react to the robot step aside: it touches them less
    reacting = run_closed_loop(timed, RUDE, rng=0, safety=False)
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
    rp = make_replanner(timed, POLITE)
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
    with pytest.raises(ParameterError, match="`safety` must be a bool"):
        run_closed_loop(timed, RUDE, rng=0, safety="on")
    with pytest.raises(ParameterError, match="safety_margin"):
        run_closed_loop(timed, RUDE, rng=0, safety_margin=-0.1)
    with pytest.raises(ParameterError, match="safety_horizon"):
        run_closed_loop(timed, RUDE, rng=0, safety_horizon=0.0)
    with pytest.raises(ParameterError, match="safety_margin"):
        closed_loop_demonstrations(timed, RUDE, 1, rng=0, safety_margin=float("nan"))
    with pytest.raises(ParameterError, match="`safety` must be a bool"):
        make_replanner(timed, RUDE, safety=1)
    # a replanner made for other safety settings than the run's
    with pytest.raises(ParameterError, match="keeps clear"):
        run_closed_loop(timed, RUDE, rng=0, replanner=Replanner(timed, RUDE))
    with pytest.raises(ParameterError, match="keeps clear"):
        run_closed_loop(timed, RUDE, rng=0, safety=False, replanner=make_replanner(timed, RUDE))
    with pytest.raises(ParameterError, match="keeps clear"):
        run_closed_loop(
            timed, RUDE, rng=0, safety_margin=0.3, replanner=make_replanner(timed, RUDE)
        )
    rp = make_replanner(timed, RUDE, safety=False)
    with pytest.raises(ParameterError, match="prediction"):
        predicted_clearance(timed, timed.nav.start_vertex, [0], None)
    p = timed.scene.people
    rp.q(timed.nav.start_vertex, 0.0, p.positions, p.velocities)
    with pytest.raises(ParameterError, match="horizon"):
        predicted_clearance(timed, timed.nav.start_vertex, [0], rp.prediction, horizon=-1.0)


# --- the safety layer -----------------------------------------------------------------------
def _decision_clearances(timed, w, run, margin=DEFAULT_SAFETY_MARGIN):
    """Per decision of ``run``: the predicted clearance of the action taken and the largest
    over the available actions (the prediction remade from the recorded crowd)."""
    rp = make_replanner(timed, w, safety=False)
    S = timed.n_vertices
    taken, best = [], []
    for s, a, t in zip(run.states, run.actions, run.decision_times, strict=True):
        j = int(np.argmin(np.abs(run.times - t)))
        v = int(s % S)
        q = rp.q(
            v, t, run.people[j], run.people_velocities[j], headings=run.people_headings[j],
            at_slice=int(s // S),
        )  # fmt: skip
        avail = np.flatnonzero(np.isfinite(q))
        c = predicted_clearance(timed, v, avail, rp.prediction, horizon=DEFAULT_SAFETY_HORIZON)
        taken.append(float(c[avail == a][0]))
        best.append(float(c.max()))
    return np.array(taken), np.array(best)


def test_safety_masks_actions_that_pass_through_predicted_people(line):
    timed = line  # three people stand on the straight line: rude drives through them
    margin = DEFAULT_SAFETY_MARGIN
    off = run_closed_loop(timed, RUDE, rng=0, react=False, safety=False)
    on = run_closed_loop(timed, RUDE, rng=0, react=False)
    taken, best = _decision_clearances(timed, RUDE, on)
    # never an unsafe action where a safe one existed; the least-bad one otherwise
    safe_exists = best >= margin
    assert (taken[safe_exists] >= margin).all()
    np.testing.assert_array_equal(on.no_safe_action, ~safe_exists)
    assert (taken[~safe_exists] >= best[~safe_exists] - 1e-3).all()
    # without the layer the rude policy chooses unsafe actions and touches people
    taken_off, best_off = _decision_clearances(timed, RUDE, off)
    assert np.any((taken_off < margin) & (best_off >= margin))
    assert off.collisions >= 1 and on.collisions == 0
    assert not np.array_equal(off.actions[: on.n_decisions], on.actions[: off.n_decisions])
    assert on.masked.shape == (on.n_decisions,) and off.masked.sum() == 0
    contact = timed.scene.robot_radius + timed.scene.crowd.person_radius
    d_on = np.hypot(*(on.people - on.poses[:, None, :2]).transpose(2, 0, 1))
    assert d_on.min() >= contact


def test_the_plan_goes_around_standing_people(line):
    timed = line
    assert standing_people(timed.scene).tolist() == [0, 1, 2]
    base = make_replanner(timed, RUDE, safety=False).base_q
    safe = make_replanner(timed, RUDE).base_q
    # the lethal cost lowers some controllers' values by about LETHAL_PENALTY, none rises
    ok = np.isfinite(base)
    assert (safe[ok] <= base[ok] + 1e-9).all()
    assert (base[ok] - safe[ok]).max() > 0.5 * LETHAL_PENALTY


def _ahead_scene() -> Scene:
    """One person standing 0.65 m ahead of the robot's start, facing it."""
    return Scene(
        (10.0, 10.0), (1.0, 5.0, 0.0), (9.0, 5.0),
        people=People(np.array([[1.65, 5.0]]), np.array([np.pi]), np.array([0.0])),
        feature_names=("social", "goal_deviation", "time"), crowd=SocialForceModel(),
    )  # fmt: skip


def test_protective_stop_for_a_person_ahead():
    nav = build_navigation_graph(
        _ahead_scene(), rng=0, max_vertices=60, n_initial=45, progressbar=False
    )
    timed = build_timed_graph(nav, wait=False)  # no waits: a still step is a stopped one
    off = run_closed_loop(timed, RUDE, rng=0, react=False, safety=False)
    on = run_closed_loop(timed, RUDE, rng=0, react=False)
    dt = timed.nav.dt
    assert off.stopped_seconds == 0.0 and off.collisions >= 1
    assert on.stopped_seconds > 0.0 and on.collisions == 0
    # the robot stood still (speed 0, noise or not) exactly in the stopped steps
    still = np.all(np.diff(on.poses[:, :2], axis=0) == 0.0, axis=1)
    assert still.sum() == round(on.stopped_seconds / dt)
    # it never came closer to the person than where it started
    d = np.hypot(*(on.people[:, 0] - on.poses[:, :2]).T)
    assert d.min() >= d[0] - 1e-9
    assert on.no_safe_action[0]  # every action starts within the margin: the least-bad


def test_without_safety_runs_are_the_policy_alone(airport):
    timed = airport
    w = behaviour_weights("rude", timed.feature_names)
    a = run_closed_loop(timed, w, rng=5, rationality=5.0, safety=False)
    b = run_closed_loop(
        timed, w, rng=5, rationality=5.0, safety=False, replanner=Replanner(timed, w)
    )
    for name in ("times", "poses", "people", "states", "actions", "arrived", "finished"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.stopped_seconds == 0.0 and a.masked.sum() == 0 and not a.no_safe_action.any()
    c = run_closed_loop(timed, w, rng=5, rationality=5.0)
    assert c.masked.shape == (c.n_decisions,) and c.no_safe_action.shape == (c.n_decisions,)
