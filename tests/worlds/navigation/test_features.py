"""Feature formulas checked against hand-computed values."""

import numpy as np
import pytest

from pm_birl.errors import WorldError
from pm_birl.worlds.navigation.features import (
    ALL_FEATURE_NAMES,
    FEATURE_NAMES,
    FeatureParameters,
    compute_rates,
    compute_rates_numpy,
    crowd_density,
    flow_heading,
    goal_deviation,
    goal_distance,
    relation_disturbance,
    slipstream_deficit,
    social_disturbance,
    trapezoid,
)

P = FeatureParameters()


def test_social_disturbance_is_anisotropic_and_speed_scaled():
    person = np.array([[[0.0, 0.0]]])
    head, still = np.array([[0.0]]), np.array([[0.0]])
    xy = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]])
    got = social_disturbance(xy, person, head, still, params=P)
    expected = np.exp(-0.5 * np.array([(1 / 1.2) ** 2, (1 / 0.6) ** 2, (1 / 0.8) ** 2]))
    np.testing.assert_allclose(got, expected)
    assert got[0] > got[2] > got[1]  # front > side > rear
    walking = social_disturbance(xy[:1], person, head, np.array([[1.0]]), params=P)
    np.testing.assert_allclose(walking, np.exp(-0.5 / (1.2 * 1.5) ** 2))
    # rotating the person by 90 degrees turns the side into the front
    turned = social_disturbance(xy[2:], person, np.array([[np.pi / 2]]), still, params=P)
    np.testing.assert_allclose(turned, expected[:1])


def test_social_disturbance_takes_the_most_intruded_person():
    people = np.array([[[0.0, 0.0], [3.0, 0.0]]])
    got = social_disturbance(
        np.array([[2.5, 0.0]]), people, np.zeros((1, 2)), np.zeros((1, 2)), params=P
    )
    np.testing.assert_allclose(got, [np.exp(-0.5 * (0.5 / 0.6) ** 2)])
    none = social_disturbance(
        np.zeros((4, 2)), np.zeros((1, 0, 2)), np.zeros((1, 0)), np.zeros((1, 0)), params=P
    )
    np.testing.assert_array_equal(none, np.zeros(4))


def test_relation_disturbance_peaks_between_the_pair():
    pair = np.array([[[0.0, 0.0], [2.0, 0.0]]])
    rel = np.array([[0, 1]])
    xy = np.array([[1.0, 0.0], [0.5, 0.0], [1.0, 0.5], [3.0, 0.0], [-0.5, 0.0]])
    got = relation_disturbance(xy, pair, rel, sigma=0.5)
    np.testing.assert_allclose(got, [1.0, 0.75, np.exp(-0.5), 0.0, 0.0])
    assert relation_disturbance(xy, pair, np.zeros((0, 2), int), sigma=0.5).sum() == 0.0


def test_goal_deviation_distance_density_and_flow():
    goal = np.array([5.0, 0.0])
    xy = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [5.0, 0.0]])
    theta = np.array([0.0, np.pi / 2, -3.0, 1.0])
    np.testing.assert_allclose(goal_deviation(xy, theta, goal), [0.0, np.pi / 2, 3.0, 0.0])
    np.testing.assert_allclose(goal_distance(xy, goal), [5.0, 5.0, 5.0, 0.0])
    people = np.array([[[0.0, 1.0], [0.0, 1.6], [1.5, 0.0]]])
    np.testing.assert_array_equal(crowd_density(xy[:1], people, radius=1.5), [2.0])
    regions = np.array([[-1.0, -1.0, 1.0, 1.0]])
    dirs = np.array([[1.0, 0.0]])
    got = flow_heading(xy, np.array([0.0, np.pi / 2, np.pi, 0.0]), regions, dirs)
    np.testing.assert_allclose(got, [0.0, 1.0, 2.0, 0.0], atol=1e-12)


def test_feature_parameters_are_validated():
    with pytest.raises(WorldError, match="sigma_front"):
        FeatureParameters(sigma_front=0.0)
    with pytest.raises(WorldError, match="speed_scaling"):
        FeatureParameters(speed_scaling=-1.0)
    with pytest.raises(WorldError, match="density_radius"):
        FeatureParameters(density_radius=float("nan"))


@pytest.mark.parametrize("per_instant", [False, True])
def test_numba_kernel_matches_numpy_reference(per_instant):
    rng = np.random.default_rng(11)
    n_b, n_t, n_p = 3, 17, 9
    poses = np.concatenate(
        [rng.uniform(0, 10, (n_b, n_t, 2)), rng.uniform(-np.pi, np.pi, (n_b, n_t, 1))], -1
    )
    n_q = n_t if per_instant else 1
    kw = dict(
        names=FEATURE_NAMES,
        goal=np.array([8.0, 2.0]),
        positions=rng.uniform(0, 10, (n_q, n_p, 2)),
        headings=rng.uniform(-np.pi, np.pi, (n_q, n_p)),
        speeds=rng.uniform(0, 1.5, (n_q, n_p)),
        relations=np.array([[0, 1], [2, 3], [4, 8]]),
        flow_regions=np.array([[0.0, 0.0, 10.0, 4.0], [2.0, 3.0, 6.0, 9.0]]),
        flow_directions=np.array([[1.0, 0.0], [0.0, -1.0]]),
        params=FeatureParameters(speed_scaling=0.7),
    )
    fast = compute_rates(poses, **kw)
    slow = compute_rates_numpy(poses, **kw)
    assert fast.shape == (n_b, n_t, len(FEATURE_NAMES))
    np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=1e-12)
    assert (fast[..., FEATURE_NAMES.index("relation")] > 0).any()
    sub = compute_rates(poses, **{**kw, "names": ("time", "social")})
    np.testing.assert_allclose(sub[..., 1], slow[..., 1], rtol=1e-12, atol=1e-12)
    integ = trapezoid(fast, 0.2)
    np.testing.assert_allclose(integ, 0.2 * np.trapezoid(fast, axis=1), rtol=1e-12)


# --- slipstream: the wake of people walking toward the goal -------------------------------
def _deficit(xy, theta, *, heading=0.0, speed=1.0, goal=(10.0, 0.0), params=P):
    """Slipstream deficit of robot poses behind one person at the origin."""
    return slipstream_deficit(
        np.asarray(xy, dtype=float),
        np.asarray(theta, dtype=float),
        np.zeros((1, 1, 2)),
        np.array([[heading]]),
        np.array([[speed]]),
        np.asarray(goal, dtype=float),
        params=params,
    )


def test_slipstream_deficit_by_hand():
    # person at the origin walking in +x toward the goal (10, 0); wake 1.5 m behind,
    # scales 0.75 m along and 0.4 m across
    xy = [[-1.5, 0.0], [-1.5, 0.4], [-0.75, 0.0], [-2.25, -0.4], [1.0, 0.0], [-1.5, 0.0]]
    theta = [0.0, 0.0, 0.0, 0.0, 0.0, np.pi / 3]
    got = _deficit(xy, theta)
    np.testing.assert_allclose(
        got, [0.0, 1 - np.exp(-0.5), 1 - np.exp(-0.5), 1 - np.exp(-1.0), 1.0, 0.5], atol=1e-12
    )
    # against the person's way, behind a standing person, or one walking away from the goal
    assert _deficit([[-1.5, 0.0]], [np.pi])[0] == 1.0
    assert _deficit([[-1.5, 0.0]], [0.0], speed=0.0)[0] == 1.0
    assert _deficit([[-1.5, 0.0]], [0.0], goal=(-10.0, 0.0))[0] == 1.0
    # a person walking 45 degrees off the bearing to the goal counts cos(45 deg)
    off = _deficit([[-1.5, 0.0]], [0.0], goal=(10.0, 10.0))
    np.testing.assert_allclose(off, [1 - np.sqrt(0.5)], atol=1e-12)
    # rotating the person (and the robot) by 90 degrees rotates the wake
    turned = _deficit([[0.0, -1.5]], [np.pi / 2], heading=np.pi / 2, goal=(0.0, 10.0))
    np.testing.assert_allclose(turned, [0.0], atol=1e-12)
    # no people: no wake anywhere
    none = slipstream_deficit(
        np.zeros((3, 2)), np.zeros(3), np.zeros((1, 0, 2)), np.zeros((1, 0)),
        np.zeros((1, 0)), np.array([1.0, 0.0]), params=P,
    )  # fmt: skip
    np.testing.assert_array_equal(none, np.ones(3))


def test_slipstream_takes_the_best_wake_and_its_parameters_are_checked():
    people = np.array([[[0.0, 0.0], [0.0, 2.0]]])
    xy = np.array([[-1.5, 0.0], [-1.5, 1.8]])
    got = slipstream_deficit(
        xy, np.zeros(2), people, np.zeros((1, 2)), np.ones((1, 2)), np.array([20.0, 1.0]),
        params=FeatureParameters(wake_width=0.2),
    )  # fmt: skip
    toward = np.cos(np.arctan2([1.0, -1.0], 20.0))
    np.testing.assert_allclose(got, [1 - toward[0], 1 - toward[1] * np.exp(-0.5)], atol=1e-12)
    for name in ("wake_distance", "wake_length", "wake_width"):
        with pytest.raises(WorldError, match=name):
            FeatureParameters(**{name: -1.0})


@pytest.mark.parametrize("per_instant", [False, True])
def test_numba_kernel_matches_numpy_reference_with_slipstream(per_instant):
    rng = np.random.default_rng(12)
    n_b, n_t, n_p = 4, 23, 8
    poses = np.concatenate(
        [rng.uniform(0, 10, (n_b, n_t, 2)), rng.uniform(-np.pi, np.pi, (n_b, n_t, 1))], -1
    )
    n_q = n_t if per_instant else 1
    speeds = rng.uniform(0, 1.5, (n_q, n_p))
    speeds[:, :2] = 0.0  # standing people have no wake
    kw = dict(
        names=ALL_FEATURE_NAMES,
        goal=np.array([8.0, 2.0]),
        positions=rng.uniform(0, 10, (n_q, n_p, 2)),
        headings=rng.uniform(-np.pi, np.pi, (n_q, n_p)),
        speeds=speeds,
        relations=np.array([[0, 1]]),
        flow_regions=np.array([[0.0, 0.0, 10.0, 4.0]]),
        flow_directions=np.array([[1.0, 0.0]]),
        params=FeatureParameters(wake_distance=2.0, wake_length=2.5, wake_width=1.5),
    )
    fast = compute_rates(poses, **kw)
    slow = compute_rates_numpy(poses, **kw)
    assert fast.shape == (n_b, n_t, len(ALL_FEATURE_NAMES))
    np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=1e-12)
    k = ALL_FEATURE_NAMES.index("slipstream")
    assert ((fast[..., k] < 0.9) & (fast[..., k] >= 0)).any()  # some poses are in a wake
    assert (fast[..., k] <= 1.0).all()
    # the paper's features are unchanged by adding slipstream after them
    np.testing.assert_array_equal(
        fast[..., :k], compute_rates(poses, **{**kw, "names": FEATURE_NAMES})
    )
    only = compute_rates(poses, **{**kw, "names": ("slipstream",)})
    np.testing.assert_array_equal(only[..., 0], fast[..., k])
