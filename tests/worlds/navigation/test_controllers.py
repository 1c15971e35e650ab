"""POSQ-style steering: parameter checks, the control law's limits and constraints, batched
noisy simulation and edge evaluation against a small test-double scene."""

import math

import numpy as np
import pytest

from pm_birl.errors import ParameterError
from pm_birl.testing import DiskScene
from pm_birl.worlds.navigation.controllers import POSQController, wrap_angle


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"k_rho": 0.0}, "k_rho"),
        ({"k_alpha": -1.0}, "k_alpha"),
        ({"k_phi": 0.0}, "k_phi"),
        ({"k_rho": float("nan")}, "k_rho"),
        ({"dt": 0.0}, "dt"),
        ({"v_max": -0.5}, "v_max"),
        ({"omega_max": 0}, "omega_max"),
        ({"position_tolerance": 0.0}, "position_tolerance"),
        ({"heading_tolerance": 4.0}, "heading_tolerance"),
        ({"max_duration": 0.05}, "max_duration"),
        ({"noise_v": -0.1}, "noise_v"),
        ({"noise_omega": float("inf")}, "noise_omega"),
        ({"n_rollouts": 0}, "n_rollouts"),
        ({"n_rollouts": 2.5}, "n_rollouts"),
        ({"k_alpha": 1.0, "k_rho": 1.0}, "k_alpha"),
        ({"dt": "fast"}, "dt"),
    ],
)
def test_bad_parameters_raise_named_errors(kwargs, name):
    with pytest.raises(ParameterError, match=f"`{name}`"):
        POSQController(**kwargs)


def test_bad_poses_and_missing_rng_are_refused():
    c = POSQController()
    with pytest.raises(ParameterError, match="`starts`"):
        c.simulate(np.zeros((4, 2)), np.zeros((4, 3)))
    with pytest.raises(ParameterError, match="same shape"):
        c.simulate(np.zeros((4, 3)), np.zeros((3, 3)))
    with pytest.raises(ParameterError, match="`targets`"):
        c.simulate(np.zeros(3), [1.0, np.nan, 0.0])
    with pytest.raises(ParameterError, match="`rng`"):
        c.simulate(np.zeros(3), [1.0, 0.0, 0.0], noisy=True)
    with pytest.raises(ParameterError, match="`rng`"):
        c.evaluate_edges(DiskScene(), np.zeros((1, 3)), [[1.0, 0.0, 0.0]], rng=None)
    with pytest.raises(ParameterError, match="`position_tolerance`"):
        c.simulate(np.zeros(3), [1.0, 0.0, 0.0], position_tolerance=-1.0)


def test_wrap_angle_range():
    a = wrap_angle(np.array([-7.0, -math.pi, 0.0, math.pi, 7.0]))
    assert np.all(a >= -math.pi) and np.all(a < math.pi)
    np.testing.assert_allclose(np.cos(a), np.cos([-7.0, -math.pi, 0.0, math.pi, 7.0]))


def _random_pairs(rng, n):
    starts = np.column_stack(
        [rng.uniform(2, 8, n), rng.uniform(2, 8, n), rng.uniform(-np.pi, np.pi, n)]
    )
    d = rng.uniform(0.3, 1.8, n)
    ang = rng.uniform(-np.pi, np.pi, n)
    targets = np.column_stack(
        [starts[:, 0] + d * np.cos(ang), starts[:, 1] + d * np.sin(ang), ang]
    )
    return starts, targets


def test_nominal_runs_arrive_within_tolerance_and_respect_the_limits():
    c = POSQController()
    starts, targets = _random_pairs(np.random.default_rng(0), 300)
    runs = c.simulate(starts, targets)
    assert runs.arrived.all()
    final = runs.poses[np.arange(300), runs.n_steps]
    rho = np.hypot(*(targets[:, :2] - final[:, :2]).T)
    assert np.all(rho <= c.position_tolerance + 1e-12)
    assert np.all(np.abs(wrap_angle(targets[:, 2] - final[:, 2])) <= c.heading_tolerance)
    step = np.diff(runs.poses, axis=1)
    # speed and turn-rate limits
    assert np.hypot(step[..., 0], step[..., 1]).max() <= c.v_max * c.dt + 1e-12
    assert np.abs(wrap_angle(step[..., 2])).max() <= c.omega_max * c.dt + 1e-12
    # differential drive: no sideways motion (displacement along the midpoint heading)
    mid = runs.poses[:, :-1, 2] + 0.5 * wrap_angle(step[..., 2])
    lateral = -np.sin(mid) * step[..., 0] + np.cos(mid) * step[..., 1]
    forward = np.cos(mid) * step[..., 0] + np.sin(mid) * step[..., 1]
    assert np.abs(lateral).max() < 1e-12
    assert forward.min() >= -1e-12  # this controller only drives forward
    # a run stays put after arrival
    for b in range(0, 300, 37):
        held = runs.poses[b, runs.n_steps[b] :]
        assert np.all(held == held[0])


def test_commands_law_at_known_poses():
    c = POSQController()
    pose = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    target = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.05, 0.0, 0.0]])
    v, omega, arrived = c.commands(pose, target)
    # straight ahead, aligned: full law, no turn
    assert v[0] == pytest.approx(c.v_max * math.tanh(c.k_rho * 1.0 / c.v_max))
    assert omega[0] == pytest.approx(0.0)
    # target behind: no forward speed, turn at the limit
    assert v[1] == pytest.approx(0.0, abs=1e-12)
    assert abs(omega[1]) == pytest.approx(c.omega_max)
    # within tolerance and aligned: arrived, stopped
    assert arrived.tolist() == [False, False, True]
    assert v[2] == 0.0


def test_duration_is_at_least_distance_over_max_speed():
    c = POSQController()
    runs = c.simulate([0.0, 0.0, 0.0], [2.0, 0.0, 0.0])
    assert runs.arrived[0]
    duration = runs.n_steps[0] * c.dt
    assert duration >= (2.0 - c.position_tolerance) / c.v_max
    assert duration < 2.0 * 2.0 / c.v_max


def test_noisy_rollouts_are_reproducible_per_seed():
    c = POSQController(noise_v=0.1, noise_omega=0.3)
    starts, targets = _random_pairs(np.random.default_rng(1), 50)
    a = c.simulate(starts, targets, noisy=True, rng=7)
    b = c.simulate(starts, targets, noisy=True, rng=7)
    other = c.simulate(starts, targets, noisy=True, rng=8)
    np.testing.assert_array_equal(a.poses, b.poses)
    assert not np.array_equal(a.poses, other.poses)
    nominal = c.simulate(starts, targets)
    assert not np.array_equal(a.poses, nominal.poses)


def test_evaluate_edges_success_probability_and_features():
    scene = DiskScene()
    starts = np.array([[1.0, 1.0, 0.0], [3.0, 5.0, 0.0], [1.0, 8.0, 0.0]])
    targets = np.array([[2.5, 1.0, 0.0], [7.0, 5.0, 0.0], [2.0, 8.0, 0.0]])  # middle: obstacle
    quiet = POSQController(noise_v=0.0, noise_omega=0.0, n_rollouts=5)
    ev = quiet.evaluate_edges(scene, starts, targets, rng=0)
    assert ev.success.tolist() == [True, False, True]
    np.testing.assert_array_equal(ev.probability, [1.0, 0.0, 1.0])
    assert np.isnan(ev.features[1]).all()
    for e in (0, 2):
        traj = ev.trajectories[e]
        np.testing.assert_array_equal(traj[0], starts[e])
        assert ev.duration[e] == pytest.approx((traj.shape[0] - 1) * quiet.dt)
        np.testing.assert_allclose(ev.features[e], scene.path_features(traj, quiet.dt))
        assert ev.features[e, 1] == pytest.approx(ev.duration[e])

    # strong noise and a narrow gap: some rollouts fail
    shaky = POSQController(noise_v=0.3, noise_omega=1.5, n_rollouts=40)
    gap = DiskScene(centre=(5.0, 5.6), radius=0.3)
    ev2 = shaky.evaluate_edges(
        gap, np.array([[4.0, 5.0, 0.0]]), np.array([[6.0, 5.0, 0.0]]), rng=3
    )
    assert ev2.success[0]
    assert 0.0 < ev2.probability[0] < 1.0
    again = shaky.evaluate_edges(
        gap, np.array([[4.0, 5.0, 0.0]]), np.array([[6.0, 5.0, 0.0]]), rng=3
    )
    assert again.probability[0] == ev2.probability[0]


def test_goal_tolerances_per_edge():
    c = POSQController(noise_v=0.0, noise_omega=0.0, n_rollouts=1)
    scene = DiskScene()
    # heading reversed at the target: with heading ignored (pi) it arrives sooner
    s = np.array([[1.0, 8.0, 0.0]])
    t = np.array([[2.5, 8.0, math.pi]])
    strict = c.evaluate_edges(scene, s, t, rng=0)
    loose = c.evaluate_edges(scene, s, t, rng=0, position_tolerance=0.3, heading_tolerance=math.pi)
    assert loose.success[0]
    assert loose.duration[0] < strict.duration[0] or not strict.success[0]
