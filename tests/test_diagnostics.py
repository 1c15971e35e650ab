"""Convergence diagnostics: fields against direct ArviZ calls, the verdict, repr and JSON."""

import dataclasses
import json
import math
import re

import arviz as az
import numpy as np
import pymc as pm
import pytest
import xarray as xr

from pm_birl.diagnostics import TAIL_PROB, Diagnosis, diagnose
from pm_birl.errors import ParameterError
from pm_birl.fitting.result import FitResult, load


@pytest.fixture(scope="module")
def idata(sample_kw):
    with pm.Model(coords={"feature": ["a", "b", "c"]}):
        w = pm.Normal("w", 0.0, 1.0, dims="feature")
        pm.Normal("y", w.sum(), 1.0, observed=np.array([0.3, -0.2]))
        return pm.sample(draws=300, tune=300, chains=2, random_seed=1, **sample_kw)


def _tree(x, *, diverging=None, sample_stats=True, extra=None):
    """A DataTree with posterior ``x`` of dims (chain, draw[, feature])."""
    dims = ("chain", "draw", "feature")[: x.ndim]
    data = {"x": (dims, x)}
    if extra:
        data.update(extra)
    groups = {"posterior": xr.Dataset(data)}
    if sample_stats:
        stats = {"energy": (("chain", "draw"), np.zeros(x.shape[:2]))}
        if diverging is not None:
            stats["diverging"] = (("chain", "draw"), diverging)
        groups["sample_stats"] = xr.Dataset(stats)
    return xr.DataTree.from_dict(groups)


def _good(n_chains=4, n_draws=1000, seed=0):
    return np.random.default_rng(seed).normal(size=(n_chains, n_draws, 2))


# --- a real PyMC 6 sample -------------------------------------------------------------
def test_pymc_sample_returns_a_datatree(idata):
    assert isinstance(idata, xr.DataTree)
    assert {"posterior", "sample_stats"} <= set(idata.children)
    assert idata["posterior"]["w"].dims == ("chain", "draw", "feature")


def test_fields_match_direct_arviz_calls(idata):
    d = diagnose(idata)
    rhat = az.rhat(idata, var_names=["w"])["w"]
    bulk = az.ess(idata, var_names=["w"], method="bulk")["w"]
    tail = az.ess(idata, var_names=["w"], method="tail", prob=(0.05, 0.95))["w"]
    assert d.rhat_max == pytest.approx(float(rhat.max()))
    assert d.ess_bulk_min == pytest.approx(float(bulk.min()))
    assert d.ess_tail_min == pytest.approx(float(tail.min()))
    assert d.rhat_worst == f"w[{rhat.idxmax('feature').item()}]"
    assert d.ess_tail_worst == f"w[{tail.idxmin('feature').item()}]"
    assert d.divergences == int(idata["sample_stats"]["diverging"].sum())
    assert d.has_divergence_stat
    assert (d.n_chains, d.n_draws) == (2, 300)
    assert d.var_names == ("w",)
    assert d.n_constant == 0
    assert d.ok == (
        d.rhat_max < 1.01
        and d.ess_bulk_min >= 400
        and d.ess_tail_min >= 400
        and d.divergences == 0
    )
    assert TAIL_PROB == (0.05, 0.95)


def test_thresholds_are_strict_for_rhat_and_inclusive_for_ess(idata):
    d = diagnose(idata)
    lowest_ess = min(d.ess_bulk_min, d.ess_tail_min)
    assert diagnose(idata, rhat_max=d.rhat_max + 1e-9, ess_min=lowest_ess).ok == (
        d.divergences == 0
    )
    at_rhat = diagnose(idata, rhat_max=d.rhat_max, ess_min=lowest_ess)
    assert not at_rhat.ok
    assert at_rhat.failures[0].startswith("R-hat max")
    above_ess = diagnose(idata, rhat_max=2.0, ess_min=lowest_ess + 1)
    assert not above_ess.ok
    assert any("ESS" in f for f in above_ess.failures)


def test_var_names(idata):
    assert diagnose(idata, var_names="w").var_names == ("w",)
    assert diagnose(idata, var_names=["w"]).rhat_max == diagnose(idata).rhat_max
    with pytest.raises(ParameterError, match=r"\['nope'\] are not posterior variables.*'w'"):
        diagnose(idata, var_names=["w", "nope"])
    with pytest.raises(ParameterError, match="string or strings"):
        diagnose(idata, var_names=[1])


# --- verdicts on hand-made DataTrees --------------------------------------------------
def test_well_mixed_chains_are_ok():
    d = diagnose(_tree(_good(), diverging=np.zeros((4, 1000), dtype=bool)))
    assert d.ok, d
    assert d.failures == ()
    assert d.rhat_max < 1.01 and d.ess_bulk_min > 2000 and d.ess_tail_min > 1000
    assert "Diagnosis: ok" in repr(d) and "FAIL" not in repr(d)


def test_chains_stuck_at_different_values_fail():
    x = _good(n_chains=2, n_draws=200)
    x[1] += 10.0  # chain 1 explores another mode
    d = diagnose(_tree(x, diverging=np.zeros((2, 200), dtype=bool)))
    assert d.rhat_max > 1.5
    assert not d.ok
    assert d.failures[0].startswith("R-hat max")
    text = str(d)
    assert text.startswith("Diagnosis: FAILED")
    assert re.search(rf"FAIL R-hat max +{d.rhat_max:.4f}  at x\[[01]\]", text)
    assert f"at {d.rhat_worst}" in text


def test_divergences_are_counted_over_chains():
    div = np.zeros((4, 1000), dtype=bool)
    div[0, [3, 50, 700]] = True
    div[3, [1, 999]] = True
    d = diagnose(_tree(_good(), diverging=div))
    assert d.divergences == 5
    assert not d.ok
    assert d.failures == ("5 divergent transitions",)
    assert re.search(r"FAIL divergences +5  \(must be 0\)", repr(d))
    # the same draws without divergences pass
    assert diagnose(_tree(_good(), diverging=np.zeros_like(div))).ok


@pytest.mark.parametrize("sample_stats", [False, True], ids=["no sample_stats", "no diverging"])
def test_missing_divergence_stat_counts_as_zero(sample_stats):
    d = diagnose(_tree(_good(), sample_stats=sample_stats))
    assert d.divergences == 0
    assert not d.has_divergence_stat
    assert d.ok
    assert "n/a" in repr(d) and "no sample_stats 'diverging'" in repr(d)


def _marked(x, **attrs):
    tree = _tree(x, sample_stats=False)
    tree["posterior"].attrs.update(attrs)
    return tree


@pytest.mark.parametrize(
    ("attrs", "method", "words"),
    [
        ({"method": "map", "point_estimate": True}, "map", "a point estimate"),
        ({"point_estimate": True}, None, "a point estimate"),
        ({"point_estimate": np.int8(1)}, None, "a point estimate"),  # as netCDF stores bools
        ({"method": "advi", "point_estimate": False}, "advi", "variational approximation"),
        ({"method": "avril", "point_estimate": False}, "avril", "AVRIL's fitted"),
    ],
)
def test_results_without_markov_chains_are_not_applicable(attrs, method, words):
    """MAP, ADVI and AVRIL: the tri-state verdict is None, printed as 'not applicable'."""
    n_chains, n_draws = (1, 1) if attrs.get("point_estimate") else (1, 500)
    d = diagnose(_marked(_good(n_chains=n_chains, n_draws=n_draws), **attrs))
    assert d.ok is None and not d.applicable and d.verdict == "not applicable"
    assert d.method == method and words in d.reason
    assert d.failures == ()
    assert math.isnan(d.rhat_max) and math.isnan(d.ess_bulk_min)
    text = repr(d)
    assert text.startswith("Diagnosis: not applicable") and "FAIL" not in text
    assert words in text
    back = Diagnosis.from_dict(json.loads(json.dumps(d.to_dict(), allow_nan=False)))
    assert back.ok is None and back.reason == d.reason and back.method == method
    assert json.loads(json.dumps(d.to_dict()))["ok"] is None


def test_mcmc_verdicts_are_true_or_false_and_applicable():
    good = diagnose(_marked(_good(), method="nuts"))
    assert good.ok is True and good.applicable and good.verdict == "ok"
    assert good.method == "nuts" and good.reason is None
    x = _good(n_chains=2, n_draws=200)
    x[1] += 10.0
    bad = diagnose(_marked(x, method="nuts", point_estimate=False))
    assert bad.ok is False and bad.applicable and bad.verdict == "failed"


def test_policy_walk_is_not_called_map_or_vi():
    """Its divergences row names the Metropolis walk, read from the method or its stats."""
    by_attr = diagnose(_marked(_good(), method="policy_walk"))
    stats = {
        "n_resolves": (("chain", "draw"), np.zeros((4, 1000), dtype=np.int64)),
        "policy_changed": (("chain", "draw"), np.zeros((4, 1000), dtype=bool)),
    }
    by_stats = xr.DataTree.from_dict(
        {
            "posterior": xr.Dataset({"x": (("chain", "draw", "feature"), _good())}),
            "sample_stats": xr.Dataset(stats),
        }
    )
    for d in (by_attr, diagnose(by_stats)):
        assert d.ok and d.method == "policy_walk" and not d.has_divergence_stat
        text = repr(d)
        assert "PolicyWalk is a Metropolis walk" in text
        assert "MAP" not in text and "VI" not in text


def test_single_chain_has_undefined_rhat():
    # e.g. draws from a variational fit: one "chain"
    d = diagnose(_tree(_good(n_chains=1)))
    assert math.isnan(d.rhat_max)
    assert not d.ok
    assert d.n_chains == 1
    assert "nan" in repr(d) and "needs >= 2 chains" in repr(d)
    as_json = json.dumps(d.to_dict(), allow_nan=False)
    assert json.loads(as_json)["rhat_max"] is None


def test_constant_elements_are_left_out():
    x = _good()
    extra = {"fixed": (("chain", "draw"), np.ones(x.shape[:2]))}
    d = diagnose(_tree(x, extra=extra))
    assert d.n_constant == 1
    assert d == dataclasses.replace(diagnose(_tree(x)), var_names=("x", "fixed"), n_constant=1)
    assert "1 constant elements were left out" in repr(d)


# --- repr and JSON --------------------------------------------------------------------
def test_repr_and_to_dict(idata):
    d = diagnose(idata)
    assert isinstance(d, Diagnosis)
    text = repr(d)
    assert str(d) == text
    assert len(text.splitlines()) >= 5
    for value in (f"{d.rhat_max:.4f}", f"{d.ess_bulk_min:.1f}", f"{d.ess_tail_min:.1f}"):
        assert value in text
    assert "2 chains x 300 draws" in text
    assert "< 1.01" in text and ">= 400" in text
    out = json.loads(json.dumps(d.to_dict(), allow_nan=False))
    assert out["rhat_max"] == d.rhat_max
    assert out["divergences"] == d.divergences
    assert out["ok"] is d.ok
    assert out["var_names"] == ["w"]
    assert out["failures"] == list(d.failures)
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.ok = True  # type: ignore[misc]


def test_from_dict_inverts_to_dict_through_json(idata):
    d = diagnose(idata)
    assert Diagnosis.from_dict(json.loads(json.dumps(d.to_dict()))) == d
    nan = diagnose(_tree(_good(n_chains=1, n_draws=50)))
    assert math.isnan(nan.rhat_max)
    back = Diagnosis.from_dict(json.loads(json.dumps(nan.to_dict(), allow_nan=False)))
    assert math.isnan(back.rhat_max) and back.rhat_worst == nan.rhat_worst
    assert dataclasses.replace(back, rhat_max=0.0) == dataclasses.replace(nan, rhat_max=0.0)
    with pytest.raises(ParameterError, match=r"unknown Diagnosis fields \['bogus'\]"):
        Diagnosis.from_dict({**d.to_dict(), "bogus": 1})
    with pytest.raises(ParameterError, match=r"lacks the Diagnosis fields \['ok'\]"):
        Diagnosis.from_dict({k: v for k, v in d.to_dict().items() if k != "ok"})
    with pytest.raises(ParameterError, match="must be a mapping"):
        Diagnosis.from_dict([1, 2])


def test_diagnose_takes_a_fit_result_fresh_or_loaded(idata, tmp_path):
    want = diagnose(idata)
    fresh = FitResult(idata, want, "nuts", 1.0)
    assert diagnose(fresh) == want
    loaded = load(fresh.save(tmp_path / "fit.nc"))
    assert diagnose(loaded) == want == loaded.diagnosis

    class Holder:  # e.g. a TrajectoryFit or an ExperimentResult
        pass

    holder = Holder()
    holder.idata = idata
    assert diagnose(holder, var_names="w") == diagnose(idata, var_names="w")


# --- bad inputs -----------------------------------------------------------------------
def test_refuses_objects_without_posterior(idata):
    with pytest.raises(ParameterError, match=r"`idata` must be .*DataTree.*got builtins\.dict"):
        diagnose({"w": np.zeros(3)})
    with pytest.raises(ParameterError, match="Dataset"):
        diagnose(idata["posterior"].to_dataset())
    with pytest.raises(ParameterError, match="no 'posterior' group.*sample_stats"):
        diagnose(xr.DataTree.from_dict({"sample_stats": idata["sample_stats"].to_dataset()}))
    empty = xr.DataTree.from_dict({"posterior": xr.Dataset()})
    with pytest.raises(ParameterError, match="no variables"):
        diagnose(empty)
    no_chain = xr.DataTree.from_dict({"posterior": xr.Dataset({"x": (("draw",), np.ones(10))})})
    with pytest.raises(ParameterError, match=r"'x' must have dims \('chain', 'draw', \.\.\.\)"):
        diagnose(no_chain)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rhat_max": 0}, "rhat_max"),
        ({"rhat_max": np.nan}, "rhat_max"),
        ({"ess_min": -1}, "ess_min"),
        ({"ess_min": np.inf}, "ess_min"),
        ({"ess_min": "many"}, "ess_min"),
    ],
)
def test_refuses_bad_thresholds(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        diagnose(_tree(_good()), **kwargs)


def test_ess_min_zero_disables_the_ess_check():
    d = diagnose(_tree(_good(n_draws=20)), ess_min=0)
    assert d.ess_threshold == 0.0
    assert d.ess_bulk_min < 400
