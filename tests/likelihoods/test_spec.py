import numpy as np
import pymc as pm
import pytest
from pymc.model.fgraph import clone_model

import pm_birl
from pm_birl.errors import ParameterError
from pm_birl.likelihoods.spec import ModelSpec, model_spec, record_spec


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
        pm.Data("phi_worse", np.zeros((2, 3)))
    with pytest.raises(ParameterError, match="likelihood"):
        record_spec(model, likelihood="maxent", world=None, prior="normal", prior_scale=1, beta=1)
    record_spec(model, likelihood="preference", world=None, prior="Normal", prior_scale=2, beta=3)
    spec = model_spec(model)
    assert spec.likelihood == "preference" and spec.world is None and spec.beta == 3.0
    assert spec.prior is None  # the model has no free w
    np.testing.assert_array_equal(spec.data["phi_worse"], np.zeros((2, 3)))


def test_a_model_without_data_cannot_record_a_spec():
    with pm.Model() as model:
        pm.Normal("w")
    with pytest.raises(ParameterError, match="pm.Data"):
        record_spec(
            model, likelihood="boltzmann", world=None, prior="normal", prior_scale=1, beta=1
        )


@pytest.fixture(scope="module")
def demo_pair(world):
    first = pm_birl.demonstrate(world, [1.0, -1.0], n_trajectories=3, horizon=4, rng=1)
    second = pm_birl.demonstrate(world, [-1.0, 1.0], n_trajectories=3, horizon=4, rng=2)
    return first, second


def test_the_spec_reads_the_data_after_set_data(world, demo_pair):
    first, second = demo_pair
    model = pm_birl.boltzmann_model(world, first, beta=2.0)
    with model:
        pm.set_data(
            {
                "demo_state": second.states,
                "demo_action": second.actions,
                "demo_trajectory": second.trajectory,
            },
            coords={"demo": np.arange(len(second))},
        )
    spec = model_spec(model)
    np.testing.assert_array_equal(spec.data["demo_state"], second.states)
    np.testing.assert_array_equal(spec.data["demo_action"], second.actions)
    np.testing.assert_array_equal(spec.data["demo_trajectory"], second.trajectory)
    assert spec.world is world.mdp  # the world data did not change


def test_the_spec_reads_a_new_world_after_set_data(world, demo_pair):
    model = pm_birl.boltzmann_model(world, demo_pair[0])
    features = world.mdp.features[..., ::-1].copy()
    with model:
        pm.set_data({"features": features})
    spec = model_spec(model)
    assert spec.world is not world.mdp
    np.testing.assert_array_equal(spec.world.features, features)
    np.testing.assert_array_equal(spec.world.indptr, world.mdp.indptr)
    assert spec.world.discount == world.mdp.discount
    assert spec.world.feature_names == world.mdp.feature_names
    np.testing.assert_array_equal(spec.world.start_states, world.mdp.start_states)


def test_the_spec_survives_clone_model_and_copy(world, demo_pair):
    demos = demo_pair[0]
    model = pm_birl.boltzmann_model(world, demos, beta=2.5, prior="uniform", prior_scale=3.0)
    for copy in (clone_model(model), model.copy()):
        spec = model_spec(copy, likelihood="boltzmann")
        assert spec.world is world.mdp
        assert (spec.prior, spec.prior_scale, spec.beta) == ("uniform", 3.0, 2.5)
        np.testing.assert_array_equal(spec.data["demo_action"], demos.actions)


def test_the_spec_follows_pm_do(world, demo_pair):
    demos = demo_pair[0]
    model = pm_birl.boltzmann_model(world, demos, beta=pm.Gamma.dist(2.0, 0.5))
    assert model_spec(model).beta is None
    fixed = pm.do(model, {"beta": 3.0})
    spec = model_spec(fixed)
    assert spec.beta == 3.0 and spec.prior == "normal"
    np.testing.assert_array_equal(spec.data["demo_state"], demos.states)
    at_w = model_spec(pm.do(model, {"w": np.array([1.0, -1.0])}))
    assert at_w.prior is None and at_w.beta is None  # w is no longer free, beta still is


def test_the_spec_follows_pm_observe(world, demo_pair):
    demos = demo_pair[0]
    model = pm_birl.boltzmann_model(world, demos, beta=pm.Gamma.dist(2.0, 0.5))
    observed = pm.observe(model, {"beta": 4.0})
    spec = model_spec(observed)
    assert spec.world is world.mdp and spec.prior == "normal" and spec.beta == 4.0
    np.testing.assert_array_equal(spec.data["demo_action"], demos.actions)


def test_policy_walk_reads_the_spec_of_an_intervened_model(world, demo_pair):
    """PolicyWalk checks its kernel's log posterior against the model's at the start."""
    from pm_birl.fitting.policy_walk import PolicyWalk

    model = pm_birl.boltzmann_model(
        world, demo_pair[0], beta=pm.Gamma.dist(2.0, 0.5), prior="uniform", prior_scale=2.0
    )
    fixed = pm.do(model, {"beta": 3.0})
    with fixed:
        step = PolicyWalk(delta=0.5, rng=0)  # check_logp=True raises on a mismatch
    assert step.rmax == 2.0 and step._beta_fixed == 3.0
    with clone_model(model):
        assert PolicyWalk(delta=0.5, rng=0)._beta_fixed is None  # beta still free
