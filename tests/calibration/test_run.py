"""Calibrations end to end at N = 30 (the default suite; ``test_power.py`` runs N = 200).

A small in-process dask cluster (one thread worker) runs the simulations; each compiles
its shape once and swaps every further simulation's world and data in.
"""

from __future__ import annotations

import json

import distributed
import numpy as np
import pytest

from pm_birl.calibration import Calibration, run_calibration
from pm_birl.errors import ParameterError
from pm_birl.experiments.calibration.runner import quantity_names

#: Tiny: a 3x3 world, 2 features, 10 pairs, 2 chains of 150 + 150.
BOLTZMANN = Calibration(
    name="tiny-boltzmann", likelihood="boltzmann", simulations=30, size=3, n_features=2,
    n_demos=10, draws=150, tune=150, chains=2, max_draws=49, bins=5, seed=1,
)  # fmt: skip
PREFERENCE = Calibration(
    name="tiny-preference", likelihood="preference", simulations=30, size=3, n_features=2,
    n_trajectories=6, horizon=4, n_pairs=10, draws=150, tune=150, chains=2, max_draws=49,
    bins=5, seed=1,
)  # fmt: skip
#: The loose threshold of N = 30: a right card must not be rejected at this level.
LOOSE = 0.01


@pytest.fixture(scope="module")
def client():
    with distributed.Client(
        processes=False, n_workers=1, threads_per_worker=1, dashboard_address=":0"
    ) as cl:
        yield cl


@pytest.fixture(scope="module")
def boltzmann(client, tmp_path_factory):
    out = tmp_path_factory.mktemp("boltzmann") / "out"
    return run_calibration(BOLTZMANN, client, out=out, progressbar=False, alpha=LOOSE), out


def test_boltzmann_passes_at_a_loose_threshold(boltzmann):
    result, _ = boltzmann
    assert not result.failed
    assert result.passed, result.table()


def test_records_ranks_and_thinning(boltzmann):
    result, out = boltzmann
    ds = result.dataset
    assert ds.sizes == {"simulation": 30, "quantity": 6, "feature": 2}
    assert list(ds["quantity"].values) == quantity_names(2)
    L = ds["n_draws"].values
    assert np.all((L >= 2) & (L <= BOLTZMANN.max_draws))
    assert np.all((ds["rank"].values >= 0) & (ds["rank"].values <= L[:, None]))
    assert np.all((ds["pit"].values > 0) & (ds["pit"].values < 1))
    # the thinning step is ceil(n / ess) of the smallest bulk ESS
    n = BOLTZMANN.draws * BOLTZMANN.chains
    ess = np.minimum(np.maximum(ds["ess_bulk_min"].values, 1), n)
    np.testing.assert_array_equal(ds["step"].values, np.ceil(n / ess))
    # one compilation of the fit on the one worker; the rest swapped
    assert result.compilations == 1
    files = sorted((out / "tasks").glob("*.json"))
    assert len(files) == 30
    record = json.loads(files[0].read_text())
    assert {"ranks", "pit", "n_draws", "step", "true", "w_true"} <= set(record)
    for name in ("results.nc", "uniformity.csv", "summary.json"):
        assert (out / name).is_file()


def test_the_centred_weights_sum_to_zero_and_the_truth_is_recorded(boltzmann):
    ds = boltzmann[0].dataset
    true = ds["true"]
    centred = true.sel(quantity=["w_centred[0]", "w_centred[1]"]).values
    np.testing.assert_allclose(centred.sum(axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(true.sel(quantity=["w[0]", "w[1]"]).values, ds["w_true"].values)


def test_rerun_resumes_from_the_directory(boltzmann, client):
    result, out = boltzmann
    again = run_calibration(BOLTZMANN, client, out=out, progressbar=False, alpha=LOOSE)
    assert json.loads((out / "run.json").read_text())["ran"] == 0
    np.testing.assert_array_equal(again.dataset["rank"].values, result.dataset["rank"].values)


def test_a_simulation_does_not_depend_on_the_others(boltzmann, client):
    """Simulation 2 run alone on a warm worker (its compiled model swapped) gives the same
    record as in the full run."""
    result, _ = boltzmann
    from pm_birl.experiments.calibration.runner import run_simulation
    from pm_birl.experiments.calibration.simulate import expand

    sim = expand(BOLTZMANN)[2]
    alone = client.submit(run_simulation, sim, pure=False).result()
    np.testing.assert_array_equal(alone["ranks"], result.dataset["rank"].sel(simulation=2))


def test_fitting_the_prior_is_caught_by_the_log_likelihood(client):
    """Dropping the likelihood leaves the parameter ranks uniform (the posterior is the
    prior the truth came from); the log-likelihood's ranks pile at the top."""
    result = run_calibration(BOLTZMANN.replace(variant="no_likelihood", name="tiny-prior"),
                             client, progressbar=False, alpha=LOOSE)  # fmt: skip
    assert not result.passed
    assert bool(result.tests["rejected"].sel(quantity="loglik"))
    assert float(result.dataset["pit"].sel(quantity="loglik").mean()) > 0.7


def test_preference_passes_at_a_loose_threshold(client):
    result = run_calibration(PREFERENCE, client, progressbar=False, alpha=LOOSE)
    assert not result.failed
    assert result.passed, result.table()


def test_argument_errors(client):
    with pytest.raises(ParameterError, match="`workers`"):
        run_calibration(BOLTZMANN, client, workers=2)
    with pytest.raises(ParameterError, match="`alpha`"):
        run_calibration(BOLTZMANN, client, alpha=0.0)
    with pytest.raises(ParameterError, match="`progressbar`"):
        run_calibration(BOLTZMANN, client, progressbar="yes")
