"""pm_birl.fit: dispatch, the FitResult form of every method, the MAP flag, bad input."""

import importlib

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pymc as pm  # noqa: E402
import pytest  # noqa: E402

import pm_birl  # noqa: E402
from pm_birl.diagnostics import Diagnosis  # noqa: E402
from pm_birl.errors import ParameterError  # noqa: E402
from pm_birl.fitting.avril import avril  # noqa: E402
from pm_birl.fitting.fit import METHODS, FitResult, fit  # noqa: E402
from pm_birl.metrics import posterior_metrics  # noqa: E402
from pm_birl.plotting import plot_reward_posterior  # noqa: E402

W_TRUE = np.array([1.0, -1.0])


@pytest.fixture(scope="module")
def world():
    return pm_birl.GridWorld(size=4, n_features=2, slip=0.1, seed=0)


@pytest.fixture(scope="module")
def model(world):
    demos = pm_birl.demonstrate(world, W_TRUE, rng=0)
    return pm_birl.boltzmann_model(world, demos, beta=5.0)


def _check_form(res: FitResult, method: str, shape: tuple[int, int], world) -> None:
    assert isinstance(res, FitResult) and res.method == method and res.seconds > 0
    post = res.idata["posterior"]
    assert post["w"].dims == ("chain", "draw", "feature")
    assert post["w"].shape == (*shape, 2)
    assert list(post["feature"].values) == ["f0", "f1"]
    assert post.attrs["method"] == method and res.idata.attrs["method"] == method
    assert "log_likelihood" in res.idata.children
    assert res.idata["log_likelihood"]["actions"].shape == (*shape, 16)
    metrics = posterior_metrics(world, W_TRUE, res.idata)
    assert metrics["nevd"] <= 0.05, metrics
    fig = plot_reward_posterior(world, res.idata, w_true=W_TRUE)
    assert len(fig.axes) >= 3
    plt.close(fig)


def test_map_is_one_flagged_draw_at_a_local_maximum(world, model):
    res = fit(model, method="map", random_seed=0)
    _check_form(res, "map", (1, 1), world)
    assert res.point_estimate and res.idata["posterior"].attrs["point_estimate"] is True
    assert res.diagnosis is None
    w_map = res.w_mean()
    logp = model.compile_logp()
    best = logp({"w": w_map})
    rng = np.random.default_rng(0)
    for _ in range(5):
        assert logp({"w": w_map + 0.05 * rng.normal(size=2)}) < best
    # the optimiser's path of w: from the start to the optimum, climbing
    path = res.idata["optimization"]["w"]
    assert path.dims == ("step", "feature") and path.shape[0] >= 2
    np.testing.assert_allclose(path.values[-1], w_map)
    assert logp({"w": path.values[0]}) < best


def test_advi_gives_independent_draws_and_a_loss_trace(world, model):
    res = fit(model, method="advi", random_seed=1, n=3000, n_draws=200)
    _check_form(res, "advi", (1, 200), world)
    assert not res.point_estimate and res.diagnosis is None
    loss = res.idata["optimization"]["loss"].values
    assert loss.shape == (3000,) and loss[-300:].mean() < loss[:300].mean()
    # the variational mean of w after every 3000 // 200 = 15 steps (and the last)
    path = res.idata["optimization"]["w"]
    assert path.dims == ("w_step", "feature")
    assert list(path["w_step"].values) == list(range(15, 3001, 15))
    assert np.linalg.norm(path.values[-1] - res.w_mean()) < 0.2  # the mean of 200 draws


def test_avril_through_fit_equals_the_direct_call(world, model):
    res = fit(model, method="avril", random_seed=2, n_steps=300, n_draws=50)
    _check_form(res, "avril", (1, 50), world)
    assert res.diagnosis is None
    demos = pm_birl.demonstrate(world, W_TRUE, rng=0)
    direct = avril(world, demos, beta=5.0, n_steps=300, n_draws=50, random_seed=2)
    np.testing.assert_array_equal(
        res.idata["posterior"]["w"].values, direct.idata["posterior"]["w"].values
    )


def test_avril_through_fit_reads_data_set_on_a_cloned_model(world, model):
    """The model's spec is derived from its pm.Data: a clone with new demonstrations fits them."""
    from pymc.model.fgraph import clone_model

    demos = pm_birl.demonstrate(world, -W_TRUE, n_trajectories=4, horizon=5, rng=7)
    clone = clone_model(model)
    with clone:
        pm.set_data(
            {
                "demo_state": demos.states,
                "demo_action": demos.actions,
                "demo_trajectory": demos.trajectory,
            },
            coords={"demo": np.arange(len(demos))},
        )
    res = fit(clone, method="avril", random_seed=3, n_steps=200, n_draws=20, log_likelihood=False)
    direct = avril(world, demos, beta=5.0, n_steps=200, n_draws=20, random_seed=3)
    np.testing.assert_array_equal(
        res.idata["posterior"]["w"].values, direct.idata["posterior"]["w"].values
    )
    original = pm_birl.demonstrate(world, W_TRUE, rng=0)  # the original model keeps its own
    np.testing.assert_array_equal(model["demo_state"].get_value(), original.states)


def test_nuts_is_diagnosed_and_draws_as_pm_sample(world, model, sample_kw):
    """fit(method="nuts") compiles through compile_nutpie (cached on disk) and samples with
    the seed pm.sample gives nutpie: the same draws as pm.sample for the same seed."""
    res = fit(model, random_seed=3, draws=200, tune=200, chains=2, cores=1)
    _check_form(res, "nuts", (2, 200), world)
    assert isinstance(res.diagnosis, Diagnosis) and res.diagnosis.var_names == ("w",)
    assert res.diagnosis.has_divergence_stat
    assert not res.point_estimate
    idata = pm.sample(
        200, tune=200, chains=2, cores=1, model=model, random_seed=3, nuts_sampler="nutpie",
        nuts={"adaptation": "low_rank", "target_accept": 0.97}, **sample_kw,
    )  # fmt: skip
    np.testing.assert_array_equal(
        res.idata["posterior"]["w"].values, idata["posterior"]["w"].values
    )
    assert sorted(res.idata.children) == sorted([*idata.children, "log_likelihood"])


def test_nuts_defaults_are_four_chains_and_the_low_rank_mass_matrix():
    from pm_birl.fitting.mcmc import NUTS_DEFAULTS

    assert NUTS_DEFAULTS["chains"] == 4 and NUTS_DEFAULTS["adaptation"] == "low_rank"
    assert NUTS_DEFAULTS["target_accept"] == 0.97


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 3])
def test_nuts_defaults_pass_their_diagnosis_on_a_6x6_grid_at_full_coverage(seed):
    """Issue 13: at nutpie's target_accept 0.8 this task diverged on 6 of 8 seeds (seed 3:
    9 divergent transitions); the default 0.97 passed on 32 of 32."""
    world = pm_birl.GridWorld(size=6, n_features=3, seed=seed)
    w_true = np.random.default_rng(seed).normal(size=3)
    demos = pm_birl.demonstrate(world, w_true, coverage=1.0, rng=seed)
    res = fit(pm_birl.boltzmann_model(world, demos), random_seed=seed)
    assert res.diagnosis.ok, res.diagnosis
    assert res.diagnosis.n_chains == 4 and res.diagnosis.n_draws == 1000


@pytest.mark.parametrize(
    ("name", "canonical"),
    [("NUTS", "nuts"), ("PolicyWalk", "policy_walk"), ("policy-walk", "policy_walk"),
     ("Policy_Walk", "policy_walk"), ("MAP", "map"), ("Advi", "advi"), ("AVRIL", "avril")],
)  # fmt: skip
def test_method_names_are_case_insensitive(model, monkeypatch, name, canonical):
    ran = []

    def body(model, random_seed, progressbar, kwargs):
        ran.append(canonical)
        raise RuntimeError("stop here")

    dispatch = importlib.import_module("pm_birl.fitting.fit")._DISPATCH
    monkeypatch.setitem(dispatch, canonical, body)
    with pytest.raises(RuntimeError, match="stop here"):
        fit(model, method=name)
    assert ran == [canonical]


def test_a_case_insensitive_map_fit_records_the_canonical_name(world, model):
    res = fit(model, method="MAP", random_seed=0)
    assert res.method == "map" and res.idata["posterior"].attrs["method"] == "map"


def test_diagnose_of_a_map_result_is_not_applicable(model):
    """The tri-state verdict: None, printed as 'not applicable' with the reason."""
    res = fit(model, method="map", random_seed=0)
    d = pm_birl.diagnose(res)
    assert d.ok is None and d.verdict == "not applicable" and d.method == "map"
    assert "FAILED" not in repr(d) and "not applicable" in repr(d)
    assert "point estimate" in d.reason


def test_policy_walk_defaults_four_chains_and_a_box_from_the_normal_prior(model, monkeypatch):
    """fit(model, method="policy_walk") on the default N(0, 1) model: no `rmax` needed (5
    prior scales), and pm.sample gets POLICY_WALK_DEFAULTS."""
    from pm_birl.fitting import mcmc

    seen = {}

    def sample(*, step, **kwargs):
        seen.update(kwargs, step=step)
        raise RuntimeError("stop before sampling")

    monkeypatch.setattr(mcmc.pm, "sample", sample)
    with pytest.raises(RuntimeError, match="stop before sampling"):
        fit(model, method="policy_walk")
    assert mcmc.POLICY_WALK_DEFAULTS == {"draws": 5000, "tune": 500, "chains": 4}
    for name, value in mcmc.POLICY_WALK_DEFAULTS.items():
        assert seen[name] == value
    assert seen["step"].rmax == 5.0 and seen["step"].prior == "normal"
    assert seen["step"].delta == 0.1
    with pytest.raises(RuntimeError, match="stop before sampling"):
        fit(model, method="policy_walk", chains=2, draws=10, rmax=2.0)
    assert seen["chains"] == 2 and seen["draws"] == 10 and seen["step"].rmax == 2.0


def test_policy_walk_warns_when_its_draws_lie_on_the_box(model, caplog):
    """A normal prior truncated to a small box: the walk says so, and names `rmax`."""
    with caplog.at_level("WARNING", logger="pm_birl.fitting.mcmc"):
        fit(
            model, method="policy_walk", random_seed=0, rmax=0.3, delta=0.1, n_steps=5,
            draws=30, tune=0, chains=1, cores=1,
        )  # fmt: skip
    warned = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert any("edge of the lattice box" in m and "larger `rmax`" in m for m in warned)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_init": 5}, r"unknown keyword\(s\) \['n_init'\]"),
        ({"nuts": "low_rank"}, "`nuts` must be a dict"),
        ({"initvals": [{"w": 0}]}, "`initvals` must be one dict"),
    ],
)
def test_nuts_refuses_unknown_keywords_before_compiling(model, no_compilation, kwargs, match):
    with pytest.raises(ParameterError, match=match):
        fit(model, **kwargs)


def test_policy_walk_dispatch_splits_step_and_sample_kwargs(world):
    demos = pm_birl.demonstrate(world, W_TRUE, rng=0)
    model = pm_birl.boltzmann_model(world, demos, beta=5.0, prior="uniform", prior_scale=2.0)
    res = fit(
        model, method="policy_walk", random_seed=4, delta=0.1, n_steps=5,
        draws=200, tune=50, chains=2, cores=1,
    )  # fmt: skip
    _check_form(res, "policy_walk", (2, 200), world)
    assert isinstance(res.diagnosis, Diagnosis)
    assert "accept" in res.idata["sample_stats"].data_vars
    w = res.idata["posterior"]["w"].values
    np.testing.assert_allclose(w / 0.1, np.round(w / 0.1), atol=1e-9)  # on the delta lattice


@pytest.mark.parametrize("normalize", [None, "unit"])
def test_find_map_works_on_the_preference_model(world, normalize):
    from pm_birl.data.preferences import Preferences
    from pm_birl.likelihoods.preferences import preference_model

    demos = pm_birl.demonstrate(world, W_TRUE, n_trajectories=8, horizon=6, beta=1.0, rng=5)
    returns = Preferences(world, demos, [[0, 1]]).returns(W_TRUE)
    pairs = [
        (i, j) if returns[i] < returns[j] else (j, i)
        for i in range(8)
        for j in range(i + 1, 8)
        if returns[i] != returns[j]
    ]
    model = preference_model(world, Preferences(world, demos, pairs), normalize=normalize)
    # the unit gauge's w = w_raw / ||w_raw|| is undefined at the default start w_raw = 0:
    # fit starts from a point jittered with the seed there
    res = fit(model, method="map", random_seed=0)
    post = res.idata["posterior"]
    assert post["w"].shape == (1, 1, 2) and res.point_estimate
    assert "log_likelihood" in res.idata.children
    w = res.w_mean()
    assert w[0] > w[1]  # the truth prefers f0 to f1


def test_find_map_works_on_the_trajectory_model(world, cold_cache):
    """MAP of the trajectory model, from a jittered start, with and without the cache.

    The default start ``w = 0`` is a total tie (every policy is optimal), where the Op's
    gradient is the successor features of whichever optimal policy the solver lands on:
    from an empty cache it is not an ascent direction here, and L-BFGS-B's first line
    search stops ("ABNORMAL"), while a cache warmed by earlier tests gave another policy
    and a good step. A start off the tie is independent of the cache's state.
    """
    from pm_birl.fitting.trajectory import sample_trajectories
    from pm_birl.likelihoods.trajectory import trajectory_model

    expert = pm_birl.demonstrate(world, W_TRUE, n_trajectories=4, horizon=6, rng=3)
    uniform = pm_birl.planning.uniform_policy(world)
    generated = sample_trajectories(world, uniform, n_trajectories=4, horizon=6, rng=4)
    maps = {}
    for cache in (True, False):
        model = trajectory_model(world, expert, generated, cache=cache)
        res = fit(model, method="map", random_seed=0, jitter=True)
        assert res.point_estimate and res.idata["posterior"]["w"].shape == (1, 1, 2)
        assert "log_likelihood" in res.idata.children
        assert bool(res.idata["optimizer_result"]["success"].values)
        maps[cache] = res.w_mean()
    assert maps[True][0] > maps[True][1]
    # the MAP does not depend on the cache (up to the optimiser's tolerance)
    np.testing.assert_allclose(maps[True], maps[False], atol=1e-4)


def test_unknown_method_lists_the_valid_ones(model):
    with pytest.raises(ParameterError, match=r"`method` must be one of \('nuts', 'policy_walk'"):
        fit(model, method="gibbs")
    with pytest.raises(ParameterError, match=r"any case.*got 'Policy Walker'"):
        fit(model, method="Policy Walker")
    with pytest.raises(ParameterError, match=r"`method` must be one of .*got 3"):
        fit(model, method=3)
    assert METHODS == ("nuts", "policy_walk", "map", "advi", "avril")


def test_bad_model_and_arguments_raise(world, model):
    with pytest.raises(ParameterError, match="`model` must be a pm.Model"):
        fit("model", method="map")
    with pm.Model() as other:
        pm.Normal("x")
    with pytest.raises(ParameterError, match="no variable 'w'"):
        fit(other, method="map")
    with pytest.raises(ParameterError, match="`progressbar` must be True or False"):
        fit(model, method="map", progressbar="yes")
    with pytest.raises(ParameterError, match="`n_draws` must be an int >= 1"):
        fit(model, method="advi", n_draws=0)
    with pytest.raises(ParameterError, match="`random_seed`"):
        fit(model, method="advi", random_seed=-1)


@pytest.mark.parametrize("method", ["nuts", "policy_walk"])
@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"draws": 0}, r"`draws` must be an int >= 1, got 0"),
        ({"draws": 10.0}, r"`draws` must be an int >= 1, got 10.0"),
        ({"draws": True}, r"`draws` must be an int >= 1, got True"),
        ({"tune": -1}, r"`tune` must be an int >= 0, got -1"),
        ({"chains": 0}, r"`chains` must be an int >= 1, got 0"),
        ({"cores": 0}, r"`cores` must be an int >= 1, got 0"),
    ],
)
def test_bad_sampler_counts_are_refused_before_dispatch(
    model, monkeypatch, method, kwargs, message
):
    # issue 9: fit(model, draws=0) compiled, sampled, then failed in numpy
    def never(*args):
        raise AssertionError("the method ran: the counts were not checked first")

    dispatch = importlib.import_module("pm_birl.fitting.fit")._DISPATCH  # the module, not `fit`
    monkeypatch.setitem(dispatch, method, never)
    with pytest.raises(ParameterError, match=message):
        fit(model, method=method, **kwargs)


def test_avril_refuses_models_it_cannot_read(world):
    demos = pm_birl.demonstrate(world, W_TRUE, rng=0)
    free_beta = pm_birl.boltzmann_model(world, demos, beta=pm.Gamma.dist(2.0, 0.5))
    with pytest.raises(ParameterError, match="needs a fixed rationality"):
        fit(free_beta, method="avril")
    laplace = pm_birl.boltzmann_model(world, demos, prior="laplace")
    with pytest.raises(ParameterError, match="model's prior is 'laplace'"):
        fit(laplace, method="avril")
    normal = pm_birl.boltzmann_model(world, demos)
    with pytest.raises(ParameterError, match="`beta` comes from the model"):
        fit(normal, method="avril", beta=2.0)
    with pytest.raises(ParameterError, match="`lam` must be"):
        fit(normal, method="avril", lam=-1.0)
