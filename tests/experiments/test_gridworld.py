"""GridworldExperiment validation and one tiny run_experiment fit, with its figures and PNG."""

import dataclasses
import json
import math

import numpy as np
import pytest
import xarray as xr

from pm_birl.diagnostics import Diagnosis
from pm_birl.errors import ParameterError, PMBirlError
from pm_birl.experiments import GridworldExperiment, run_experiment

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
TINY = {"size": 4, "n_features": 2, "draws": 100, "tune": 100, "chains": 2, "cores": 1}
FIGURES = (
    "rhat_max",
    "ess_bulk_min",
    "ess_tail_min",
    "divergences",
    "nevd",
    "evd",
    "policy_accuracy",
    "cosine",
    "seconds",
    "sample_seconds",
    "ok",
    "w_true",
    "w_mean",
)


@pytest.fixture(scope="module")
def result():
    return run_experiment(GridworldExperiment(**TINY))


# --- the configuration ------------------------------------------------------------------
def test_defaults_are_the_standard_experiment():
    exp = GridworldExperiment()
    assert (exp.size, exp.n_features, exp.slip, exp.discount) == (8, 4, 0.1, 0.95)
    assert (exp.coverage, exp.n_trajectories, exp.horizon, exp.expert_beta) == (
        0.5,
        None,
        None,
        None,
    )
    assert (exp.beta, exp.prior, exp.prior_scale, exp.w_true) == (5.0, "normal", 1.0, None)
    assert (exp.draws, exp.tune, exp.chains, exp.cores, exp.nuts_sampler, exp.seed) == (
        1000,
        1000,
        4,
        None,
        None,
        0,
    )


def test_frozen_and_normalised():
    exp = GridworldExperiment(slip=0, beta=2, w_true=np.array([1.0, 2, 3, 4]))
    assert exp.w_true == (1.0, 2.0, 3.0, 4.0)
    assert isinstance(exp.slip, float) and isinstance(exp.beta, float)
    assert hash(exp) == hash(GridworldExperiment(slip=0.0, beta=2.0, w_true=[1, 2, 3, 4]))
    with pytest.raises(dataclasses.FrozenInstanceError):
        exp.size = 5
    json.dumps(exp.to_dict())


def test_trajectory_design():
    exp = GridworldExperiment(coverage=None, n_trajectories=3, horizon=10, expert_beta=2.0)
    assert (exp.n_trajectories, exp.horizon, exp.expert_beta) == (3, 10, 2.0)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"size": 1}, "size"),
        ({"size": 8.0}, "size"),
        ({"size": True}, "size"),
        ({"n_features": 0}, "n_features"),
        ({"slip": 1.0}, "slip"),
        ({"slip": "0.1"}, "slip"),
        ({"discount": -0.1}, "discount"),
        ({"coverage": 0.0}, "coverage"),
        ({"coverage": 1.5}, "coverage"),
        ({"expert_beta": 0.0}, "expert_beta"),
        ({"beta": float("nan")}, "beta"),
        ({"beta": -1}, "beta"),
        ({"prior": "cauchy"}, "prior"),
        ({"prior_scale": 0}, "prior_scale"),
        ({"w_true": [1.0, float("inf"), 0.0, 0.0]}, "w_true"),
        ({"w_true": "1234"}, "w_true"),
        ({"w_true": [1.0, 2.0]}, "w_true"),
        ({"draws": 0}, "draws"),
        ({"tune": -1}, "tune"),
        ({"chains": 2.5}, "chains"),
        ({"cores": 0}, "cores"),
        ({"nuts_sampler": "stan"}, "nuts_sampler"),
        ({"seed": -1}, "seed"),
        ({"seed": None}, "seed"),
        ({"n_trajectories": 3}, "horizon"),
        ({"coverage": None, "n_trajectories": 3}, "horizon"),
        ({"n_trajectories": 3, "horizon": 5}, "coverage"),
        ({"horizon": 5}, "horizon"),
        ({"coverage": None}, "coverage"),
        # issue 9: sizes whose world cannot fit in memory, scales that overflow beta * Q*
        ({"size": 1_000_000_000}, "size"),
        ({"n_features": 10**9}, "size"),
        ({"prior_scale": 1e308}, "prior_scale"),
        ({"beta": 1e306}, "beta"),
        ({"expert_beta": 1e306}, "expert_beta"),
    ],
)
def test_bad_settings_raise_a_named_error(kwargs, name):
    with pytest.raises(ParameterError, match=f"`{name}`"):
        GridworldExperiment(**kwargs)


def test_run_experiment_needs_an_experiment():
    with pytest.raises(ParameterError, match="GridworldExperiment"):
        run_experiment({"size": 4})
    assert issubclass(ParameterError, PMBirlError)


# --- one fit ----------------------------------------------------------------------------
def test_datatree_groups(result):
    idata = result.idata
    assert isinstance(idata, xr.DataTree)
    for group in ("posterior", "sample_stats", "log_likelihood"):
        assert group in idata.children
    w = idata["posterior"]["w"]
    assert w.dims == ("chain", "draw", "feature")
    assert w.shape == (2, 100, 2)
    ll = idata["log_likelihood"]["actions"]
    assert ll.dims == ("chain", "draw", "demo")
    assert ll.sizes["demo"] == len(result.demos)
    assert np.isfinite(ll.values).all()


def test_without_the_log_likelihood_the_fit_is_the_same(result):
    # pm-birl demo runs this way: the same draws, diagnosis and metrics, one group fewer
    lean = run_experiment(GridworldExperiment(**TINY), log_likelihood=False)
    assert "log_likelihood" not in lean.idata.children
    assert {"posterior", "sample_stats"} <= set(lean.idata.children)
    xr.testing.assert_identical(lean.idata["posterior"]["w"], result.idata["posterior"]["w"])
    assert lean.metrics == result.metrics
    assert lean.diagnosis.rhat_max == result.diagnosis.rhat_max
    assert lean.summary().equals(result.summary())


def test_world_demos_and_truth(result):
    exp = result.experiment
    assert (result.world.size, result.world.n_features, result.world.slip) == (4, 2, 0.1)
    assert len(result.demos) == round(0.5 * 16)
    assert result.w_true.shape == (2,)
    # w_true is drawn from the first stream spawned from the seed, never the global state
    stream = np.random.SeedSequence(exp.seed).spawn(2)[0]
    expected = np.random.default_rng(stream).standard_normal(2)
    np.testing.assert_array_equal(result.w_true, expected)


def test_diagnosis_and_metrics(result):
    assert isinstance(result.diagnosis, Diagnosis)
    assert result.diagnosis.var_names == ("w",)
    assert (result.diagnosis.n_chains, result.diagnosis.n_draws) == (2, 100)
    assert set(result.metrics) == {"nevd", "evd", "policy_accuracy", "cosine"}
    for key, value in result.metrics.items():
        assert math.isfinite(value), key
    # the tiny fit recovers the reward (measured: nEVD 0, policy accuracy 1, cosine 1); a
    # random policy scores nEVD 1 and accuracy about 1/4 (four actions)
    assert result.metrics["nevd"] < 0.05
    assert result.metrics["policy_accuracy"] > 0.9
    # with two features the centred cosine is +1 or -1: the fit orders them as the truth
    assert result.metrics["cosine"] == pytest.approx(1.0)


def test_timings(result):
    assert result.seconds > 0
    assert result.sample_seconds > 0  # a consistency check of the record, not a speed target
    assert result.seconds >= result.sample_seconds


def test_to_dict_is_json_ready(result):
    d = result.to_dict()
    for key in FIGURES:
        assert key in d, key
    back = json.loads(json.dumps(d, allow_nan=False))
    for key in ("rhat_max", "ess_bulk_min", "ess_tail_min", "nevd", "evd", "cosine", "seconds"):
        assert isinstance(back[key], float) and math.isfinite(back[key]), key
    assert isinstance(back["divergences"], int)
    assert isinstance(back["ok"], bool)
    assert back["w_true"] == pytest.approx(result.w_true.tolist())
    assert back["w_mean"] == pytest.approx(result.w_mean.tolist())
    assert back["experiment"]["size"] == 4


def test_summary(result):
    table = result.summary()
    assert list(table.index) == ["w[f0]", "w[f1]"]
    for column in ("mean", "sd", "ess_bulk", "ess_tail", "r_hat"):
        assert column in table.columns


def test_plot_writes_a_png(result, tmp_path):
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    path = result.plot(tmp_path / "reward.png")
    assert path == tmp_path / "reward.png"
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    assert plt.get_fignums() == before  # the figure is closed


def test_plot_into_a_missing_directory(result, tmp_path):
    with pytest.raises(ParameterError, match="does not exist"):
        result.plot(tmp_path / "missing" / "reward.png")


def test_repr(result):
    text = repr(result)
    assert text.startswith("ExperimentResult(GridworldExperiment(size=4")
    assert "nevd=" in text and "seconds=" in text


def test_mass_matrix_defaults_to_low_rank_with_nutpie_and_is_refused_elsewhere():
    assert GridworldExperiment().sample_kwargs == {"nuts": {"adaptation": "low_rank"}}
    assert GridworldExperiment(mass_matrix="diag").sample_kwargs == {
        "nuts": {"adaptation": "diag"}
    }
    assert GridworldExperiment(nuts_sampler="pymc").sample_kwargs == {}
    with pytest.raises(ParameterError, match="mass_matrix"):
        GridworldExperiment(nuts_sampler="pymc", mass_matrix="low_rank")
    with pytest.raises(ParameterError, match="mass_matrix"):
        GridworldExperiment(mass_matrix="dense")


# --- every likelihood and method on one tiny world --------------------------------------
_TINY_TRAJ = dict(size=4, n_features=2, slip=0.0, coverage=None, n_trajectories=8, horizon=6)


@pytest.mark.parametrize(
    "settings",
    [
        dict(size=4, n_features=2, coverage=1.0, method="map"),
        dict(size=4, n_features=2, coverage=1.0, method="avril", fit_options={"n_steps": 300}),
        dict(**_TINY_TRAJ, likelihood="preference", method="map"),
        dict(**_TINY_TRAJ, likelihood="trajectory", iterations=2),
    ],
    ids=["boltzmann-map", "boltzmann-avril", "preference-map", "trajectory-map"],
)
def test_every_likelihood_and_method_is_scored_alike(settings, tmp_path):
    exp = GridworldExperiment(seed=1, **settings)
    result = run_experiment(exp)
    assert result.diagnosis is None  # a point or a fitted approximation: no chains
    out = result.to_dict()
    assert out["method"] == exp.fit_method and out["likelihood"] == exp.likelihood
    assert out["rhat_max"] is None and out["ok"] is None
    # every method recovers the tiny world's reward (measured: nEVD 0 and cosine 1 in all
    # four); with two features the centred cosine is +1 or -1
    assert out["nevd"] < 0.05 and out["cosine"] == pytest.approx(1.0)
    assert len(out["w_mean"]) == 2
    json.dumps(out)
    assert result.summary().shape[0] == 2
    png = result.plot(tmp_path / "fit.png")  # a point or draws: the heatmaps take both
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_policy_walk_experiment_has_a_diagnosis():
    exp = GridworldExperiment(
        size=4,
        n_features=2,
        coverage=1.0,
        prior="uniform",
        prior_scale=2.0,
        method="policy_walk",
        fit_options={"delta": 0.1, "n_steps": 5},
        draws=100,
        tune=20,
        chains=2,
        cores=1,
        seed=2,
    )
    result = run_experiment(exp)
    assert result.diagnosis is not None
    assert result.idata["posterior"].sizes["draw"] == 100
    assert "accept_rate" in result.idata["sample_stats"]


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"likelihood": "maxent"}, "likelihood"),
        ({"likelihood": "preference"}, "likelihood"),
        ({"method": "gibbs"}, "method"),
        ({**_TINY_TRAJ, "likelihood": "preference", "method": "avril"}, "method"),
        ({**_TINY_TRAJ, "likelihood": "trajectory", "method": "avril"}, "method"),
        ({"normalize": "unit"}, "normalize"),
        ({"normalize": "l1"}, "normalize"),
        ({"rollout_betas": []}, "rollout_betas"),
        ({"rollout_betas": [1.0, 0.0]}, "rollout_betas"),
        ({"n_pairs": 0}, "n_pairs"),
        ({"iterations": 0}, "iterations"),
        ({"fit_options": {"delta": [1, 2]}}, "fit_options"),
        ({"fit_options": "delta=1"}, "fit_options"),
    ],
)
def test_bad_method_settings_raise_a_named_error(kwargs, name):
    with pytest.raises(ParameterError, match=f"`{name}`"):
        GridworldExperiment(**kwargs)


def test_fit_kwargs_follow_the_method():
    nuts = GridworldExperiment(draws=10, tune=5, chains=1).fit_kwargs
    assert nuts["draws"] == 10 and nuts["compute_convergence_checks"] is False
    assert nuts["nuts"] == {"adaptation": "low_rank"}
    avril = GridworldExperiment(method="avril", fit_options={"lam": 0.5}).fit_kwargs
    assert avril == {"lam": 0.5}
    assert GridworldExperiment(fit_options={"b": 1, "a": 2}).fit_options == (("a", 2), ("b", 1))
