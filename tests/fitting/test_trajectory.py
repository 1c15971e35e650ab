"""fit_trajectory_birl: the iterative fit on the 8x8 grid and a small controller graph."""

import numpy as np
import pytest

import pm_birl
from pm_birl import metrics
from pm_birl.errors import DemonstrationError, ParameterError
from pm_birl.fitting.trajectory import fit_trajectory_birl, sample_trajectories
from pm_birl.likelihoods.spec import model_spec
from pm_birl.likelihoods.trajectory import check_trajectories
from pm_birl.planning import uniform_policy
from pm_birl.testing import branching_graph


@pytest.fixture(scope="module")
def grid_fit():
    world = pm_birl.GridWorld(size=8, n_features=4, slip=0.1)
    w_true = np.random.default_rng(0).normal(size=4)
    expert = pm_birl.demonstrate(world, w_true, n_trajectories=10, horizon=20, rng=1)
    res = fit_trajectory_birl(world, expert, iterations=8, beta=1.0, random_seed=2)
    return world, w_true, expert, res


def test_grid_fit_recovers_the_reward(grid_fit):
    world, w_true, _, res = grid_fit
    nevd = metrics.normalized_evd(world, w_true, res.w)
    cos = metrics.centred_cosine(w_true, res.w)
    assert nevd < 0.05, nevd
    assert cos > 0.9, cos


def test_each_fit_raises_the_expert_likelihood(grid_fit):
    _, _, expert, res = grid_fit
    h = res.history
    gain = h["log_likelihood"].values - h["log_likelihood_before_fit"].values
    assert (gain > 0).all(), gain
    # the first fit starts at w = 0, where every candidate ties
    n_exp, k0 = expert.n_trajectories, int(h["n_generated"].values[0])
    np.testing.assert_allclose(
        h["log_likelihood_before_fit"].values[0], -n_exp * np.log(1 + k0), rtol=1e-12
    )
    assert h["log_likelihood"].values[0] > -n_exp * np.log(1 + k0) + 5.0


def test_history_and_posterior_layout(grid_fit):
    world, _, _, res = grid_fit
    h = res.history
    assert h["w"].dims == ("iteration", "feature")
    assert h.sizes["iteration"] == 8
    np.testing.assert_array_equal(h["n_generated"].values, 5 + np.arange(8))
    assert res.generated.n_trajectories == 5 + 7
    check_trajectories(world, res.generated, name="generated")
    post = res.idata["posterior"]
    assert post.attrs["point_estimate"] is True
    assert post["w"].shape == (1, 1, 4)
    np.testing.assert_allclose(post["w"].values[0, 0], h["w"].values[-1])
    assert h["converged"].dtype == bool
    assert ((h["expert_agreement"] >= 0) & (h["expert_agreement"] <= 1)).all()
    # the model holds the final generated set
    assert model_spec(res.model).data["generated_counts"].shape[0] == 12
    assert res.seconds > 0 and res.method == "map"


def test_controller_graph_fit_is_seeded_and_prefers_the_expert_path():
    world = branching_graph()
    w_true = np.array([-1.0, 2.0])
    # rng=9: with the draws of the one rollout loop, rng=3 gives an expert whose MAP is so
    # flat that the cached planner's round-off moves it by 1e-3 (as it did before the loop)
    expert = pm_birl.demonstrate(world, w_true, n_trajectories=4, horizon=6, rng=9)
    kw = dict(iterations=4, n_initial=3, beta=1.0, random_seed=4)
    a = fit_trajectory_birl(world, expert, **kw)
    b = fit_trajectory_birl(world, expert, **kw)
    # the same rollouts; the same optima up to the optimiser's tolerance (a second run
    # starts the planner from its per-thread policy cache, which changes round-off only)
    np.testing.assert_array_equal(a.generated.states, b.generated.states)
    np.testing.assert_array_equal(a.generated.actions, b.generated.actions)
    np.testing.assert_allclose(a.history["w"].values, b.history["w"].values, atol=1e-4)
    h = a.history
    assert (h["log_likelihood"] > h["log_likelihood_before_fit"]).all()
    assert metrics.normalized_evd(world, w_true, a.w) < 0.05
    assert h["expert_agreement"].values[-1] == 1.0


def test_boltzmann_generator_and_world_starts():
    world = branching_graph()
    expert = pm_birl.demonstrate(world, [-1.0, 2.0], n_trajectories=3, horizon=6, rng=5)
    res = fit_trajectory_birl(
        world, expert, iterations=2, n_initial=2, generator="boltzmann", generator_beta=2.0,
        start_states="world", random_seed=6,
    )  # fmt: skip
    assert res.history.attrs["generator"] == "boltzmann"
    assert res.generated.n_trajectories == 3


def test_progress_bar_over_the_iterations(capsys):
    world = branching_graph()
    expert = pm_birl.demonstrate(world, [-1.0, 2.0], n_trajectories=3, horizon=6, rng=5)
    kw = dict(iterations=3, n_initial=2, random_seed=6)
    fit_trajectory_birl(world, expert, **kw)  # default: stderr is not a terminal here
    assert capsys.readouterr() == ("", "")
    res = fit_trajectory_birl(world, expert, progressbar=True, **kw)
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.splitlines()
    assert all(line.startswith("trajectory fit (map)") for line in lines), err
    assert "0/3" in lines[0] and "compiling the model" in lines[0]  # shown from the start
    ll = res.history["log_likelihood"].values[-1]
    assert "3/3" in lines[-1] and f"log-likelihood {ll:.4g}" in lines[-1]


def test_sample_trajectories_follow_the_graph():
    world = branching_graph()
    demos = sample_trajectories(
        world, uniform_policy(world), n_trajectories=20, horizon=5, rng=7, first_id=3
    )
    check_trajectories(world, demos)
    assert set(np.unique(demos.trajectory)) == set(range(3, 23))
    assert not world.mdp.terminal[demos.states].any()


def test_bad_input_raises_named_errors():
    world = branching_graph()
    expert = pm_birl.demonstrate(world, [-1.0, 2.0], n_trajectories=2, horizon=4, rng=8)
    with pytest.raises(ParameterError, match=r"`iterations` must be an integer >= 1, got 0"):
        fit_trajectory_birl(world, expert, iterations=0)
    with pytest.raises(ParameterError, match=r"`n_initial` must be an integer >= 1"):
        fit_trajectory_birl(world, expert, n_initial=0)
    with pytest.raises(ParameterError, match=r"`horizon` must be an integer >= 1"):
        fit_trajectory_birl(world, expert, horizon=2.5)
    with pytest.raises(ParameterError, match=r"`method` must be one of"):
        fit_trajectory_birl(world, expert, method="gibbs")
    with pytest.raises(ParameterError, match=r"`generator_beta` is required"):
        fit_trajectory_birl(world, expert, generator="boltzmann")
    with pytest.raises(ParameterError, match=r"`start_states` must be 'expert' or 'world'"):
        fit_trajectory_birl(world, expert, start_states="anywhere")
    with pytest.raises(ParameterError, match=r"unknown MAP option\(s\) \['draws'\]"):
        fit_trajectory_birl(world, expert, draws=100)
    with pytest.raises(ParameterError, match=r"`progressbar` must be True, False or None"):
        fit_trajectory_birl(world, expert, progressbar="yes")
    leaving = pm_birl.Demonstrations.from_trajectories([[(0, 1), (1, 0)]])
    with pytest.raises(DemonstrationError, match="`expert`: trajectory 0 leaves the graph"):
        fit_trajectory_birl(world, leaving)
    with pytest.raises(DemonstrationError, match="`expert` must be pm_birl.Demonstrations"):
        fit_trajectory_birl(world, [(0, 0)])
    with pytest.raises(DemonstrationError, match=r"`start_states`\[0\] = 5 is terminal"):
        sample_trajectories(world, uniform_policy(world), n_trajectories=1, horizon=2,
                            start_states=np.array([5]))  # fmt: skip
    with pytest.raises(ParameterError, match=r"`policy`\[0\] sums to 0.5"):
        pol = uniform_policy(world)
        pol[0] /= 2
        sample_trajectories(world, pol, n_trajectories=1, horizon=2)


@pytest.mark.slow
def test_nuts_iterations_use_the_posterior_mean():
    """About 90 s: each iteration compiles and samples (nutpie through fitting.fit)."""
    world = pm_birl.GridWorld(size=4, n_features=3, slip=0.1)
    expert = pm_birl.demonstrate(world, [1.0, -1.0, 0.3], n_trajectories=4, horizon=8, rng=0)
    res = fit_trajectory_birl(
        world, expert, iterations=2, method="nuts", random_seed=0, draws=100, tune=100,
        chains=2, cores=1,
    )  # fmt: skip
    mean = res.idata["posterior"]["w"].mean(("chain", "draw")).values
    np.testing.assert_allclose(res.w, mean)
    assert not res.idata["posterior"].attrs.get("point_estimate", False)
    h = res.history
    assert (h["log_likelihood"] > h["log_likelihood_before_fit"]).all()


def test_policy_walk_iterations_record_a_complete_history():
    """fit_trajectory_birl(method="policy_walk") on a 4x4 grid with 2 features, via fit()."""
    world = pm_birl.GridWorld(size=4, n_features=2, slip=0.1, seed=0)
    expert = pm_birl.demonstrate(world, [1.0, -1.0], n_trajectories=4, horizon=6, rng=0)
    res = fit_trajectory_birl(
        world, expert, iterations=3, n_initial=2, method="policy_walk", prior="uniform",
        prior_scale=2.0, delta=0.1, rmax=2.0, n_steps=10, draws=200, tune=20, chains=2,
        cores=1, random_seed=5,
    )  # fmt: skip
    h = res.history
    assert h.sizes["iteration"] == 3 and h.attrs["method"] == "policy_walk"
    np.testing.assert_array_equal(h["n_generated"].values, [2, 3, 4])
    for name in ("w", "log_likelihood", "log_likelihood_before_fit", "expert_agreement"):
        assert np.isfinite(h[name].values).all(), name
    assert "converged" not in h  # a MAP-only record
    assert res.generated.n_trajectories == 4
    post = res.idata["posterior"]
    assert post["w"].shape == (2, 200, 2)
    assert post.attrs["method"] == "policy_walk" and not post.attrs["point_estimate"]
    # the fitted reward is the posterior mean of lattice draws inside the box
    np.testing.assert_allclose(res.w, post["w"].mean(("chain", "draw")).values)
    w = post["w"].values
    np.testing.assert_allclose(w / 0.1, np.rint(w / 0.1), atol=1e-9)
    assert np.abs(w).max() < 2.0
    assert "accept_rate" in res.idata["sample_stats"]
    assert "log_likelihood" in res.idata.children
    # the data favour the expert's direction, w[0] > w[1], at every iteration
    assert (h["w"].values[:, 0] > h["w"].values[:, 1]).all()
    # the last model's generated set is the one its final step was built on
    assert model_spec(res.model).data["generated_counts"].shape[0] == 4
