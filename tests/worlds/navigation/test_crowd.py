"""The social-force crowd model."""

import numpy as np
import pytest

from pm_birl.errors import WorldError
from pm_birl.worlds.navigation.crowd import SocialForceModel, crowd_trajectory, simulate_crowd
from pm_birl.worlds.navigation.scene import Circle, Rectangle

M = SocialForceModel()


def _run(pos, vel, desired, duration, **kw):
    n = len(pos)
    kw.setdefault("exempt", np.eye(n, dtype=bool))
    kw.setdefault("obstacles", ())
    return simulate_crowd(
        np.asarray(pos, float),
        np.asarray(vel, float),
        np.asarray(desired, float),
        model=M,
        duration=duration,
        **kw,
    )


def test_free_walker_relaxes_to_desired_velocity():
    pos, vel = _run([[0.0, 0.0]], [[0.0, 0.0]], [[1.0, 0.0]], 5.0)
    np.testing.assert_allclose(vel, [[1.0, 0.0]], atol=1e-3)
    # semi-implicit Euler: v_k = 1 - (1 - h / tau)^k, x_N = h sum_k v_k (h = 0.05, N = 100)
    h, n = 0.05, 100
    expected = h * n - h * 0.9 * (1 - 0.9**n) / 0.1
    assert pos[0, 0] == pytest.approx(expected, rel=1e-12)
    assert pos[0, 1] == 0.0


def test_people_repel_unless_related():
    pos0 = [[0.0, 0.0], [0.5, 0.0]]
    apart, _ = _run(pos0, np.zeros((2, 2)), np.zeros((2, 2)), 2.0)
    assert apart[1, 0] - apart[0, 0] > 1.0
    np.testing.assert_allclose(apart.mean(0), [0.25, 0.0], atol=1e-9)  # momentum symmetric
    together, _ = _run(pos0, np.zeros((2, 2)), np.zeros((2, 2)), 2.0, exempt=np.ones((2, 2), bool))
    np.testing.assert_allclose(together, pos0)


def test_obstacles_push_people_away_and_speed_is_capped():
    pos, vel = _run(
        [[0.0, 0.0]], [[0.0, 0.0]], [[1.0, 0.0]], 6.0, obstacles=(Circle([3.0, 0.05], 0.5),)
    )
    assert np.hypot(*(pos[0] - [3.0, 0.05])) > 0.5 + 0.1  # went around, not through
    posw, _ = _run(
        [[0.0, 0.4]], [[0.0, 0.0]], [[0.0, 0.0]], 1.0, obstacles=(Rectangle(-5.0, -5.0, 5.0, 0.0),)
    )
    assert posw[0, 1] > 0.4
    rng = np.random.default_rng(0)
    p = rng.uniform(0, 3, size=(15, 2))
    traj, vels = crowd_trajectory(
        p,
        np.zeros((15, 2)),
        np.tile([1.0, 0.0], (15, 1)),
        model=M,
        obstacles=(),
        exempt=np.eye(15, dtype=bool),
        step=0.05,
        n_steps=40,
    )
    assert traj.shape == (41, 15, 2)
    assert np.hypot(vels[..., 0], vels[..., 1]).max() <= 1.3 + 1e-9


def test_flow_members_reenter_upstream():
    region = np.array([[0.0, 0.0, 10.0, 2.0]])
    pos, _ = _run(
        [[9.9, 1.0]],
        [[1.0, 0.0]],
        [[1.0, 0.0]],
        0.5,
        flow_members=[np.array([0])],
        flow_regions=region,
        flow_directions=np.array([[1.0, 0.0]]),
    )
    assert 0.0 < pos[0, 0] < 1.0


def test_crowd_inputs_are_validated():
    with pytest.raises(WorldError, match="tau"):
        SocialForceModel(tau=0.0)
    with pytest.raises(WorldError, match="anisotropy"):
        SocialForceModel(anisotropy=1.5)
    with pytest.raises(WorldError, match="duration"):
        _run([[0.0, 0.0]], [[0.0, 0.0]], [[0.0, 0.0]], -1.0)
