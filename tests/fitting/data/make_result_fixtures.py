"""Write the saved-result fixtures of ``tests/fitting/test_result.py``, once per format.

Each fixture is frozen once written: it stands for the files an earlier pm_birl wrote, so
a new format version adds a new fixture (and an upgrade in ``pm_birl/fitting/io.py``) and
never rewrites an old one. Run from the repository root::

    .venv/bin/python tests/fitting/data/make_result_fixtures.py [FORMAT]

* format 0, ``result-format0.nc``: the DataTree of ``pymc.sample`` (PyMC's NUTS) on a
  3x3 grid's Boltzmann model with its log likelihood, written as it is by
  ``idata.to_netcdf(path, engine="h5netcdf")`` -- what a pm_birl 0.1 user could save
  before ``FitResult.save`` existed;
* format 1, ``result-format1.nc``: ``pm_birl.fit(method="policy_walk")`` on the same
  model, saved with ``FitResult.save`` (pm_birl 0.1), its configuration holding the
  settings below and the metrics at save time.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pymc as pm

import pm_birl
from pm_birl.metrics import posterior_metrics

HERE = Path(__file__).resolve().parent

#: The world, data and model of both fixtures (the tests rebuild the world from these).
SETTINGS = {
    "size": 3,
    "n_features": 2,
    "slip": 0.1,
    "seed": 0,
    "w_true": [1.0, -1.0],
    "beta": 5.0,
    "prior": "uniform",
    "prior_scale": 2.0,
}


def world_and_model():
    world = pm_birl.GridWorld(
        SETTINGS["size"], SETTINGS["n_features"], SETTINGS["slip"], seed=SETTINGS["seed"]
    )
    demos = pm_birl.demonstrate(world, np.asarray(SETTINGS["w_true"]), rng=0)
    model = pm_birl.boltzmann_model(
        world,
        demos,
        beta=SETTINGS["beta"],
        prior=SETTINGS["prior"],
        prior_scale=SETTINGS["prior_scale"],
    )
    return world, model


def format0() -> Path:
    _, model = world_and_model()
    with model:
        idata = pm.sample(
            draws=40, tune=40, chains=2, cores=1, nuts_sampler="pymc", random_seed=1,
            progressbar=False, compute_convergence_checks=False,
        )  # fmt: skip
        pm.compute_log_likelihood(idata, progressbar=False)
    out = HERE / "result-format0.nc"
    idata.to_netcdf(out, engine="h5netcdf")
    return out


def format1() -> Path:
    world, model = world_and_model()
    res = pm_birl.fit(
        model, method="policy_walk", random_seed=2, delta=0.1, n_steps=5,
        draws=40, tune=20, chains=2, cores=1, progressbar=False,
    )  # fmt: skip
    metrics = posterior_metrics(world, np.asarray(SETTINGS["w_true"]), res)
    res = res._replace(config={"settings": SETTINGS, "metrics_at_save": metrics})
    return res.save(HERE / "result-format1.nc")


if __name__ == "__main__":
    which = {"0": format0, "1": format1}
    for key in sys.argv[1:] or list(which):
        print(f"wrote {which[key]()}")
