"""pm_birl.compare: fits of different likelihoods scored on one held-out Boltzmann predictive."""

import importlib

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from scipy.special import logsumexp

import pm_birl
from pm_birl import planning
from pm_birl.data.demonstrations import Demonstrations
from pm_birl.errors import DemonstrationError, ParameterError
from pm_birl.metrics import compare, held_out_elpd, held_out_log_likelihood

# the module (``pm_birl.metrics.compare`` as an attribute is the function of the same name)
compare_module = importlib.import_module("pm_birl.metrics.compare")

BETA = 5.0
W_TRUE = np.array([1.0, -1.0, 0.5])


@pytest.fixture(scope="module")
def world():
    return pm_birl.GridWorld(size=4, n_features=3, seed=0)


@pytest.fixture(scope="module")
def test_demos(world):
    """Held-out trajectories of a Boltzmann expert of the true reward."""
    return pm_birl.demonstrate(world, W_TRUE, beta=BETA, n_trajectories=6, horizon=5, rng=11)


def posterior(draws, *, point=False, feature_names=("f0", "f1", "f2"), constant=None, dim=None):
    """A fit's DataTree: ``posterior.w`` of shape (chain, draw, K)."""
    draws = np.asarray(draws, dtype=float)
    dim = dim or "feature"
    post = xr.Dataset(
        {"w": (("chain", "draw", dim), draws)},
        coords={
            "chain": np.arange(draws.shape[0]),
            "draw": np.arange(draws.shape[1]),
            **({dim: list(feature_names)} if feature_names is not None else {}),
        },
        attrs={"point_estimate": point},
    )
    groups = {"posterior": post}
    if constant is not None:
        groups["constant_data"] = constant
    return xr.DataTree.from_dict(groups)


def around(w, n_chains=2, n_draws=50, scale=0.1, seed=0):
    rng = np.random.default_rng(seed)
    return np.asarray(w) + scale * rng.standard_normal((n_chains, n_draws, len(w)))


def reference_pair_log_probs(world, draws, beta, demos):
    """Brute force: one planner call per draw, one softmax per pair."""
    mdp = world.mdp
    out = np.empty((len(draws), len(demos)))
    for d, w in enumerate(draws):
        Q = planning.optimal_q(mdp, w)
        for i, (s, a) in enumerate(zip(demos.states, demos.actions, strict=True)):
            z = beta * Q[s][mdp.action_mask[s]]
            out[d, i] = beta * Q[s, a] - logsumexp(z)
    return out


# --- the held-out log-likelihood ----------------------------------------------------------
def test_held_out_log_likelihood_matches_brute_force_by_pair_and_by_trajectory(world, test_demos):
    draws = around(W_TRUE, n_chains=2, n_draws=15, scale=0.5)
    tree = posterior(draws)
    by_pair = held_out_log_likelihood(tree, world=world, held_out=test_demos, beta=BETA, by="pair")
    ll = by_pair["log_likelihood"]["held_out"]
    assert ll.dims == ("chain", "draw", "held_out_obs")
    assert ll.shape == (2, 15, len(test_demos))
    ref = reference_pair_log_probs(world, draws.reshape(-1, 3), BETA, test_demos)
    np.testing.assert_allclose(ll.values.reshape(30, -1), ref, rtol=1e-10, atol=1e-10)

    by_traj = held_out_log_likelihood(tree, world=world, held_out=test_demos, beta=BETA)
    lt = by_traj["log_likelihood"]["held_out"]
    ids = np.unique(test_demos.trajectory)
    np.testing.assert_array_equal(lt["held_out_obs"].values, ids)
    summed = np.stack([ref[:, test_demos.trajectory == t].sum(axis=1) for t in ids], axis=1)
    np.testing.assert_allclose(lt.values.reshape(30, -1), summed, rtol=1e-10, atol=1e-10)
    # the held-out pairs and the settings travel with it
    np.testing.assert_array_equal(by_traj["constant_data"]["held_out_state"], test_demos.states)
    assert by_traj.attrs["beta"] == BETA and by_traj.attrs["by"] == "trajectory"
    assert list(by_traj["posterior"].data_vars) == ["w"]


def test_blocks_of_draws_give_the_same_log_likelihood(world, test_demos, monkeypatch):
    draws = around(W_TRUE, n_chains=1, n_draws=9, scale=1.0, seed=3).reshape(-1, 3)
    whole = compare_module._pair_log_probs(
        world.mdp, draws, BETA, test_demos.states, test_demos.actions
    )
    monkeypatch.setattr(compare_module, "_BLOCK_ENTRIES", 1)  # one draw per block
    blocked = compare_module._pair_log_probs(
        world.mdp, draws, BETA, test_demos.states, test_demos.actions
    )
    np.testing.assert_array_equal(whole, blocked)


def test_held_out_elpd_is_the_log_mean_predictive(world, test_demos):
    draws = around(W_TRUE, n_chains=2, n_draws=20, scale=0.8, seed=5)
    tree = held_out_log_likelihood(posterior(draws), world=world, held_out=test_demos, beta=BETA)
    elpd = held_out_elpd(tree)
    ll = tree["log_likelihood"]["held_out"].values.reshape(40, -1)
    expected_i = np.log(np.exp(ll).mean(axis=0))
    np.testing.assert_allclose(elpd.elpd_i.values, expected_i, rtol=1e-12)
    assert elpd.elpd == pytest.approx(expected_i.sum(), rel=1e-12)
    assert elpd.se == pytest.approx(np.sqrt(expected_i.size * expected_i.var()), rel=1e-12)
    assert elpd.kind == "held_out" and np.isnan(elpd.p)
    assert elpd.n_samples == 40 and elpd.n_data_points == expected_i.size
    # Jensen: the predictive density beats the mean log-likelihood of the draws
    assert elpd.elpd > ll.mean(axis=0).sum()
    with pytest.raises(ParameterError, match="held_out_log_likelihood"):
        held_out_elpd(posterior(draws))


# --- the comparison -----------------------------------------------------------------------
def test_compare_ranks_the_true_reward_first_in_arviz_format(world, test_demos):
    results = {
        "near_truth": posterior(around(W_TRUE, seed=1)),
        "opposite": posterior(around(-W_TRUE, seed=2)),
        "point": posterior(W_TRUE[None, None, :] * 0.5, point=True),
    }
    table = compare(results, world=world, held_out=test_demos, beta=BETA, round_to="none")
    assert isinstance(table, pd.DataFrame)
    for col in ("rank", "elpd_diff", "dse", "p_worse", "p", "elpd", "se", "weight"):
        assert col in table.columns
    assert list(table.index)[-1] == "opposite"
    assert table.loc["opposite", "elpd_diff"] < 0
    assert table["weight"].sum() == pytest.approx(1.0)
    assert table.loc["point", "predictive"] == "plug-in"
    assert table.loc["near_truth", "predictive"] == "posterior"
    assert table.loc["near_truth", "n_draws"] == 100 and table.loc["point", "n_draws"] == 1
    assert table["p"].isna().all()
    assert table.attrs["elpd_kind"] == "held_out" and table.attrs["beta"] == BETA
    assert table.attrs["n_obs"] == np.unique(test_demos.trajectory).size
    # the elpd column is the held-out elpd of each fit, computed on its own
    for name, tree in results.items():
        scored = held_out_log_likelihood(tree, world=world, held_out=test_demos, beta=BETA)
        assert table.loc[name, "elpd"] == pytest.approx(held_out_elpd(scored).elpd, rel=1e-12)
    # a reference and another weighting go through to az.compare
    ref = compare(results, world=world, held_out=test_demos, beta=BETA, reference="opposite")
    assert "p_better" in ref.columns and ref.loc["opposite", "elpd_diff"] == 0
    by_pair = compare(results, world=world, held_out=test_demos, beta=BETA, by="pair",
                      method="pseudo-bma")  # fmt: skip
    assert by_pair.attrs["n_obs"] == len(test_demos)


def test_fixed_beta_scores_the_scale_of_w(world, test_demos):
    """Same direction, different scale: the scale closer to the demonstrator's wins."""
    results = {
        "scaled_right": posterior(W_TRUE[None, None, :], point=True),
        "scaled_down": posterior(0.05 * W_TRUE[None, None, :], point=True),
    }
    table = compare(results, world=world, held_out=test_demos, beta=BETA, round_to="none")
    assert table.index[0] == "scaled_right"


# --- fits of the package's own methods and likelihoods -----------------------------------
@pytest.fixture(scope="module")
def fits(world):
    train = pm_birl.demonstrate(world, W_TRUE, rng=0)
    model = pm_birl.boltzmann_model(world, train, beta=BETA)
    birl_map = pm_birl.fit(model, method="map", random_seed=0, progressbar=False)
    trajs = pm_birl.rollouts(world, W_TRUE, n_trajectories=8, horizon=6, beta=[None, 1.0], rng=0)
    prefs = pm_birl.rank_by_return(trajs, W_TRUE, world)
    brex = pm_birl.fit(
        pm_birl.preference_model(world, prefs, normalize="unit"),
        method="advi",
        random_seed=0,
        progressbar=False,
        n=2000,
        n_draws=200,
    )
    avril = pm_birl.avril(world, train, beta=BETA, n_steps=500, n_draws=200, random_seed=0)
    return {"train": train, "birl_map": birl_map, "brex": brex, "avril": avril}


def test_map_fit_scored_on_its_own_data_equals_its_log_likelihood_group(world, fits):
    res = fits["birl_map"]
    tree = held_out_log_likelihood(res, world=world, held_out=fits["train"], beta=BETA, by="pair")
    np.testing.assert_allclose(
        tree["log_likelihood"]["held_out"].values,
        res.idata["log_likelihood"]["actions"].values,
        rtol=1e-9,
        atol=1e-12,
    )
    assert tree.attrs["point_estimate"] and tree.attrs["method"] == "map"


def test_compare_across_likelihoods_and_a_loaded_result(world, test_demos, fits, tmp_path):
    loaded = pm_birl.load(fits["birl_map"].save(tmp_path / "birl_map.nc"))
    results = {"birl_map": loaded, "brex_advi": fits["brex"], "avril": fits["avril"]}
    table = compare(results, world=world, held_out=test_demos, beta=BETA)
    assert set(table.index) == set(results)
    assert table.loc["birl_map", "predictive"] == "plug-in"
    assert table.loc["brex_advi", "n_draws"] == 200 and table.loc["avril", "n_draws"] == 200
    assert np.isfinite(table["elpd"].astype(float)).all()
    # a loaded result scores exactly like the fresh one
    fresh = compare({**results, "birl_map": fits["birl_map"]}, world=world,
                    held_out=test_demos, beta=BETA, round_to="none")  # fmt: skip
    again = compare(results, world=world, held_out=test_demos, beta=BETA, round_to="none")
    assert fresh.loc["birl_map", "elpd"] == again.loc["birl_map", "elpd"]


# --- refusals -----------------------------------------------------------------------------
@pytest.fixture
def two(world):
    return {"a": posterior(around(W_TRUE, seed=1)), "b": posterior(around(-W_TRUE, seed=2))}


def test_refuses_bad_results(world, test_demos, two):
    kw = {"world": world, "held_out": test_demos, "beta": BETA}
    with pytest.raises(ParameterError, match="`results` must be a mapping"):
        compare([two["a"], two["b"]], **kw)
    with pytest.raises(ParameterError, match="at least two fits"):
        compare({"a": two["a"]}, **kw)
    with pytest.raises(ParameterError, match="non-empty strings"):
        compare({"a": two["a"], 3: two["b"]}, **kw)
    with pytest.raises(ParameterError, match=r"results\['b'\].*numpy.ndarray"):
        compare({"a": two["a"], "b": np.zeros((10, 3))}, **kw)
    with pytest.raises(ParameterError, match=r"results\['b'\].*single group"):
        compare({"a": two["a"], "b": two["b"]["posterior"].to_dataset()}, **kw)
    no_w = xr.DataTree.from_dict({"posterior": xr.Dataset({"v": ("x", [1.0])})})
    with pytest.raises(ParameterError, match="no posterior variable 'w'"):
        compare({"a": two["a"], "b": no_w}, **kw)


def test_refuses_results_of_other_worlds(world, test_demos, two):
    kw = {"world": world, "held_out": test_demos, "beta": BETA}
    two_features = posterior(around([1.0, -1.0]), feature_names=("f0", "f1"))
    with pytest.raises(ParameterError, match=r"results\['b'\]` has 2 features.*`world` has 3"):
        compare({"a": two["a"], "b": two_features}, **kw)
    renamed = posterior(around(W_TRUE), feature_names=("x", "y", "z"))
    with pytest.raises(ParameterError, match=r"different world: its features are \['x'"):
        compare({"a": two["a"], "b": renamed}, **kw)
    other = pm_birl.GridWorld(size=4, n_features=3, seed=1).mdp
    constant = xr.Dataset({"features": (("state", "action", "feature"), other.features)})
    with pytest.raises(ParameterError, match=r"different world: its constant_data\['features'\]"):
        compare({"a": two["a"], "b": posterior(around(W_TRUE), constant=constant)}, **kw)
    bigger = pm_birl.GridWorld(size=5, n_features=3, seed=0).mdp
    constant = xr.Dataset({"terminal": ("state", bigger.terminal)})
    with pytest.raises(ParameterError, match=r"constant_data\['terminal'\] \(shape \(25,\)\)"):
        compare({"a": two["a"], "b": posterior(around(W_TRUE), constant=constant)}, **kw)
    # the same world's arrays pass, and an unnamed feature dim is not checked by name
    same = xr.Dataset({"features": (("state", "action", "feature"), world.mdp.features)})
    unnamed = posterior(around(W_TRUE), feature_names=None, dim="w_dim_0")
    table = compare({"a": posterior(around(W_TRUE), constant=same), "b": unnamed}, **kw)
    assert set(table.index) == {"a", "b"}


def test_refuses_held_out_data_that_do_not_fit_the_world(world, two):
    with pytest.raises(DemonstrationError, match="`held_out` must be pm_birl.Demonstrations"):
        compare(two, world=world, held_out=[(0, 1)], beta=BETA)
    with pytest.raises(DemonstrationError, match="16"):
        compare(two, world=world, held_out=Demonstrations([3, 40], [0, 1]), beta=BETA)
    with pytest.raises(DemonstrationError):
        held_out_log_likelihood(
            two["a"], world=world, held_out=Demonstrations([1], [7]), beta=BETA
        )


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"beta": 0.0}, "`beta` must be a finite number > 0"),
        ({"beta": True}, "`beta` must be a positive number"),
        ({"by": "episode"}, "`by` must be one of"),
        ({"method": "bma"}, "`method` must be one of"),
        ({"reference": "c"}, "`reference` must be one of the names"),
        ({"round_to": -1}, "`round_to` must be"),
    ],
)
def test_refuses_bad_settings_before_scoring(world, test_demos, two, kwargs, match, monkeypatch):
    def boom(*args, **kw):
        raise AssertionError("scored before the settings were checked")

    monkeypatch.setattr(compare_module, "_pair_log_probs", boom)
    with pytest.raises(ParameterError, match=match):
        compare(two, world=world, held_out=test_demos, **{"beta": BETA, **kwargs})


def test_facade_exports_compare():
    assert pm_birl.compare is compare
    assert "compare" in pm_birl.__all__ and "compare" in pm_birl.metrics.__all__
