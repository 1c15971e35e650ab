"""preference_model (B-REX): logp against hand models, predictive sampling, log-likelihood, fit."""

import numpy as np
import nutpie
import pymc as pm
import pytest
from scipy import stats

import pm_birl
from pm_birl.data.preferences import Preferences, rank_by_return, rollouts
from pm_birl.errors import DemonstrationError, ParameterError, PMBirlError
from pm_birl.likelihoods.preferences import preference_model
from pm_birl.likelihoods.spec import model_spec
from pm_birl.metrics import centred_cosine, normalized_evd
from pm_birl.testing import random_mdp


def small():
    """A random world with terminal states, dropped actions and real-valued features."""
    world = random_mdp(10, 3, 3, n_terminal=1, drop_actions=True, discount=0.9, rng=21)
    w = np.array([0.7, -0.5, 0.2])
    trajs = rollouts(world, w, n_trajectories=8, horizon=6, beta=[None, 1.0, 0.2], rng=22)
    prefs = rank_by_return(trajs, w, world)
    # a contradictory label, as a noisy labeller would give
    pairs = np.vstack([prefs.pairs, prefs.pairs[:1, ::-1]])
    return world, Preferences(world, trajs, pairs)


def numpy_loglik(prefs, w, beta):
    """``log[exp(b R_j) / (exp(b R_i) + exp(b R_j))] = -log(1 + exp(-b (R_j - R_i)))``.

    Written with the difference first: ``b R_j - logaddexp(b R_i, b R_j)`` cancels to an
    absolute error of ``eps * |b R_j|``, far above ``1e-10`` relative where the
    probability is near 1.
    """
    R = prefs.feature_counts @ w
    i, j = prefs.worse, prefs.better
    return -np.logaddexp(0.0, -beta * (R[j] - R[i]))


def numpy_prob(prefs, w, beta):
    """``exp(b R_j) / (exp(b R_i) + exp(b R_j))`` per pair, as written."""
    R = prefs.feature_counts @ w
    i, j = prefs.worse, prefs.better
    return np.exp(beta * R[j]) / (np.exp(beta * R[i]) + np.exp(beta * R[j]))


def hand_model(prefs, beta, prior_scale):
    """The same model by hand: a native Bernoulli on the feature-count differences."""
    diff = prefs.phi_better - prefs.phi_worse
    with pm.Model() as m:
        w = pm.Normal("w", 0.0, np.float64(prior_scale), shape=diff.shape[1])
        pm.Bernoulli("y", logit_p=beta * (diff @ w), observed=np.ones(diff.shape[0], int))
    return m


def test_model_structure_and_spec():
    world, prefs = small()
    model = preference_model(world, prefs, beta=2.0, prior_scale=1.5)
    assert model.coords["feature"] == ("f0", "f1", "f2")
    assert len(model.coords["pair"]) == prefs.n_pairs
    assert [v.name for v in model.free_RVs] == ["w"]
    assert [v.name for v in model.observed_RVs] == ["preferences"]
    assert model.named_vars_to_dims["w"] == ("feature",)
    assert model.named_vars_to_dims["preferences"] == ("pair",)
    assert model.named_vars_to_dims["phi_better"] == ("pair", "feature")
    assert isinstance(model["preferences"].owner.op, type(pm.Bernoulli.dist(0.5).owner.op))
    np.testing.assert_array_equal(model["phi_worse"].get_value(), prefs.phi_worse)
    np.testing.assert_array_equal(model["phi_better"].get_value(), prefs.phi_better)
    spec = model_spec(model, likelihood="preference")
    assert spec.world is world and spec.beta == 2.0
    assert spec.prior == "normal" and spec.prior_scale == 1.5
    np.testing.assert_array_equal(spec.data["phi_worse"], prefs.phi_worse)
    np.testing.assert_array_equal(spec.data["phi_better"], prefs.phi_better)
    free = preference_model(world, prefs, beta=pm.Gamma.dist(2.0, 1.0), prior="laplace")
    assert model_spec(free).beta is None and model_spec(free).prior == "laplace"
    assert {v.name for v in free.free_RVs} == {"w", "beta"}


@pytest.mark.parametrize("beta", [0.5, 3.0])
def test_logp_equals_native_bernoulli_and_softmax_form(beta):
    world, prefs = small()
    model = preference_model(world, prefs, beta=beta, prior_scale=1.5)
    hand = hand_model(prefs, beta, 1.5)
    lp, hand_lp = model.compile_logp(), hand.compile_logp()
    per_pair_logp = model.logp(vars=model.observed_RVs, sum=False)[0]
    ll = model.compile_fn(per_pair_logp, inputs=[model.rvs_to_values[model["w"]]])
    g, hand_g = model.compile_dlogp(), hand.compile_dlogp()
    for w in np.random.default_rng(23).normal(size=(4, 3)):
        np.testing.assert_allclose(lp({"w": w}), hand_lp({"w": w}), rtol=1e-10)
        np.testing.assert_allclose(g({"w": w}), hand_g({"w": w}), rtol=1e-10)
        per_pair = ll({"w": w})
        np.testing.assert_allclose(per_pair, numpy_loglik(prefs, w, beta), rtol=1e-10)
        # the probabilities as written (their log loses digits near probability 1)
        np.testing.assert_allclose(np.exp(per_pair), numpy_prob(prefs, w, beta), rtol=1e-10)
        prior = stats.norm(0, 1.5).logpdf(w).sum()
        np.testing.assert_allclose(
            lp({"w": w}), prior + numpy_loglik(prefs, w, beta).sum(), rtol=1e-10
        )


def test_logp_stays_finite_for_a_badly_wrong_reward():
    world, prefs = small()
    model = preference_model(world, prefs, beta=50.0)
    w = -20.0 * np.array([0.7, -0.5, 0.2])  # every preference extremely unlikely
    lp = model.compile_logp()({"w": w})
    g = model.compile_dlogp()({"w": w})
    assert np.isfinite(lp) and np.isfinite(g).all()
    expect = numpy_loglik(prefs, w, 50.0).sum() + stats.norm(0, 1).logpdf(w).sum()
    np.testing.assert_allclose(lp, expect, rtol=1e-10)


def test_unit_gauge_logp_and_beta_prior():
    world, prefs = small()
    model = preference_model(
        world,
        prefs,
        # float64 parameters: PyTensor makes float32 constants of Python floats exact in
        # float32, and the normalising constant log(0.5) would lose digits
        beta=pm.Gamma.dist(alpha=np.float64(2.0), beta=np.float64(0.5)),
        normalize="unit",
        prior_scale=2.0,
    )
    assert {v.name for v in model.free_RVs} == {"w_raw", "beta"}
    assert model.named_vars_to_dims["w"] == ("feature",)
    assert model_spec(model).beta is None
    lp = model.compile_logp()
    w_of = model.compile_fn(model["w"], inputs=[model["w_raw"]])
    rng = np.random.default_rng(24)
    for _ in range(3):
        w_raw, b = rng.normal(size=3), rng.gamma(2.0, 2.0)
        point = {"w_raw": w_raw, "beta_log__": np.log(b)}
        w = w_raw / np.linalg.norm(w_raw)
        np.testing.assert_allclose(w_of({"w_raw": w_raw}), w, rtol=1e-14)
        expect = (
            numpy_loglik(prefs, w, b).sum()
            + stats.norm(0, 2.0).logpdf(w_raw).sum()
            + stats.gamma(2.0, scale=2.0).logpdf(b)
            + np.log(b)  # log transform Jacobian
        )
        np.testing.assert_allclose(lp(point), expect, rtol=1e-10)


def test_prior_predictive_preferences():
    world, prefs = small()
    model = preference_model(world, prefs, beta=1.0)
    prior = pm.sample_prior_predictive(draws=1000, model=model, random_seed=25)
    y = prior["prior_predictive"]["preferences"]
    assert y.dims == ("chain", "draw", "pair") and y.shape == (1, 1000, prefs.n_pairs)
    assert set(np.unique(y.values)) <= {0, 1}
    # w ~ N(0, I) is symmetric, so a priori each preference is a fair coin
    assert np.all(np.abs(y.values.mean(axis=(0, 1)) - 0.5) < 0.06)
    # and each draw agrees with its own w: y = 1 more often when the logit is positive
    w = prior["prior"]["w"].values[0]
    logit = w @ (prefs.phi_better - prefs.phi_worse).T
    assert y.values[0][logit > 2].mean() > 0.85 and y.values[0][logit < -2].mean() < 0.15


# --- a short NUTS fit on the 8x8 grid -----------------------------------------------------
@pytest.fixture(scope="module")
def fitted():
    """20 ranked rollouts of mixed quality on the 8x8, 4-feature grid; nutpie fit."""
    world = pm_birl.GridWorld(size=8, n_features=4, slip=0.1, discount=0.95, seed=3)
    w_true = np.random.default_rng(3).normal(size=4)
    betas = [None, 5.0, 1.0, 0.2]
    trajs = rollouts(world, w_true, n_trajectories=20, horizon=30, beta=betas, rng=3)
    prefs = rank_by_return(trajs, w_true, world)
    model = preference_model(world, prefs, beta=1.0)
    compiled = nutpie.compile_pymc_model(model)
    idata = nutpie.sample(compiled, draws=300, tune=300, chains=2, seed=26, progress_bar=False)
    return world, w_true, prefs, model, idata


def test_nuts_fit_recovers_the_reward(fitted):
    world, w_true, prefs, model, idata = fitted
    post = idata["posterior"]["w"]
    assert post.dims == ("chain", "draw", "feature") and post.shape == (2, 300, 4)
    assert int(idata["sample_stats"]["diverging"].sum()) == 0
    w_mean = post.mean(("chain", "draw")).values
    assert centred_cosine(w_true, w_mean) > 0.95
    assert normalized_evd(world, w_true, w_mean) < 0.05


def test_log_likelihood_group_has_the_pair_dim(fitted):
    world, w_true, prefs, model, idata = fitted
    full = idata.copy()
    pm.compute_log_likelihood(full, model=model, progressbar=False)
    ll = full["log_likelihood"]["preferences"]
    assert ll.dims == ("chain", "draw", "pair") and ll.shape == (2, 300, prefs.n_pairs)
    for c, d in ((0, 5), (1, 250)):
        w = idata["posterior"]["w"].values[c, d]
        np.testing.assert_allclose(ll.values[c, d], numpy_loglik(prefs, w, 1.0), rtol=1e-10)


def test_posterior_predictive_reproduces_the_preferences(fitted):
    world, w_true, prefs, model, idata = fitted
    post = pm.sample_posterior_predictive(idata, model=model, random_seed=27, progressbar=False)
    y = post["posterior_predictive"]["preferences"]
    assert y.dims == ("chain", "draw", "pair") and y.shape == (2, 300, prefs.n_pairs)
    assert y.values.mean() > 0.85


def test_unit_gauge_fit_keeps_w_on_the_sphere(sample_kw):
    world = pm_birl.GridWorld(size=6, n_features=3, slip=0.1, seed=4)
    w_true = np.array([1.0, -0.6, 0.1])
    trajs = rollouts(world, w_true, n_trajectories=12, horizon=20, beta=[None, 1.0], rng=4)
    model = preference_model(world, rank_by_return(trajs, w_true, world), normalize="unit")
    idata = pm.sample(
        draws=200, tune=300, chains=2, cores=1, random_seed=28, model=model, **sample_kw
    )
    w = idata["posterior"]["w"].values
    np.testing.assert_allclose(np.linalg.norm(w, axis=-1), 1.0, rtol=1e-12)
    assert centred_cosine(w_true, w.mean(axis=(0, 1))) > 0.9


# --- bad input ----------------------------------------------------------------------------
def _bad_cases():
    world, prefs = small()
    other = random_mdp(10, 3, 3, n_terminal=1, drop_actions=True, discount=0.9, rng=99)
    bigger = pm_birl.GridWorld(size=4, n_features=3)
    P, D = ParameterError, DemonstrationError
    return [
        ("not-preferences", world, prefs.pairs, {}, D, "must be pm_birl.Preferences"),
        ("other-world", other, prefs, {}, D, "preferences"),
        ("other-shape", bigger, prefs, {}, D, r"\(S, A, K\)"),
        ("normalize", world, prefs, dict(normalize="l1"), P, "`normalize` must be one of"),
        ("normalize-true", world, prefs, dict(normalize=True), P, "`normalize`"),
        ("beta-zero", world, prefs, dict(beta=0.0), P, "beta"),
        ("beta-nan", world, prefs, dict(beta=np.nan), P, "beta"),
        ("beta-vector", world, prefs, dict(beta=pm.Gamma.dist(2, 1, shape=2)), P, "beta"),
        ("prior-unknown", world, prefs, dict(prior="cauchy"), P, "normal.*laplace.*uniform"),
        ("prior-shape", world, prefs, dict(prior=pm.Normal.dist(shape=5)), P, "shape"),
        ("prior-scale", world, prefs, dict(prior_scale=-1.0), P, "prior_scale"),
    ]


@pytest.mark.parametrize("case", _bad_cases(), ids=lambda c: c[0])
def test_bad_input_raises_a_named_error_before_compiling(case, no_compilation):
    _, world, prefs, kwargs, error, match = case
    assert issubclass(error, PMBirlError)
    with pytest.raises(error, match=match):
        preference_model(world, prefs, **kwargs)


# --- recovery over 10 seeds (slow) --------------------------------------------------------
@pytest.mark.slow
def test_recovery_over_ten_seeds_on_the_8x8_grid(capsys):
    """20 ranked rollouts (horizon 30, beta None/5/1/0.2) reach nEVD <= 0.1 on every seed."""
    rows = []
    for seed in range(10):
        world = pm_birl.GridWorld(size=8, n_features=4, slip=0.1, discount=0.95, seed=seed)
        w_true = np.random.default_rng(seed).normal(size=4)
        betas = [None, 5.0, 1.0, 0.2]
        trajs = rollouts(world, w_true, n_trajectories=20, horizon=30, beta=betas, rng=seed)
        model = preference_model(world, rank_by_return(trajs, w_true, world), beta=1.0)
        idata = nutpie.sample(
            nutpie.compile_pymc_model(model),
            draws=500, tune=500, chains=2, seed=seed, progress_bar=False,
        )  # fmt: skip
        w_mean = idata["posterior"]["w"].mean(("chain", "draw")).values
        rows.append(
            (
                centred_cosine(w_true, w_mean),
                normalized_evd(world, w_true, w_mean),
                int(idata["sample_stats"]["diverging"].sum()),
            )
        )
    cos, nevd, div = (np.array(c) for c in zip(*rows, strict=True))
    with capsys.disabled():
        print(
            f"\nB-REX 8x8: median cosine {np.median(cos):.4f} (min {cos.min():.4f}), median "
            f"nEVD {np.median(nevd):.2e} (max {nevd.max():.2e}), divergences {div.sum()}"
        )
    assert np.median(cos) >= 0.95 and cos.min() >= 0.9
    assert nevd.max() <= 0.1
    assert div.sum() == 0


def test_map_starts_off_the_origin_in_the_unit_gauge():
    from pm_birl.data.preferences import rank_by_return, rollouts
    from pm_birl.likelihoods.preferences import preference_model

    world = pm_birl.GridWorld(size=4, n_features=2, seed=0)
    w = np.array([1.0, -1.0])
    trajs = rollouts(world, w, n_trajectories=6, horizon=8, beta=[None, 0.5], rng=0)
    model = preference_model(world, rank_by_return(trajs, w, world), normalize="unit")
    assert np.all(model.initial_point()["w_raw"] == 0.0)  # where w is undefined
    result = pm_birl.fit(model, method="map", random_seed=1)  # so it starts jittered
    w_map = result.idata["posterior"]["w"].values[0, 0]
    np.testing.assert_allclose(w_map, [2**-0.5, -(2**-0.5)], atol=1e-3)


@pytest.mark.parametrize(
    ("worse", "better"),
    [(np.nan, 0.0), (0.0, np.inf), (-1e308, 1e308)],
)
def test_counts_set_raw_are_checked_in_the_graph(worse, better):
    """A bad count put in past ``pm.set_data`` (``set_value``; nutpie's ``with_data`` unmasks
    NaN) raises in the logp instead of returning NaN. +-1e308 are finite, but their
    difference overflows."""
    world, prefs = small()
    model = preference_model(world, prefs)
    f = model.compile_logp()
    point = model.initial_point()
    for name, value in (("phi_worse", worse), ("phi_better", better)):
        bad = model[name].get_value().copy()
        bad[1, 2] = value
        model[name].set_value(bad)
    with pytest.raises(DemonstrationError, match="phi_worse, phi_better: every feature count"):
        f(point)
