"""Feature formulas checked against hand-computed values."""

import numpy as np
import pytest

from pm_birl.errors import WorldError
from pm_birl.worlds.navigation.features import (
    FeatureParameters,
    crowd_density,
    flow_heading,
    goal_deviation,
    goal_distance,
    relation_disturbance,
    social_disturbance,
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
