"""FitResult and :func:`as_datatree`, the one coercion of a fit result to its DataTree."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import pm_birl
from pm_birl.fitting.result import FitResult, as_datatree


def _tree() -> xr.DataTree:
    post = xr.Dataset(
        {"w": (("chain", "draw", "feature"), np.zeros((2, 3, 4)))},
        coords={"feature": ["a", "b", "c", "d"]},
    )
    return xr.DataTree.from_dict({"posterior": post})


def test_as_datatree_accepts_a_datatree_a_fit_result_and_an_idata_holder():
    tree = _tree()
    assert as_datatree(tree) is tree
    assert as_datatree(FitResult(tree, None, "map", 1.0)) is tree

    class Holder:
        idata = tree

    assert as_datatree(Holder()) is tree


@pytest.mark.parametrize(
    ("value", "shown"),
    [
        ({"posterior": 1}, "builtins.dict"),
        (np.zeros((10, 4)), "numpy.ndarray"),
        (xr.Dataset(), "single group"),
    ],
)
def test_as_datatree_names_the_argument_the_type_and_the_accepted_forms(value, shown):
    with pytest.raises(pm_birl.ParameterError) as err:
        as_datatree(value, arg="idata")
    msg = str(err.value)
    assert msg.startswith("`idata` must be")
    assert shown in msg
    assert "FitResult" in msg and "DataTree" in msg
    assert len(msg) < 400


# --- save and load ----------------------------------------------------------------------
DATA = Path(__file__).parent / "data"
W_TRUE = np.array([1.0, -1.0])


def _assert_same_tree(a: xr.DataTree, b: xr.DataTree) -> None:
    assert sorted(a.children) == sorted(b.children)
    assert a.attrs == b.attrs
    for node in a.subtree:
        xr.testing.assert_identical(
            node.to_dataset(inherit=False), b[node.path].to_dataset(inherit=False)
        )


def _assert_same_result(fresh: FitResult, back: FitResult) -> None:
    _assert_same_tree(fresh.idata, back.idata)
    assert back.diagnosis == fresh.diagnosis
    assert (back.method, back.seconds, back.config) == (fresh.method, fresh.seconds, fresh.config)
    assert back.version == pm_birl.__version__


@pytest.fixture(scope="module")
def world():
    return pm_birl.GridWorld(size=3, n_features=2, slip=0.1, seed=0)


@pytest.fixture(scope="module")
def model(world):
    demos = pm_birl.demonstrate(world, W_TRUE, rng=0)
    return pm_birl.boltzmann_model(world, demos, beta=5.0, prior="uniform", prior_scale=2.0)


@pytest.fixture(scope="module")
def walk(model):
    """A PolicyWalk fit: sample_stats, log_likelihood, a diagnosis."""
    return pm_birl.fit(
        model, method="policy_walk", random_seed=4, delta=0.1, n_steps=5,
        draws=60, tune=20, chains=2, cores=1, progressbar=False,
    )  # fmt: skip


def test_a_saved_mcmc_result_loads_equal_and_scores_and_compares_the_same(world, walk, tmp_path):
    import arviz as az
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pm_birl.metrics import posterior_evd, posterior_metrics
    from pm_birl.plotting import plot_reward_posterior

    fresh = walk._replace(config={"card": "models/x.toml", "experiment": {"beta": 5.0}})
    assert fresh.save(tmp_path / "walk.nc") == tmp_path / "walk.nc"
    back = pm_birl.load(tmp_path / "walk.nc")
    _assert_same_result(fresh, back)
    assert isinstance(back.diagnosis, pm_birl.Diagnosis)
    assert pm_birl.diagnose(back, var_names="w") == fresh.diagnosis
    assert posterior_metrics(world, W_TRUE, back) == posterior_metrics(world, W_TRUE, fresh)
    np.testing.assert_array_equal(
        posterior_evd(world, W_TRUE, back, n_draws=10).nevd,
        posterior_evd(world, W_TRUE, fresh, n_draws=10).nevd,
    )
    loo_back, loo_fresh = az.loo(back.idata), az.loo(fresh.idata)
    assert loo_back.elpd == loo_fresh.elpd and loo_back.p == loo_fresh.p
    table = az.compare({"loaded": back.idata, "fresh": fresh.idata})
    assert set(table.index) == {"loaded", "fresh"}
    assert table["elpd"].nunique() == 1
    fig = plot_reward_posterior(world, back, w_true=W_TRUE)
    assert len(fig.axes) >= 3
    plt.close(fig)
    # and it saves again unchanged (a loaded result keeps the version that made it)
    again = pm_birl.load(back.save(tmp_path / "again.nc"))
    _assert_same_result(back, again)


def test_a_map_result_round_trips_its_point_flag_and_optimizer_group(model, tmp_path):
    fresh = pm_birl.fit(model, method="map", random_seed=0)
    back = pm_birl.load(fresh.save(tmp_path / "map.nc"))
    _assert_same_result(fresh, back)
    assert back.point_estimate is True and back.diagnosis is None
    assert back.idata["posterior"].attrs["point_estimate"] is True
    assert "optimizer_result" in back.idata.children
    np.testing.assert_array_equal(back.w_mean(), fresh.w_mean())


def _small_tree(**attrs) -> xr.DataTree:
    tree = _tree()
    tree["posterior"].attrs.update({"method": "nuts", **attrs})
    return tree


def test_attributes_netcdf_cannot_hold_come_back_as_they_were(tmp_path):
    odd = {
        "none": None,
        "flag": True,
        "nested": {"a": [1, {"b": None}], "c": "x"},
        "dims": ["chain", "draw"],
        "empty": [],
        "text": "plain",
        "count": 3,
        "ratio": 0.25,
    }
    tree = _small_tree(**odd)
    tree["posterior"]["w"].attrs.update({"units": None, "ok": False})
    tree.attrs["created"] = {"by": "test"}
    fresh = FitResult(tree, None, "nuts", 2.0, config={"seed": np.int64(3), "w": (1.0, 2.0)})
    back = pm_birl.load(fresh.save(tmp_path / "odd.nc"))
    got = back.idata["posterior"].attrs
    for key, value in odd.items():  # numbers come back as NumPy scalars of equal value
        assert got[key] == value, key
        assert isinstance(value, int | float) or type(got[key]) is type(value), key
    assert back.idata["posterior"]["w"].attrs == {"units": None, "ok": False}
    assert back.idata.attrs == {"created": {"by": "test"}}
    assert back.config == {"seed": 3, "w": [1.0, 2.0]}  # JSON: tuples come back as lists
    # what netCDF holds is written as itself, readable without pm_birl
    raw = xr.open_datatree(tmp_path / "odd.nc", engine="h5netcdf")
    assert raw["posterior"].attrs["text"] == "plain" and raw["posterior"].attrs["count"] == 3
    assert raw.attrs["pm_birl_format_version"] == 1
    assert raw.attrs["pm_birl_version"] == pm_birl.__version__
    raw.close()


def test_save_refuses_what_it_cannot_write(tmp_path):
    tree = _small_tree()
    with pytest.raises(pm_birl.ParameterError, match="directory .* does not exist"):
        FitResult(tree, None, "nuts", 1.0).save(tmp_path / "missing" / "r.nc")
    with pytest.raises(pm_birl.ParameterError, match="no 'posterior' group"):
        FitResult(xr.DataTree(), None, "nuts", 1.0).save(tmp_path / "r.nc")
    with pytest.raises(pm_birl.ParameterError, match="`config` must be a mapping"):
        FitResult(tree, None, "nuts", 1.0, config=["a"]).save(tmp_path / "r.nc")
    with pytest.raises(pm_birl.ParameterError, match="cannot save `config`.*object"):
        FitResult(tree, None, "nuts", 1.0, config={"x": object()}).save(tmp_path / "r.nc")
    reserved = _small_tree()
    reserved.attrs["pm_birl_method"] = "x"
    with pytest.raises(pm_birl.ParameterError, match="reserved prefix 'pm_birl_'"):
        FitResult(reserved, None, "nuts", 1.0).save(tmp_path / "r.nc")
    assert list(tmp_path.iterdir()) == []  # nothing half-written is left behind


def test_a_save_replaces_an_old_file_whole(tmp_path):
    path = tmp_path / "r.nc"
    FitResult(_small_tree(), None, "nuts", 1.0).save(path)
    FitResult(_small_tree(), None, "advi", 2.0).save(path)
    assert pm_birl.load(path).method == "advi"
    assert [p.name for p in tmp_path.iterdir()] == ["r.nc"]


def _write_raw(tree: xr.DataTree, path: Path, **root) -> Path:
    tree = tree.copy()
    tree.attrs.update(root)
    tree.to_netcdf(path, engine="h5netcdf")
    return path


def test_load_refuses_newer_unknown_and_foreign_files(tmp_path):
    from pm_birl.fitting.io import FORMAT_VERSION, ResultFormatError

    assert issubclass(ResultFormatError, pm_birl.ParameterError)
    good = FitResult(_small_tree(), None, "nuts", 1.0).save(tmp_path / "good.nc")
    tree = xr.open_datatree(good, engine="h5netcdf").load()
    newer = FORMAT_VERSION + 1
    tree.attrs["pm_birl_format_version"] = newer
    _write_raw(tree, tmp_path / "newer.nc")
    with pytest.raises(ResultFormatError, match=rf"format version {newer}.*upgrade pm_birl"):
        pm_birl.load(tmp_path / "newer.nc")
    for bad, match in [(-1, "unknown result format version -1"), ("1", "expected an integer")]:
        tree.attrs["pm_birl_format_version"] = bad
        _write_raw(tree, tmp_path / "bad.nc")
        with pytest.raises(ResultFormatError, match=match):
            pm_birl.load(tmp_path / "bad.nc")
    (tmp_path / "text.nc").write_text("not netCDF\n")
    with pytest.raises(ResultFormatError, match="is not a netCDF file"):
        pm_birl.load(tmp_path / "text.nc")
    no_posterior = xr.DataTree.from_dict({"prior": _tree()["posterior"].to_dataset()})
    _write_raw(no_posterior, tmp_path / "prior.nc")
    with pytest.raises(ResultFormatError, match=r"no 'posterior' group \(groups: \['prior'\]\)"):
        pm_birl.load(tmp_path / "prior.nc")
    with pytest.raises(FileNotFoundError, match="no saved result"):
        pm_birl.load(tmp_path / "nowhere.nc")
    bare = _tree()  # format 0 without a method to read
    _write_raw(bare, tmp_path / "bare.nc")
    with pytest.raises(ResultFormatError, match="must name its method"):
        pm_birl.load(tmp_path / "bare.nc")


def _loo(idata):
    """``az.loo`` without its Pareto-k warning, which a fixture of 80 draws may raise."""
    import arviz as az

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Estimated shape parameter of Pareto", UserWarning)
        return az.loo(idata)


# --- files written by earlier versions (frozen fixtures; see data/make_result_fixtures.py)
def _fixture_world(settings) -> pm_birl.GridWorld:
    return pm_birl.GridWorld(
        settings["size"], settings["n_features"], settings["slip"], seed=settings["seed"]
    )


def test_loads_a_result_saved_by_pm_birl_0_1_in_format_1():

    from pm_birl.metrics import posterior_metrics

    res = pm_birl.load(DATA / "result-format1.nc")
    assert isinstance(res, FitResult)
    assert (res.method, res.version) == ("policy_walk", "0.1.0")
    assert res.seconds > 0
    assert {"posterior", "log_likelihood", "sample_stats"} <= set(res.idata.children)
    assert res.idata["posterior"]["w"].shape == (2, 40, 2)
    assert res.idata["posterior"].attrs["point_estimate"] is False
    assert res.idata["posterior"].attrs["sample_dims"] == ["chain", "draw"]
    # the stored diagnosis is that of the stored draws
    assert res.diagnosis == pm_birl.diagnose(res, var_names="w")
    settings = res.config["settings"]
    world = _fixture_world(settings)
    got = posterior_metrics(world, settings["w_true"], res)
    assert got == pytest.approx(res.config["metrics_at_save"], rel=1e-12, abs=1e-12)
    assert np.isfinite(_loo(res.idata).elpd)


def test_upgrades_a_bare_pymc_sample_datatree_of_format_0():

    res = pm_birl.load(DATA / "result-format0.nc")
    assert (res.method, res.version, res.config) == ("nuts", "unknown", None)
    assert res.seconds == res.idata["posterior"].attrs["sampling_time"] > 0
    assert res.diagnosis == pm_birl.diagnose(res.idata, var_names="w")
    assert res.diagnosis.has_divergence_stat
    assert res.idata["observed_data"].attrs["sample_dims"] == []
    assert not any(k.startswith("pm_birl_") for k in res.idata.attrs)
    assert np.isfinite(_loo(res.idata).elpd)
    # upgraded, it saves in the current format
    from pm_birl.fitting.io import FORMAT_VERSION

    raw = xr.open_datatree(DATA / "result-format0.nc", engine="h5netcdf")
    assert "pm_birl_format_version" not in raw.attrs
    raw.close()
    assert FORMAT_VERSION >= 1
