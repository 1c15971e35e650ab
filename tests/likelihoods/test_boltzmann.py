"""boltzmann_model: structure, logp against a hand computation, priors, sampling, data swaps."""

import ctypes
import warnings

import arviz as az
import numpy as np
import nutpie
import pymc as pm
import pytensor
import pytest
import xarray as xr
from scipy import stats
from scipy.special import logsumexp

import pm_birl
from pm_birl.errors import DemonstrationError, ParameterError, PMBirlError
from pm_birl.ops import OptimalQ
from pm_birl.priors import PRIORS
from pm_birl.testing import away_from_ties, dense_optimal_q, random_mdp, tie_free_weights

DATA_NAMES = (
    "features",
    "transition_indptr",
    "transition_indices",
    "transition_probs",
    "action_mask",
    "terminal",
)


# --- worlds and a hand computation of the log-likelihood ----------------------------------
def grid(seed=0, slip=0.1):
    return pm_birl.GridWorld(size=4, n_features=3, slip=slip, seed=seed, goals=[(3, 3)])


def rand_world():
    """Non-square, with terminal states and dropped actions."""
    return random_mdp(9, 3, 4, n_terminal=1, drop_actions=True, discount=0.9, rng=41)


def hand_loglik_per_demo(mdp, demos, w, beta):
    """``beta Q*[s_i, a_i] - logsumexp_b beta Q*[s_i, b]`` over the available ``b``."""
    Q = dense_optimal_q(mdp, w)
    out = []
    for s, a in zip(demos.states, demos.actions, strict=True):
        out.append(beta * Q[s, a] - logsumexp(beta * Q[s][mdp.action_mask[s]]))
    return np.array(out)


def hand_loglik(mdp, demos, w, beta):
    return float(hand_loglik_per_demo(mdp, demos, w, beta).sum())


def world_values(world, demos):
    mdp = world.mdp if hasattr(world, "mdp") else world
    return {
        "features": mdp.features,
        "transition_indptr": mdp.indptr,
        "transition_indices": mdp.indices,
        "transition_probs": mdp.probs,
        "action_mask": mdp.action_mask,
        "terminal": mdp.terminal,
        "demo_state": demos.states,
        "demo_action": demos.actions,
    }


# --- structure ----------------------------------------------------------------------------
def test_model_structure_names_dims_and_coords():
    world = grid()
    demos = pm_birl.demonstrate(world, [1.0, -0.5, 0.2], rng=0)
    model = pm_birl.boltzmann_model(world, demos, beta=5.0)
    assert [rv.name for rv in model.free_RVs] == ["w"]
    assert model.named_vars_to_dims["w"] == ("feature",)
    assert list(model.coords["feature"]) == ["f0", "f1", "f2"]
    assert list(model.coords["action"]) == ["up", "right", "down", "left"]
    assert len(model.coords["demo"]) == len(demos) == 15
    assert [rv.name for rv in model.observed_RVs] == ["actions"]
    assert model.named_vars_to_dims["actions"] == ("demo",)
    for name in (*DATA_NAMES, "demo_state", "demo_action"):
        assert name in model.named_vars, name
    assert model.named_vars_to_dims["features"] == ("state", "action", "feature")
    ops = [
        v.owner.op
        for v in pytensor.graph.ancestors([model.logp()])
        if v.owner and isinstance(v.owner.op, OptimalQ)
    ]
    assert ops and all(op.cache for op in ops)


def test_random_world_coords_fall_back_to_action_slots():
    mdp = rand_world()
    demos = pm_birl.demonstrate(mdp, np.ones(4), rng=1)
    model = pm_birl.boltzmann_model(mdp, demos, beta=2.0, cache=False)
    assert list(model.coords["action"]) == [0, 1, 2]
    assert model.named_vars_to_dims["w"] == ("feature",)


# --- logp against a hand computation -------------------------------------------------------
@pytest.mark.parametrize("make_world", [grid, rand_world], ids=["grid", "random"])
def test_logp_equals_hand_computation_with_normal_prior(make_world):
    world = make_world()
    mdp = world.mdp if hasattr(world, "mdp") else world
    demos = pm_birl.demonstrate(world, tie_free_weights(mdp, rng=42)[0], beta=2.0, rng=2)
    beta, scale = 3.0, 1.5
    model = pm_birl.boltzmann_model(world, demos, beta=beta, prior_scale=scale)
    logp = model.compile_logp()
    dlogp = model.compile_dlogp()

    def hand(x):
        return hand_loglik(mdp, demos, x, beta) + stats.norm(0, scale).logpdf(x).sum()

    eps = 1e-6
    for w in tie_free_weights(mdp, 4, rng=43):
        np.testing.assert_allclose(logp({"w": w}), hand(w), rtol=1e-10)
        # the gradient too (dropped actions give -inf logits in the random world)
        fd = [(hand(w + eps * e) - hand(w - eps * e)) / (2 * eps) for e in np.eye(len(w))]
        g = dlogp({"w": w})
        assert np.isfinite(g).all()
        np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6)


def test_repeated_pairs_add_up_in_the_numba_gradient():
    """Each pair is one scalar gather whose gradient is a scatter-add into the S x A table:
    repeated pairs must accumulate (not overwrite), in the numba mode nutpie compiles."""
    world = rand_world()
    mdp = world
    demos = pm_birl.demonstrate(world, tie_free_weights(mdp, rng=5)[0], beta=2.0, rng=6)
    reps = np.tile(np.arange(len(demos)), 7)[: 5 * len(demos) + 3]  # uneven repeat counts
    many = pm_birl.Demonstrations(demos.states[reps], demos.actions[reps])
    beta = 2.5
    model = pm_birl.boltzmann_model(world, many, beta=beta)
    logp = model.logp(sum=False)[1]  # the observed actions' pointwise terms
    grad = pytensor.grad(logp.sum(), model.value_vars[0])
    fn = pytensor.function(model.value_vars, [logp, grad], mode="NUMBA")
    counts = np.zeros(mdp.action_mask.shape)
    np.add.at(counts, (many.states, many.actions), 1.0)
    eps = 1e-6
    for w in tie_free_weights(mdp, 3, rng=7):
        pointwise, g = fn(w)
        np.testing.assert_allclose(
            pointwise, hand_loglik_per_demo(mdp, many, w, beta), rtol=1e-10, atol=1e-12
        )

        def by_counts(x):
            Q = dense_optimal_q(mdp, x)
            table = np.where(mdp.action_mask, beta * Q, -np.inf)
            live = mdp.action_mask.any(axis=1)
            lp = table[live] - logsumexp(table[live], axis=1, keepdims=True)
            return float(np.sum(counts[live] * np.where(mdp.action_mask[live], lp, 0.0)))

        fd = [
            (by_counts(w + eps * e) - by_counts(w - eps * e)) / (2 * eps) for e in np.eye(len(w))
        ]
        np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6)


def test_logp_with_laplace_uniform_and_dist_priors():
    world = rand_world()
    demos = pm_birl.demonstrate(world, np.array([1.0, -1.0, 0.5, 0.0]), rng=3)
    w = np.array([0.3, -0.8, 0.45, 0.1])
    lik = hand_loglik(world, demos, w, 2.0)

    m = pm_birl.boltzmann_model(world, demos, beta=2.0, prior="laplace", prior_scale=0.7)
    prior = stats.laplace(0, 0.7).logpdf(w).sum()
    np.testing.assert_allclose(m.compile_logp()({"w": w}), lik + prior, rtol=1e-10)

    m = pm_birl.boltzmann_model(world, demos, beta=2.0, prior="Uniform", prior_scale=2.0)
    value = np.log(w + 2.0) - np.log(2.0 - w)  # the interval transform
    prior = stats.uniform(-2.0, 4.0).logpdf(w).sum()
    got = m.compile_logp(jacobian=False)({"w_interval__": value})
    np.testing.assert_allclose(got, lik + prior, rtol=1e-10)

    # NumPy float64 parameters: PyTensor makes float32 constants of Python numbers that are
    # exact in float32, and the StudentT normalising constant would lose precision
    student = pm.StudentT.dist(nu=np.float64(3), sigma=np.float64(2), shape=4)
    m = pm_birl.boltzmann_model(world, demos, beta=2.0, prior=student)
    assert m.named_vars_to_dims["w"] == ("feature",)
    prior = stats.t(3, scale=2).logpdf(w).sum()
    np.testing.assert_allclose(m.compile_logp()({"w": w}), lik + prior, rtol=1e-10)


def test_logp_with_a_beta_prior():
    world = rand_world()
    demos = pm_birl.demonstrate(world, np.array([1.0, -1.0, 0.5, 0.0]), rng=4)
    model = pm_birl.boltzmann_model(world, demos, beta=pm.Gamma.dist(alpha=2, beta=0.4))
    assert sorted(rv.name for rv in model.free_RVs) == ["beta", "w"]
    logp = model.compile_logp(jacobian=False)
    w = np.array([0.2, 0.5, -0.3, 1.0])
    for b in (0.5, 2.0, 7.5):
        expected = (
            hand_loglik(world, demos, w, b)
            + stats.norm().logpdf(w).sum()
            + stats.gamma(2, scale=1 / 0.4).logpdf(b)
        )
        np.testing.assert_allclose(logp({"w": w, "beta_log__": np.log(b)}), expected, rtol=1e-10)


def test_logp_and_gradient_stay_finite_when_a_demonstrated_action_is_very_unlikely():
    """With a large beta, or far from the demonstrator's w, ``P(a_i | s_i)`` underflows.

    The log-likelihood must be computed as ``beta Q - logsumexp(beta Q)``, not as the log
    of a softmax that has underflowed to 0 (logp -inf in Python mode, NaN gradient).
    """
    world = grid()
    mdp = world.mdp
    w_true = tie_free_weights(mdp, rng=44)[0]
    demos = pm_birl.demonstrate(world, w_true, rng=5)  # optimal demonstrator
    beta, scale = 3.0, 1.5  # the model of the hand-computation test: its graphs are cached
    model = pm_birl.boltzmann_model(world, demos, beta=beta, prior_scale=scale)
    for k in range(8, 400, 8):
        w = -k * w_true
        Q = dense_optimal_q(mdp, w)
        gaps = beta * (Q[demos.states].max(axis=1) - Q[demos.states, demos.actions])
        if gaps.max() > 800 and away_from_ties(mdp, w, margin=1e-3):
            break
    assert gaps.max() > 800, "the point must make some demonstrated action underflow"

    def hand(x):
        return hand_loglik(mdp, demos, x, beta) + stats.norm(0, scale).logpdf(x).sum()

    eps = 1e-6
    fd = np.array([(hand(w + eps * e) - hand(w - eps * e)) / (2 * eps) for e in np.eye(len(w))])
    for mode in (None, "FAST_COMPILE"):
        lp = model.compile_logp(mode=mode)({"w": w})
        g = model.compile_dlogp(mode=mode)({"w": w})
        assert np.isfinite(lp) and np.isfinite(g).all(), (mode, lp, g)
        np.testing.assert_allclose(lp, hand(w), rtol=1e-10)
        np.testing.assert_allclose(g, fd, rtol=1e-5)


# --- sampling -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fitted():
    """A small fit with a fixed beta, its log-likelihood and both predictive samples."""
    world = rand_world()
    w_true = np.array([1.0, -1.0, 0.5, 0.0])
    demos = pm_birl.demonstrate(world, w_true, beta=2.0, rng=6)
    model = pm_birl.boltzmann_model(world, demos, beta=2.0)
    # nutpie directly (what pm.sample runs), to reuse the compiled model with `with_data`
    compiled = nutpie.compile_pymc_model(model)
    idata = nutpie.sample(compiled, draws=200, tune=200, chains=2, seed=8, progress_bar=False)
    return world, demos, model, idata, compiled


def test_sampling_with_fixed_beta(fitted):
    world, demos, model, idata, _ = fitted
    assert isinstance(idata, xr.DataTree)
    post = idata["posterior"]
    assert post["w"].dims == ("chain", "draw", "feature")
    assert post["w"].shape == (2, 200, 4)
    assert list(post["feature"].values) == ["f0", "f1", "f2", "f3"]
    assert np.isfinite(post["w"].values).all()
    assert "beta" not in post.data_vars
    assert int(idata["sample_stats"]["diverging"].sum()) == 0


def test_sampling_with_a_beta_prior(sample_kw):
    world = grid()
    demos = pm_birl.demonstrate(world, [1.0, -0.5, 0.2], beta=3.0, rng=7)
    model = pm_birl.boltzmann_model(world, demos, beta=pm.Gamma.dist(alpha=2, beta=0.4))
    idata = pm.sample(
        draws=100, tune=150, chains=2, cores=2, random_seed=9, model=model, **sample_kw
    )
    assert isinstance(idata, xr.DataTree), "pm.sample returns an xarray.DataTree"
    assert {"posterior", "sample_stats", "observed_data"} <= set(idata.children)
    beta = idata["posterior"]["beta"]
    assert beta.dims == ("chain", "draw") and (beta.values > 0).all()
    assert idata["posterior"]["w"].dims == ("chain", "draw", "feature")


def test_log_likelihood_group_and_loo(fitted):
    world, demos, model, idata, _ = fitted
    full = idata.copy()
    pm.compute_log_likelihood(full, model=model, progressbar=False)
    assert "log_likelihood" not in idata.children
    ll = full["log_likelihood"]["actions"]
    assert ll.dims == ("chain", "draw", "demo")
    assert ll.shape == (2, 200, len(demos))
    post = idata["posterior"]["w"]
    for c, d in ((0, 0), (1, 123)):
        w = post.values[c, d]
        np.testing.assert_allclose(
            ll.values[c, d], hand_loglik_per_demo(world, demos, w, 2.0), rtol=1e-9, atol=1e-12
        )
    with warnings.catch_warnings():
        # a handful of influential demonstrations in a tiny data set may trip Pareto k
        warnings.filterwarnings("ignore", message="Estimated shape parameter of Pareto")
        res = az.loo(full)
    assert np.isfinite(res.elpd) and res.elpd < 0
    assert res.n_data_points == len(demos)


def _check_actions(actions, world, demos):
    actions = np.asarray(actions)
    assert np.issubdtype(actions.dtype, np.integer)
    assert actions.min() >= 0 and actions.max() < world.n_actions
    avail = world.action_mask[demos.states]  # (demo, action)
    flat = actions.reshape(-1, len(demos))
    assert avail[np.arange(len(demos))[None, :], flat].all(), "an unavailable action was drawn"


def test_prior_and_posterior_predictive_actions_are_available(fitted):
    world, demos, model, idata, _ = fitted
    assert (~world.action_mask[demos.states]).any(), "the test needs dropped actions"
    prior = pm.sample_prior_predictive(draws=200, model=model, random_seed=10)
    a = prior["prior_predictive"]["actions"]
    assert a.dims == ("chain", "draw", "demo")
    _check_actions(a.values, world, demos)
    post = pm.sample_posterior_predictive(idata, model=model, random_seed=11, progressbar=False)
    a = post["posterior_predictive"]["actions"]
    assert a.dims == ("chain", "draw", "demo") and a.shape == (2, 200, len(demos))
    _check_actions(a.values, world, demos)
    # the fitted model reproduces most demonstrated actions
    assert (a.values == demos.actions).mean() > 0.5


# --- swapping the world -------------------------------------------------------------------
@pytest.fixture(scope="module")
def two_grids():
    w0 = np.array([1.0, -0.5, 0.2])
    g1, g2 = grid(seed=0, slip=0.1), grid(seed=1, slip=0.2)
    d1 = pm_birl.demonstrate(g1, w0, beta=3.0, rng=12)
    d2 = pm_birl.demonstrate(g2, w0, beta=3.0, rng=13)
    for name, v1 in world_values(g1, d1).items():
        assert v1.shape == world_values(g2, d2)[name].shape, name
    return (g1, d1), (g2, d2)


def test_set_data_changes_the_logp_without_recompiling(two_grids):
    (g1, d1), (g2, d2) = two_grids
    model = pm_birl.boltzmann_model(g1, d1, beta=3.0, prior_scale=1.5)
    logp = model.compile_logp()
    points = [{"w": w} for w in tie_free_weights(g1.mdp, 3, rng=45)]
    before = [logp(p) for p in points]
    with model:
        pm.set_data(world_values(g2, d2))
    after = [logp(p) for p in points]
    fresh = pm_birl.boltzmann_model(g2, d2, beta=3.0, prior_scale=1.5).compile_logp()
    for p, b, a in zip(points, before, after, strict=True):
        assert a != b
        np.testing.assert_allclose(a, fresh(p), rtol=1e-12)
        prior = stats.norm(0, 1.5).logpdf(p["w"]).sum()
        np.testing.assert_allclose(a, hand_loglik(g2.mdp, d2, p["w"], 3.0) + prior, rtol=1e-10)
    # back to the first world
    with model:
        pm.set_data(world_values(g1, d1))
    np.testing.assert_allclose([logp(p) for p in points], before, rtol=1e-12)


def _nutpie_logp(compiled, x):
    """logp and gradient of nutpie's compiled C function (what its sampler calls)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    grad, logp = np.zeros_like(x), np.zeros(())
    ptr = ctypes.POINTER(ctypes.c_double)
    status = compiled.compiled_logp_func.ctypes(
        x.size,
        x.ctypes.data_as(ptr),
        grad.ctypes.data_as(ptr),
        logp.ctypes.data_as(ptr),
        ctypes.c_void_p(compiled.user_data.ctypes.data),
    )
    assert status == 0
    return float(logp), grad


def test_nutpie_with_data_samples_the_other_world(fitted):
    world1, demos1, model1, _, compiled = fitted
    world2 = random_mdp(9, 3, 4, n_terminal=1, drop_actions=True, discount=0.9, rng=46)
    demos2 = pm_birl.demonstrate(world2, np.array([-1.0, 0.5, 1.0, 0.0]), beta=2.0, rng=47)
    assert len(demos2) == len(demos1)
    v2 = world_values(world2, demos2)
    swapped = compiled.with_data(**v2)
    names = {var.name: key for var, key in compiled.shared_var_keys.items()}
    for name in ("features", "transition_indices", "action_mask", "demo_action"):
        np.testing.assert_array_equal(swapped.shared_data[names[name]], v2[name])
        assert not np.array_equal(compiled.shared_data[names[name]], v2[name])

    def hand(world, demos, x):
        return hand_loglik(world, demos, x, 2.0) + stats.norm().logpdf(x).sum()

    # the compiled function now evaluates the second world, the original still the first
    eps = 1e-6
    for w in tie_free_weights(world2, 3, rng=48):
        lp, g = _nutpie_logp(swapped, w)
        np.testing.assert_allclose(lp, hand(world2, demos2, w), rtol=1e-10)
        fd = [(hand(world2, demos2, w + eps * e) - hand(world2, demos2, w - eps * e)) / (2 * eps)
              for e in np.eye(4)]  # fmt: skip
        np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(
            _nutpie_logp(compiled, w)[0], hand(world1, demos1, w), rtol=1e-10
        )
    idata = nutpie.sample(swapped, draws=100, tune=100, chains=2, seed=14, progress_bar=False)
    assert idata["posterior"]["w"].shape == (2, 100, 4)
    assert np.isfinite(idata["posterior"]["w"].values).all()


# --- bad input ------------------------------------------------------------------------------
def _bad_cases():
    g = grid()
    d = pm_birl.demonstrate(g, [1.0, -0.5, 0.2], rng=15)
    big = pm_birl.GridWorld(size=6, n_features=3, seed=0)
    d_big = pm_birl.demonstrate(big, [1.0, -0.5, 0.2], rng=16)
    few = random_mdp(16, 2, 3, rng=17)  # same number of states, fewer action slots
    dropped = random_mdp(9, 3, 3, n_terminal=1, drop_actions=True, rng=18)
    s_bad = int(np.flatnonzero((~dropped.action_mask).any(axis=1) & ~dropped.terminal)[0])
    a_bad = int(np.flatnonzero(~dropped.action_mask[s_bad])[0])
    P, D = ParameterError, DemonstrationError
    bad_pair = pm_birl.Demonstrations([s_bad], [a_bad])
    return [
        ("beta-zero", g, d, dict(beta=0.0), P, "beta"),
        ("beta-negative", g, d, dict(beta=-2.0), P, "beta"),
        ("beta-nan", g, d, dict(beta=float("nan")), P, "beta"),
        ("beta-inf", g, d, dict(beta=float("inf")), P, "beta"),
        ("beta-vector-prior", g, d, dict(beta=pm.Gamma.dist(2, 1, shape=2)), P, "beta"),
        ("prior-unknown", g, d, dict(prior="cauchy"), P, "normal.*laplace.*uniform"),
        ("prior-not-a-dist", g, d, dict(prior=3.0), P, "prior"),
        ("prior-shape", g, d, dict(prior=pm.Normal.dist(shape=5)), P, "shape"),
        ("prior-scale-zero", g, d, dict(prior_scale=0.0), P, "prior_scale"),
        ("prior-scale-negative", g, d, dict(prior_scale=-1.0), P, "prior_scale"),
        ("demos-from-a-bigger-world", g, d_big, {}, D, "out of range"),
        ("demos-with-too-many-actions", few, d, {}, D, "out of range"),
        ("demos-not-demonstrations", g, (d.states, d.actions), {}, D, "Demonstrations"),
        ("demos-array", g, np.array([[0, 1]]), {}, D, "Demonstrations"),
        ("demos-in-terminal-state", g, pm_birl.Demonstrations([15], [0]), {}, D, "terminal"),
        ("demos-unavailable-action", dropped, bad_pair, {}, D, "not available"),
    ]


@pytest.mark.parametrize("case", _bad_cases(), ids=lambda c: c[0])
def test_bad_input_raises_a_named_error_before_compiling(case, no_compilation):
    _, world, demos, kwargs, error, match = case
    assert issubclass(error, PMBirlError) and issubclass(error, ValueError)
    with pytest.raises(error, match=match):
        pm_birl.boltzmann_model(world, demos, **kwargs)


def test_unknown_prior_message_lists_the_valid_names(no_compilation):
    g = grid()
    d = pm_birl.demonstrate(g, [1.0, -0.5, 0.2], rng=19)
    with pytest.raises(ParameterError) as info:
        pm_birl.boltzmann_model(g, d, prior="horseshoe")
    for name in PRIORS:
        assert repr(name) in str(info.value)
    assert "'horseshoe'" in str(info.value)
