"""Execute every notebook in ``notebooks/`` at a small size, in a kernel of this interpreter.

Each notebook reads its run sizes from ``PM_BIRL_NB_*`` environment variables (full
defaults otherwise); the kernel inherits the small values set here. After a notebook's own
cells, a check cell is appended in memory (the stored notebook is not changed) that
asserts on the notebook's results and prints them as JSON for the test to read.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

NOTEBOOK_DIR = Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))

#: Small run sizes for the test (the notebooks' defaults are the full sizes).
SMALL_SIZES = {
    "PM_BIRL_NB_SIZE": "5",
    "PM_BIRL_NB_DRAWS": "100",
    "PM_BIRL_NB_TUNE": "100",
    "PM_BIRL_NB_CHAINS": "2",
    "PM_BIRL_NB_SEEDS": "1",  # 02: seeds per behaviour
    "PM_BIRL_NB_MAX_VERTICES": "60",  # 02: controller-graph size
    "PM_BIRL_NB_ITERATIONS": "2",  # 02: rounds of the trajectory fit
    "PM_BIRL_NB_STUDY_REPLICATES": "1",  # 04: replicates of the survey-small study
    "PM_BIRL_NB_WORKERS": "1",  # 04: one worker: each shape compiles once
    "PM_BIRL_NB_CAL_SIMULATIONS": "12",  # 05: simulations of each calibration
}

#: Marker in front of the JSON line printed by the appended check cell.
RESULT_MARK = "PM_BIRL_NB_RESULT "

#: Runs in the kernel after every notebook: where the kernel runs.
_COMMON_CHECK = """
import json as _json, sys as _sys
_result = {"executable": _sys.executable, "prefix": _sys.prefix}
"""

#: Extra assertions per notebook (file name -> code run after ``_COMMON_CHECK``).
_CHECKS = {
    "01_gridworld_boltzmann.ipynb": """
import math as _math
import xarray as _xr
assert isinstance(idata, _xr.DataTree)
for _g in ("posterior", "sample_stats", "observed_data", "log_likelihood"):
    assert _g in idata.children, (_g, sorted(idata.children))
assert idata["posterior"].sizes["chain"] == CHAINS and idata["posterior"].sizes["draw"] == DRAWS
assert world.size == SIZE and world.n_features == 4 and world.slip == 0.1
assert len(demos) == round(0.5 * SIZE * SIZE)
# the fit recovers the reward; measured at SMALL_SIZES: nEVD 3e-6, centred cosine 0.998,
# policy accuracy 0.96, reproduced fraction 0.64 against the true expert's 0.68
assert nevd < 0.05, nevd  # 1 is as bad as acting at random
assert cosine > 0.9, cosine  # unrelated weights score about 0
assert policy_acc > 0.8, policy_acc  # the random policy scores about 1 / n_actions = 0.25
# the posterior predictive reproduces the demonstrations about as often as the expert would
# (uniform random actions: 0.25)
assert abs(ppc_fraction - expected_fraction) < 0.15, (ppc_fraction, expected_fraction)
assert _math.isfinite(loo.elpd)
assert diagnosis.n_chains == CHAINS and diagnosis.n_draws == DRAWS
assert set(results) == {"nevd", "policy_accuracy", "centred_cosine", "elpd_loo",
                        "ppc_fraction_reproduced", "converged"}
_result.update({k: (bool(v) if isinstance(v, bool) else float(v)) for k, v in results.items()})
_result["expected_fraction"] = float(expected_fraction)
""",
    "02_navigation_behaviours.ipynb": """
assert len(runs) == len(CASES) * SEEDS
assert list(table.columns[:4]) == ["behaviour", "seed", "cosine", "closest"]
assert (table["n_vertices"] <= MAX_VERTICES).all()
# every behaviour is recovered; measured median cosines 0.92 (polite), 0.93 (sociable),
# 0.98 (rude), 1.00 (merge); unrelated weights score about 0
assert all(c > 0.8 for c in results["median_cosine"].values()), results["median_cosine"]
assert set(results["matched"]) == {b for b, _ in CASES}
# and every run's learned policy behaves closest to its own behaviour (measured: all)
assert all(n == SEEDS for n in results["matched"].values()), results["matched"]
assert posterior.idata["posterior"].sizes["draw"] == DRAWS
assert weights.shape[1] == 2
_result["n_runs"] = len(runs)
""",
    "03_method_comparison.ipynb": """
import xarray as _xr
_methods = ["BIRL + NUTS", "BIRL + PolicyWalk", "AVRIL", "B-REX", "trajectory-sample"]
assert list(fits) == _methods and list(scores.index) == _methods
for _name, _idata in fits.items():
    assert isinstance(_idata, _xr.DataTree), _name
    assert _idata["posterior"]["w"].dims == ("chain", "draw", "feature"), _name
assert fits["BIRL + PolicyWalk"]["posterior"].sizes["draw"] == 5 * DRAWS
assert (scores["seconds"] > 0).all()
assert set(loss) == set(_methods)
# every method recovers the reward (nEVD 1 is acting at random, unrelated weights have
# cosine about 0); measured at SMALL_SIZES: nEVD at most 4.3e-4, posterior nEVD at most
# 7.3e-4, centred cosine at least 0.94 (AVRIL; trajectory-sample 0.9995 at 20 rounds)
assert (scores["nEVD"] < 0.05).all(), scores["nEVD"]
assert all(r.mean < 0.05 for r in loss.values()), {_m: r.mean for _m, r in loss.items()}
assert (scores["centred cosine"] > 0.8).all(), scores["centred cosine"]
_result["nevd"] = {k: float(v) for k, v in scores["nEVD"].items()}
""",
    "04_survey_study.ipynb": """
import matplotlib.figure as _mf
import xarray as _xr
# the card's grid: 3 methods x 2 feature counts x 2 coverages x the replicates
_n = 3 * 2 * 2 * REPLICATES
assert study.n_tasks == len(tasks) == len(result.records) == len(table) == _n, len(table)
assert result.n_failed == 0 and result.n_missing == 0, result
assert (table["status"] == "ok").all() and set(table["method"]) == {"birl", "brex", "avril"}
assert isinstance(ds, _xr.Dataset)
assert ds["status"].dims == ("method", "n_features", "coverage", "replicate")
# iterations: the MCMC methods' draws, AVRIL's 3000 Adam steps (its default n_steps)
_steps = table.groupby("method")["n_iterations"].agg(["min", "max"]).to_dict("index")
assert _steps == {"birl": {"min": DRAWS, "max": DRAWS}, "brex": {"min": DRAWS, "max": DRAWS},
                  "avril": {"min": 3000, "max": 3000}}, _steps
assert dict(ds.sizes) == {"method": 3, "n_features": 2, "coverage": 2, "replicate": REPLICATES,
                          "feature": 4, "state": SIZE * SIZE,
                          "iteration": max(DRAWS, 3000)}, dict(ds.sizes)
assert ds["distance"].dims[-1] == "iteration" and ds.attrs["n_tasks"] == _n
# every shape compiled (the run starts from an empty directory), at most once per worker
assert result.workers == WORKERS == 1
assert len(shapes) == 6  # (birl, brex, avril) x (2, 4 features)
assert len(shapes) <= result.compilations <= len(shapes) * result.workers, result.compilations
# every figure, with its panels: 2 x 2 (features x coverage); 4 rows of truth + 3 methods,
# each row with its colorbar; one panel per feature count
for _fig, _axes in ((fig_distance, 4), (fig_heatmaps, 4 * (1 + 3) + 4), (fig_nevd, 2)):
    assert isinstance(_fig, _mf.Figure) and len(_fig.axes) == _axes, (_fig, len(_fig.axes))
# every panel of figure 1 has a median line per method, as long as the method's run
for _ax in fig_distance.axes:
    _lengths = sorted(len(_l.get_xdata()) for _l in _ax.get_lines())
    assert _lengths == sorted([DRAWS, DRAWS, 3000]), (_ax.get_title(), _lengths)
assert len(times) == len(summary) == 12
assert (times["tasks"] == REPLICATES).all() and (times["failed"] == 0).all()
assert (summary["runs"] == REPLICATES).all() and (summary["skipped"] == 0).all()
assert times["r_hat_fraction"].isna().groupby(level="method").all().to_dict() == {
    "birl": False, "brex": False, "avril": True}
assert list(per_method.index) == ["birl", "brex", "avril"]
assert "tasks finished" in lines[0] and len(lines) >= 5
assert len(r_hat) == 8 * REPLICATES and np.isfinite(r_hat).all()
_result.update(n_tasks=len(table), compilations=result.compilations,
               wall_seconds=wall_seconds, r_hat_high_fraction=high_fraction,
               nevd_median={m: float(v) for m, v in per_method["nevd_median"].items()})
""",
    "05_calibration.ipynb": """
import matplotlib.figure as _mf
assert result.dataset.sizes["simulation"] == SIMULATIONS and not result.failed
assert list(tests.index) == ["w[0]", "w[1]", "w_centred[0]", "w_centred[1]", "loglik", "value"]
assert result.compilations == 1  # one worker: the fit compiled once, then swapped
assert isinstance(ranks_figure, _mf.Figure) and isinstance(ecdf_figure, _mf.Figure)
# fitting the prior piles the log-likelihood's ranks at the top (the truth explains its
# own data better than prior draws do)
_ll = float(broken["no_likelihood"].dataset["pit"].sel(quantity="loglik").mean())
assert _ll > 0.7, _ll
assert list(power.columns) == ["none", "double_beta", "no_likelihood"]
_result.update(verdict=result.verdict, loglik_pit_prior=_ll,
               p_holm_min={k: float(power[k].min()) for k in power.columns})
""",
    "06_your_own_data.ipynb": """
import xarray as _xr
assert isinstance(result.idata, _xr.DataTree) and result.method == "nuts"
assert result.idata["posterior"].sizes["chain"] == CHAINS
assert list(result.idata["posterior"]["feature"].values) == ["frozen", "hole", "goal"]
assert world.n_states == 16 and world.goals == [5, 7, 11, 12, 15]
assert len(demos) == len(df) and demos.n_trajectories == EPISODES
# measured at SMALL_SIZES: centred cosine 1.000, the learned greedy policy equals the true
# reward's in every live cell; unrelated weights score a cosine near 0
assert results["cosine"] > 0.9, results
assert results["agreement"] > 0.8, results
assert len(model.coords["demo"]) == len(half) < len(demos)  # swapped, kept after the refusal
_result.update(cosine=float(results["cosine"]), agreement=float(results["agreement"]),
               n_pairs=int(results["n_pairs"]))
""",
}

#: Notebooks that need an optional extra: file name -> module to import or skip.
_OPTIONAL = {"06_your_own_data.ipynb": "gymnasium"}


def _check_cell(name: str) -> str:
    report = f"\nprint({RESULT_MARK!r} + _json.dumps(_result))\n"
    return _COMMON_CHECK + _CHECKS.get(name, "") + report


def _result(cell) -> dict:
    for out in cell.get("outputs", []):
        if out.get("output_type") == "stream" and out.get("name") == "stdout":
            for line in out["text"].splitlines():
                if line.startswith(RESULT_MARK):
                    return json.loads(line[len(RESULT_MARK) :])
    raise AssertionError(f"the check cell printed no result; its outputs: {cell.get('outputs')}")


def test_notebooks_found():
    assert NOTEBOOKS, f"no notebooks in {NOTEBOOK_DIR}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_is_stored_from_one_clean_run(path):
    # The notebooks are committed with the outputs of scripts/execute_notebooks.py (a
    # full-size run; the docs site renders them): every code cell ran once, in order, in one
    # kernel, and none stored an error. A notebook not yet run by the script has no outputs
    # at all; a half-run or hand-edited mix of the two fails.
    import nbformat

    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code" and c.source.strip()]
    counts = [c.execution_count for c in code]
    if all(n is None for n in counts) and not any(c.outputs for c in code):
        return  # not run yet: stored without outputs
    assert counts == list(range(1, len(code) + 1)), f"{path.name}: execution counts {counts}"
    for i, cell in enumerate(code):
        errors = [o for o in cell.outputs if o.output_type == "error"]
        assert not errors, f"{path.name}: code cell {i} stored an error: {errors[0].ename}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_executes(path, tmp_path, monkeypatch):
    # Some jupyter_core versions warn (DeprecationWarning, an error under this suite's
    # filterwarnings) unless the platformdirs paths are opted in before jupyter is imported.
    if path.name in _OPTIONAL:
        pytest.importorskip(_OPTIONAL[path.name])
    monkeypatch.setenv("JUPYTER_PLATFORM_DIRS", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    for key, value in SMALL_SIZES.items():
        monkeypatch.setenv(key, value)
    import nbclient
    import nbformat

    nb = nbformat.read(path, as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell(_check_cell(path.name)))
    # The kernelspec "python3" launches "python -m ipykernel_launcher"; jupyter_client
    # replaces "python" with sys.executable, so the kernel runs in this interpreter (checked
    # below). The kernel inherits this process's environment, the sizes above included.
    client = nbclient.NotebookClient(
        nb,
        kernel_name="python3",
        timeout=600,
        resources={"metadata": {"path": str(tmp_path)}},
    )
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as exc:
        pytest.fail(f"{path.name} failed:\n{exc}")

    result = _result(nb.cells[-1])
    assert result["executable"] == sys.executable
    assert result["prefix"] == sys.prefix
    if path.name == "01_gridworld_boltzmann.ipynb":
        # the figures the check cell asserted on reach the test (see its comments)
        assert result["nevd"] < 0.05 and result["centred_cosine"] > 0.9
        assert result["policy_accuracy"] > 0.8
        assert abs(result["ppc_fraction_reproduced"] - result["expected_fraction"]) < 0.15
    if path.name == "02_navigation_behaviours.ipynb":
        assert result["n_runs"] == 4  # polite, sociable, rude, merge at one seed
    if path.name == "03_method_comparison.ipynb":
        assert len(result["nevd"]) == 5
    if path.name == "04_survey_study.ipynb":
        assert result["n_tasks"] == 12  # the card's 12 configurations, one replicate
        assert result["compilations"] == 6  # six shapes, each compiled once on one worker
        assert set(result["nevd_median"]) == {"birl", "brex", "avril"}
