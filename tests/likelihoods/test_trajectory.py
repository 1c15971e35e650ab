"""trajectory_model: structure, logp against the formula, predictive, log_likelihood, errors."""

import numpy as np
import pymc as pm
import pytest
import xarray as xr
from scipy import stats
from scipy.special import logsumexp

import pm_birl
from pm_birl.errors import DemonstrationError, ParameterError
from pm_birl.likelihoods.spec import model_spec
from pm_birl.likelihoods.trajectory import (
    check_trajectories,
    set_generated,
    trajectory_counts,
    trajectory_log_likelihood,
    trajectory_model,
)
from pm_birl.testing import dense_optimal_q, random_mdp, tie_free_weights


def grid():
    return pm_birl.GridWorld(size=4, n_features=3, slip=0.1, seed=0, goals=[(3, 3)])


def rand_world():
    """Non-square, with a terminal state and dropped actions."""
    return random_mdp(9, 3, 4, n_terminal=1, drop_actions=True, discount=0.9, rng=41)


def small_graph():
    """A 5-vertex controller graph: 0 -> {1, 2}, 1 -> {3, 0}, 2 -> 3 (slips to 4), 3 -> 4."""
    S, A = 5, 2
    P = np.zeros((S, A, S))
    P[0, 0, 1] = 1.0
    P[0, 1, 2] = 1.0
    P[1, 0, 3] = 1.0
    P[1, 1, 0] = 1.0
    P[2, 0, [3, 4]] = [0.8, 0.2]
    P[3, 0, 4] = 1.0
    feats = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5], [1.0, 1.0], [0.0, 0.0]])
    terminal = np.array([False, False, False, False, True])
    return pm_birl.ControllerGraph.from_arrays(
        P, feats, 0.9, terminal=terminal, start_states=np.array([0])
    )


def mdp_of(world):
    return world.mdp if hasattr(world, "mdp") else world


def reference_loglik(mdp, w, expert, generated, beta):
    """The formula, trajectory by trajectory, with the dense reference planner."""
    Q = dense_optimal_q(mdp, w)

    def zetas(demos):
        out = {}
        for s, a, j in zip(demos.states, demos.actions, demos.trajectory, strict=True):
            out[int(j)] = out.get(int(j), 0.0) + Q[s, a]
        return [out[j] for j in sorted(out)]

    zg = np.array(zetas(generated))
    return np.array(
        [beta * ze - logsumexp(beta * np.r_[ze, zg]) for ze in zetas(expert)], dtype=float
    )


def data_for(world, seed, n_expert=3, n_gen=4, horizon=6):
    mdp = mdp_of(world)
    w = tie_free_weights(mdp, rng=seed)[0]
    expert = pm_birl.demonstrate(world, w, n_trajectories=n_expert, horizon=horizon, rng=seed)
    generated = pm_birl.demonstrate(
        world, -w, beta=1.0, n_trajectories=n_gen, horizon=horizon, rng=seed + 1
    )
    return expert, generated


# --- structure ----------------------------------------------------------------------------
def test_model_structure_dims_data_and_spec():
    world = grid()
    expert, generated = data_for(world, 1)
    model = trajectory_model(world, expert, generated, beta=0.5, prior_scale=2.0)
    assert [rv.name for rv in model.free_RVs] == ["w"]
    assert model.named_vars_to_dims["w"] == ("feature",)
    assert [rv.name for rv in model.observed_RVs] == ["trajectories"]
    assert model.named_vars_to_dims["trajectories"] == ("expert",)
    assert model.named_vars_to_dims["expert_counts"] == ("expert", "state", "action")
    assert model.named_vars_to_dims["generated_counts"] == ("generated", "state", "action")
    assert list(model.coords["expert"]) == [0, 1, 2]
    assert len(model.coords["generated"]) == 4
    assert list(model.coords["action"]) == ["up", "right", "down", "left"]
    spec = model_spec(model, likelihood="trajectory")
    assert spec.beta == 0.5 and spec.prior == "normal" and spec.prior_scale == 2.0
    assert spec.world is world.mdp
    counts, ids = trajectory_counts(world, expert)
    np.testing.assert_array_equal(spec.data["expert_counts"], counts)
    assert spec.data["generated_counts"].shape == (4, 16, 4)
    # counts add up to the trajectory lengths
    np.testing.assert_array_equal(counts.sum(axis=(1, 2)), np.bincount(expert.trajectory))


# --- logp against the formula --------------------------------------------------------------
def test_the_number_of_expert_trajectories_is_not_a_constant_of_the_graph():
    """Every new data set must reuse PyTensor's disk cache of compiled graphs: the logp
    graphs of two data sets of 3 and 5 expert trajectories hold the same constants, and
    no input of either has a static length (a constant of n_expert zeros made every fit
    of new data compile again)."""
    from pytensor.graph.basic import Constant
    from pytensor.graph.traversal import graph_inputs

    world = grid()

    def signature(n_expert):
        expert, generated = data_for(world, 3, n_expert=n_expert)
        model = trajectory_model(world, expert, generated)
        inputs = list(graph_inputs([model.logp()]))
        consts = sorted(
            repr(np.asarray(c.data).tolist()) for c in inputs if isinstance(c, Constant)
        )
        shapes = {getattr(v.type, "shape", None) for v in inputs if not isinstance(v, Constant)}
        return consts, shapes

    (c3, s3), (c5, s5) = signature(3), signature(5)
    assert c3 == c5
    assert all(d is None for shape in s3 | s5 if shape for d in shape)


@pytest.mark.parametrize("make_world", [grid, rand_world, small_graph], ids=["grid", "rand", "cg"])
def test_logp_equals_the_formula(make_world):
    world = make_world()
    mdp = mdp_of(world)
    expert, generated = data_for(world, 5)
    beta, scale = 0.7, 1.5
    model = trajectory_model(world, expert, generated, beta=beta, prior_scale=scale)
    logp = model.compile_logp()
    pointwise = model.compile_logp(vars=model.observed_RVs, sum=False)
    for w in tie_free_weights(mdp, 3, rng=6):
        ref = reference_loglik(mdp, w, expert, generated, beta)
        np.testing.assert_allclose(pointwise({"w": w})[0], ref, rtol=1e-10, atol=1e-12)
        expected = ref.sum() + stats.norm(0, scale).logpdf(w).sum()
        np.testing.assert_allclose(logp({"w": w}), expected, rtol=1e-10)
        np.testing.assert_allclose(
            trajectory_log_likelihood(world, w, expert, generated, beta=beta),
            ref,
            rtol=1e-10,
            atol=1e-12,
        )


def test_gradient_matches_finite_differences():
    world = rand_world()
    mdp = world
    expert, generated = data_for(world, 7)
    model = trajectory_model(world, expert, generated, beta=0.7, prior_scale=1.5)
    dlogp = model.compile_dlogp()

    def f(x):
        return (
            reference_loglik(mdp, x, expert, generated, 0.7).sum()
            + stats.norm(0, 1.5).logpdf(x).sum()
        )

    eps = 1e-6
    for w in tie_free_weights(mdp, 2, rng=8):
        fd = [(f(w + eps * e) - f(w - eps * e)) / (2 * eps) for e in np.eye(len(w))]
        np.testing.assert_allclose(dlogp({"w": w}), fd, rtol=1e-5, atol=1e-6)


def test_logp_with_a_beta_prior():
    world = rand_world()
    expert, generated = data_for(world, 9)
    model = trajectory_model(world, expert, generated, beta=pm.Gamma.dist(alpha=2, beta=1))
    assert sorted(rv.name for rv in model.free_RVs) == ["beta", "w"]
    assert model_spec(model).beta is None
    logp = model.compile_logp(jacobian=False)
    w = tie_free_weights(world, rng=10)[0]
    for b in (0.3, 2.0):
        expected = (
            reference_loglik(world, w, expert, generated, b).sum()
            + stats.norm().logpdf(w).sum()
            + stats.gamma(2, scale=1.0).logpdf(b)
        )
        np.testing.assert_allclose(logp({"w": w, "beta_log__": np.log(b)}), expected, rtol=1e-10)


def test_logp_stays_finite_when_an_expert_trajectory_is_hopeless():
    """beta * (zeta_g - zeta_e) beyond 745: the log-softmax keeps logp and gradient finite."""
    world = grid()
    expert, generated = data_for(world, 11)
    model = trajectory_model(world, expert, generated, beta=0.7, prior_scale=1.5)
    logp = model.compile_logp(vars=model.observed_RVs, sum=False)
    dlogp = model.compile_dlogp()
    w = -7000.0 * tie_free_weights(world.mdp, rng=11)[0]  # against the expert's own reward
    ref = reference_loglik(world.mdp, w, expert, generated, 0.7)
    assert ref.min() < -800
    np.testing.assert_allclose(logp({"w": w})[0], ref, rtol=1e-10)
    assert np.isfinite(dlogp({"w": w})).all()


# --- growing the generated set without rebuilding ----------------------------------------
def test_set_generated_grows_the_set_for_compiled_functions():
    world = grid()
    expert, generated = data_for(world, 13, n_gen=2)
    model = trajectory_model(world, expert, generated, beta=0.5)
    logp = model.compile_logp(vars=model.observed_RVs)
    w = tie_free_weights(world.mdp, rng=14)[0]
    np.testing.assert_allclose(
        logp({"w": w}), reference_loglik(world.mdp, w, expert, generated, 0.5).sum(), rtol=1e-10
    )
    bigger = pm_birl.demonstrate(world, w, n_trajectories=6, horizon=5, rng=15)
    set_generated(model, bigger)
    assert len(model.coords["generated"]) == 6
    assert model_spec(model).data["generated_counts"].shape == (6, 16, 4)
    # the log-likelihood is close to 0 here (about -2e-5): round-off needs an atol as well
    np.testing.assert_allclose(
        logp({"w": w}), reference_loglik(world.mdp, w, expert, bigger, 0.5).sum(), rtol=1e-10,
        atol=1e-12,
    )  # fmt: skip


# --- predictive and log_likelihood -------------------------------------------------------
def test_prior_predictive_draws_candidate_indices():
    world = small_graph()
    expert, generated = data_for(world, 16, n_expert=2, n_gen=3, horizon=4)
    model = trajectory_model(world, expert, generated, beta=1.0)
    with model:
        prior = pm.sample_prior_predictive(200, random_seed=17)
    draws = prior["prior_predictive"]["trajectories"].values
    assert draws.shape == (1, 200, 2)
    assert draws.min() >= 0 and draws.max() <= 3
    assert np.unique(draws).size > 1  # the prior spreads over the candidates
    assert prior["prior"]["w"].shape == (1, 200, 2)


def test_compute_log_likelihood_matches_the_formula():
    world = grid()
    mdp = world.mdp
    expert, generated = data_for(world, 18)
    model = trajectory_model(world, expert, generated, beta=0.5)
    ws = np.array(tie_free_weights(mdp, 3, rng=19))
    idata = xr.DataTree.from_dict(
        {
            "posterior": xr.Dataset(
                {"w": (("chain", "draw", "feature"), ws[None])},
                coords={"chain": [0], "draw": np.arange(3), "feature": ["f0", "f1", "f2"]},
            )
        }
    )
    out = pm.compute_log_likelihood(idata, model=model, progressbar=False)
    ll = out["log_likelihood"]["trajectories"]
    assert ll.dims == ("chain", "draw", "expert")
    for d in range(3):
        ref = reference_loglik(mdp, ws[d], expert, generated, 0.5)
        np.testing.assert_allclose(ll.values[0, d], ref, rtol=1e-10)


# --- bad input ---------------------------------------------------------------------------
def test_a_trajectory_that_leaves_the_graph_is_named():
    world = small_graph()
    # 0 -(a0)-> 1 -(a0)-> 3 is fine; 0 -(a1)-> 2 then 1 is not an edge of (2, a0)
    good = pm_birl.Demonstrations.from_trajectories([[(0, 0), (1, 0), (3, 0)]])
    check_trajectories(world, good, name="expert")
    bad = pm_birl.Demonstrations.from_trajectories([[(0, 0), (1, 0)], [(0, 1), (1, 0)]])
    with pytest.raises(
        DemonstrationError, match=r"`expert`: trajectory 1 leaves the graph at step 0"
    ):
        trajectory_model(world, bad, good)
    with pytest.raises(
        DemonstrationError, match=r"`generated`: .*leaves the graph.*successors are \[2\]"
    ):
        trajectory_model(world, good, bad)


def test_interleaved_trajectory_ids_are_checked_in_array_order():
    world = small_graph()
    # trajectory 0 = (0,0),(1,0) and trajectory 1 = (0,1),(2,0), interleaved in the arrays
    demos = pm_birl.Demonstrations([0, 0, 1, 2], [0, 1, 0, 0], trajectory=[0, 1, 0, 1])
    check_trajectories(world, demos)
    counts, ids = trajectory_counts(world, demos)
    assert ids.tolist() == [0, 1]
    assert counts[0, 0, 0] == counts[0, 1, 0] == counts[1, 0, 1] == counts[1, 2, 0] == 1


@pytest.mark.parametrize(
    "states, actions, match",
    [
        ([0, 7], [0, 0], r"`expert`: `states`\[1\] = 7 is out of range"),
        ([0, 1], [0, 5], r"`expert`: `actions`\[1\] = 5 is out of range"),
        ([0, 3], [0, 1], r"`expert`: pair 1: action 1 is not available in state 3"),
        ([0, 4], [0, 0], r"`expert`: pair 1 demonstrates an action in terminal state 4"),
    ],
)
def test_out_of_range_and_unavailable_pairs(states, actions, match):
    world = small_graph()
    generated = pm_birl.Demonstrations.from_trajectories([[(0, 0)]])
    demos = pm_birl.Demonstrations(states, actions, trajectory=[0, 1])
    with pytest.raises(DemonstrationError, match=match):
        trajectory_model(world, demos, generated)


def test_empty_and_wrong_type_sets_and_bad_beta():
    world = small_graph()
    good = pm_birl.Demonstrations.from_trajectories([[(0, 0), (1, 0)]])
    with pytest.raises(DemonstrationError, match="demonstrations are empty"):
        pm_birl.Demonstrations.from_trajectories([])
    with pytest.raises(DemonstrationError, match="`generated` must be pm_birl.Demonstrations"):
        trajectory_model(world, good, [])
    with pytest.raises(DemonstrationError, match="`expert` must be pm_birl.Demonstrations"):
        trajectory_model(world, None, good)
    with pytest.raises(ParameterError, match="`beta` must be a finite number > 0"):
        trajectory_model(world, good, good, beta=0.0)
    with pytest.raises(ParameterError, match="`prior` must be one of"):
        trajectory_model(world, good, good, prior="cauchy")
    model = pm_birl.boltzmann_model(world, good, beta=1.0)
    with pytest.raises(ParameterError, match="has the 'boltzmann' likelihood"):
        set_generated(model, good)


@pytest.mark.parametrize("name", ["expert_counts", "generated_counts"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -1.0])
def test_a_bad_count_past_set_data_is_named_not_a_nan_logp(name, bad):
    """A count put in past the builder (``set_value``, as nutpie's ``with_data`` does) meets
    the in-graph check: a named error in every evaluation, never a NaN logp."""
    world = grid()
    expert = pm_birl.demonstrate(world, [1.0, -1.0, 0.5], n_trajectories=3, horizon=4, rng=0)
    generated = pm_birl.demonstrate(world, [0.0, 0.0, 1.0], n_trajectories=2, horizon=4, rng=1)
    model = trajectory_model(world, expert, generated)
    logp = model.compile_logp()
    point = {"w": np.array([0.3, -0.2, 0.1])}
    assert np.isfinite(logp(point))
    counts = model[name].get_value().copy()
    counts[0, 0, 0] = bad
    model[name].set_value(counts)
    with pytest.raises(DemonstrationError, match=f"{name}: every visit count must be finite"):
        logp(point)
