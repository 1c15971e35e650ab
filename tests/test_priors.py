"""Priors on the reward weights and the rationality beta."""

import numpy as np
import pymc as pm
import pytensor.tensor as pt
import pytest
from pytensor.tensor.random.basic import GammaRV, LaplaceRV, NormalRV, StudentTRV, UniformRV
from pytensor.tensor.variable import TensorConstant
from scipy import stats

from pm_birl import ParameterError
from pm_birl.priors import PRIORS, rationality, weight_prior

NAMES = ["speed", "risk", "energy"]
X = np.array([-1.7, 0.2, 2.9])
#: The compiled logp is not exact to 1e-10 (its log(4) is off by 4e-9 here).
RTOL = 1e-7


def logp(rv, value):
    return pm.logp(rv, pt.as_tensor(value)).eval()


@pytest.mark.parametrize(
    ("name", "op", "reference"),
    [
        ("normal", NormalRV, stats.norm(0, 2.0).logpdf),
        ("laplace", LaplaceRV, stats.laplace(0, 2.0).logpdf),
        ("uniform", UniformRV, stats.uniform(-2.0, 4.0).logpdf),
        ("Normal", NormalRV, stats.norm(0, 2.0).logpdf),  # case-insensitive
    ],
)
def test_named_priors_have_the_right_distribution_and_dims(name, op, reference):
    with pm.Model(coords={"feature": NAMES}) as model:
        w = weight_prior("w", name, scale=2.0, n_features=3)
    assert isinstance(w.owner.op, op)
    assert model.named_vars_to_dims["w"] == ("feature",)
    assert [v.name for v in model.free_RVs] == ["w"]
    assert tuple(pm.draw(w, random_seed=0).shape) == (3,)
    np.testing.assert_allclose(logp(w, X), reference(X), rtol=RTOL)


def test_the_uniform_prior_is_the_box_of_half_width_scale():
    with pm.Model(coords={"feature": NAMES}):
        w = weight_prior("w", "uniform", scale=1.5, n_features=3)
    lp = logp(w, np.array([-1.0, 0.0, 2.0]))
    np.testing.assert_allclose(lp[:2], -np.log(3.0))
    assert lp[2] == -np.inf
    draws = pm.draw(w, draws=200, random_seed=1)
    assert np.all(np.abs(draws) <= 1.5)


def test_custom_dims_name():
    with pm.Model(coords={"reward_feature": NAMES}) as model:
        weight_prior("theta", "laplace", scale=1.0, n_features=3, dims="reward_feature")
    assert model.named_vars_to_dims["theta"] == ("reward_feature",)


def test_an_unnamed_distribution_is_registered_under_the_name_and_dims():
    with pm.Model(coords={"feature": NAMES}) as model:
        w = weight_prior("w", pm.StudentT.dist(nu=3, sigma=2, shape=3), scale=1.0, n_features=3)
    assert isinstance(w.owner.op, StudentTRV)
    assert model.named_vars_to_dims["w"] == ("feature",)
    assert [v.name for v in model.free_RVs] == ["w"]
    np.testing.assert_allclose(logp(w, X), stats.t(3, 0, 2).logpdf(X), rtol=RTOL)


@pytest.mark.parametrize(
    "prior",
    [pm.Normal.dist(0, 1, shape=4), pm.Normal.dist(0, 1), pm.Normal.dist(0, 1, shape=(3, 1))],
    ids=["shape-4", "scalar", "2-D"],
)
def test_an_unnamed_distribution_of_the_wrong_shape_is_refused(prior):
    with pm.Model(coords={"feature": NAMES}) as model:
        with pytest.raises(
            ParameterError, match=r"`prior` must be a distribution of shape \(3,\)"
        ):
            weight_prior("w", prior, scale=1.0, n_features=3)
    assert model.free_RVs == []


@pytest.mark.parametrize("prior", ["cauchy", "", None, 3.0, pt.constant(1.0)])
def test_an_unknown_prior_is_refused_listing_the_valid_ones(prior):
    with pm.Model(coords={"feature": NAMES}):
        with pytest.raises(ParameterError, match="`prior` must be one of") as info:
            weight_prior("w", prior, scale=1.0, n_features=3)
    for valid in PRIORS:
        assert repr(valid) in str(info.value)
    assert PRIORS == ("normal", "laplace", "uniform")


@pytest.mark.parametrize("scale", [0.0, -1.0, np.nan, np.inf, "big", True])
@pytest.mark.parametrize("name", PRIORS)
def test_a_non_positive_prior_scale_is_refused(name, scale):
    with pm.Model(coords={"feature": NAMES}) as model:
        with pytest.raises(ParameterError, match="`prior_scale`"):
            weight_prior("w", name, scale=scale, n_features=3)
    assert model.free_RVs == []


def test_a_fixed_rationality_is_a_constant():
    with pm.Model() as model:
        beta = rationality(5.0)
    assert isinstance(beta, TensorConstant)
    assert beta.name == "beta" and beta.dtype == "float64"
    assert float(beta.data) == 5.0
    assert model.free_RVs == []
    assert float(rationality(2).data) == 2.0  # ints are fine; no model needed


def test_a_rationality_prior_registers_a_free_variable():
    with pm.Model() as model:
        beta = rationality(pm.Gamma.dist(2, 0.5))
    assert isinstance(beta.owner.op, GammaRV)
    assert [v.name for v in model.free_RVs] == ["beta"]
    np.testing.assert_allclose(logp(beta, 3.0), stats.gamma(2, scale=2.0).logpdf(3.0))
    with pm.Model() as model:
        rationality(pm.HalfNormal.dist(5), name="rho")
    assert [v.name for v in model.free_RVs] == ["rho"]


@pytest.mark.parametrize("beta", [0, -1, 0.0, np.nan, np.inf, "high", True])
def test_a_non_positive_rationality_is_refused(beta):
    with pytest.raises(ParameterError, match="`beta`"):
        rationality(beta)


@pytest.mark.parametrize(
    "dist",
    [
        pm.Normal.dist(),
        pm.StudentT.dist(3),
        pm.Uniform.dist(-1, 1),
        pm.Truncated.dist(pm.Normal.dist(), lower=-1),
        pm.Truncated.dist(pm.Normal.dist(), upper=4),
    ],
)
def test_a_rationality_prior_without_positive_support_is_refused(dist):
    # issue 9: beta=pm.Normal.dist() was accepted although beta must be positive
    with pm.Model() as model:
        with pytest.raises(
            ParameterError,
            match=r"a `beta` prior must be a distribution on the positive reals, got \w+ "
            r"\(support not positive\); use e.g. pm.Gamma.dist",
        ):
            rationality(dist)
    assert model.free_RVs == []


@pytest.mark.parametrize(
    "dist",
    [
        pm.HalfNormal.dist(5),
        pm.LogNormal.dist(),
        pm.Exponential.dist(1),
        pm.HalfCauchy.dist(1),
        pm.InverseGamma.dist(2, 1),
        pm.Weibull.dist(2, 1),
        pm.Uniform.dist(0.5, 10),
        pm.Truncated.dist(pm.Normal.dist(5, 2), lower=0),
    ],
)
def test_rationality_priors_on_the_positive_reals_are_accepted(dist):
    with pm.Model() as model:
        rationality(dist)
    assert [v.name for v in model.free_RVs] == ["beta"]


@pytest.mark.parametrize("name", PRIORS)
def test_a_prior_scale_too_large_for_a_finite_logp_is_refused(name):
    # issue 9: prior="uniform", prior_scale=1e308 gave a NaN logp everywhere
    with pm.Model(coords={"feature": NAMES}) as model:
        with pytest.raises(
            ParameterError,
            match=r"`prior_scale` = 1e\+308 is too large: magnitudes must be <= 1e\+50",
        ):
            weight_prior("w", name, scale=1e308, n_features=3)
    assert model.free_RVs == []


def test_a_fixed_rationality_too_large_is_refused():
    with pytest.raises(ParameterError, match=r"`beta` = 1e\+306 is too large"):
        rationality(1e306)


def test_a_non_scalar_rationality_prior_is_refused():
    with pm.Model() as model:
        with pytest.raises(ParameterError, match="scalar"):
            rationality(pm.Gamma.dist(2, 0.5, shape=2))
    assert model.free_RVs == []


def test_custom_prior_compiles_with_nutpie():
    # regression: registered with dims="feature" (a bare string), nutpie's
    # compile_pymc_model raised IndexError for any custom prior
    import nutpie

    with pm.Model(coords={"feature": ["a", "b", "c"]}) as model:
        prior = pm.Truncated.dist(pm.Normal.dist(0.0, 2.0), upper=0.0, shape=3)
        w = weight_prior("w", prior, scale=1.0, n_features=3)
        pm.Normal("y", w.sum(), 1.0, observed=np.array([-1.0]))
    assert model.named_vars_to_dims["w"] == ("feature",)
    compiled = nutpie.compile_pymc_model(model)
    idata = nutpie.sample(compiled, draws=20, tune=20, chains=1, seed=0, progress_bar=False)
    assert (idata.posterior["w"].values <= 0).all()
