import numpy as np
import pymc as pm
import pytest

import pm_birl
from pm_birl.errors import ParameterError
from pm_birl.likelihoods.spec import ModelSpec, attach_spec, model_spec


@pytest.fixture(scope="module")
def world():
    return pm_birl.GridWorld(size=4, n_features=2, seed=0)


def test_boltzmann_model_records_its_spec(world):
    demos = pm_birl.demonstrate(world, [1.0, -1.0], n_trajectories=3, horizon=4, rng=1)
    model = pm_birl.boltzmann_model(world, demos, beta=2.5, prior="laplace", prior_scale=0.5)
    spec = model_spec(model, likelihood="boltzmann")
    assert spec.likelihood == "boltzmann"
    assert spec.prior == "laplace" and spec.prior_scale == 0.5 and spec.beta == 2.5
    np.testing.assert_array_equal(spec.data["demo_state"], demos.states)
    np.testing.assert_array_equal(spec.data["demo_trajectory"], demos.trajectory)
    np.testing.assert_array_equal(model["demo_trajectory"].get_value(), demos.trajectory)
    assert spec.world is world.mdp
    with pytest.raises(ValueError):
        spec.data["demo_state"][0] = 3  # read-only


def test_free_beta_and_custom_prior_are_recorded_as_none(world):
    demos = pm_birl.demonstrate(world, [1.0, -1.0], rng=1)
    model = pm_birl.boltzmann_model(
        world, demos, beta=pm.Gamma.dist(2.0, 0.5), prior=pm.Normal.dist(0.0, 2.0, shape=2)
    )
    spec = model_spec(model)
    assert spec.beta is None and spec.prior is None


def test_model_without_spec_raises_naming_the_builders():
    with pm.Model() as model:
        pm.Normal("w")
    with pytest.raises(ParameterError, match="boltzmann_model"):
        model_spec(model)


def test_wrong_kind_raises(world):
    demos = pm_birl.demonstrate(world, [1.0, -1.0], rng=1)
    model = pm_birl.boltzmann_model(world, demos)
    with pytest.raises(ParameterError, match="'boltzmann' likelihood"):
        model_spec(model, likelihood="preference")


def test_unknown_likelihood_kind_raises():
    with pytest.raises(ParameterError, match="likelihood"):
        ModelSpec(likelihood="maxent", world=None)
    with pm.Model() as model:
        pass
    spec = ModelSpec(likelihood="preference", world=None)
    assert model_spec(attach_spec(model, spec)) is spec
