"""The ADVI method of :func:`pm_birl.fit`: ``pm.fit(method="advi")``, then draws from ``q``."""

from __future__ import annotations

import numpy as np
import pymc as pm
import xarray as xr

from pm_birl._validation import check_int, check_seed

__all__ = ["ADVI_DRAWS", "ADVI_N", "fit_advi"]

#: Default number of ADVI iterations and of draws from the fitted approximation.
ADVI_N = 20_000
ADVI_DRAWS = 1000
#: Points of the recorded path of the variational mean of ``w`` (every ``n // PATH_POINTS``
#: steps, and the last).
PATH_POINTS = 200


def _seeds(random_seed, n: int) -> list:
    """``n`` independent integer seeds from ``random_seed`` (all None when it is None)."""
    seed = check_seed("random_seed", random_seed)
    if seed is None:
        return [None] * n
    states = np.random.SeedSequence(seed).spawn(n)
    return [int(s.generate_state(1)[0]) for s in states]


def fit_advi(model: pm.Model, random_seed, progressbar: bool, kwargs: dict) -> xr.DataTree:
    """Mean-field ADVI: ``pm.fit(n, method="advi")`` then ``approx.sample(n_draws)``.

    ``kwargs`` (a private copy) may hold ``n`` (iterations, default :data:`ADVI_N`) and
    ``n_draws`` (default :data:`ADVI_DRAWS`); the rest go to :func:`pymc.fit`. The fit and
    the draws get independent seeds spawned from ``random_seed``. The returned DataTree has
    an ``optimization`` group with the ``loss`` trace (negative ELBO, dims ``step``) and,
    where ``w`` is fitted untransformed, ``w``: its variational mean every
    ``n // PATH_POINTS`` steps and after the last (dims ``(w_step, feature)``; ``w_step``
    counts the steps done).
    """
    n_draws = check_int("n_draws", kwargs.pop("n_draws", ADVI_DRAWS), lower=1)
    n = check_int("n", kwargs.pop("n", ADVI_N), lower=1)
    fit_seed, draw_seed = _seeds(random_seed, 2)
    every = max(1, n // PATH_POINTS)
    path: list[tuple[int, np.ndarray]] = []

    def record(approx, losses, i):  # the mean of w every `every` steps
        if i % every == 0 or i == n:  # i: steps done (1-based)
            ordering = approx.groups[0].ordering
            if "w" in ordering:
                path.append((i, approx.mean.get_value()[ordering["w"][1]].copy()))

    callbacks = list(kwargs.pop("callbacks", None) or []) + [record]
    approx = pm.fit(
        n=n,
        method="advi",
        model=model,
        random_seed=fit_seed,
        progressbar=progressbar,
        callbacks=callbacks,
        **kwargs,
    )
    idata = approx.sample(n_draws, random_seed=draw_seed)
    hist = np.asarray(approx.hist, dtype=np.float64)
    optimization = xr.Dataset(
        {"loss": ("step", hist)},
        coords={"step": np.arange(hist.shape[0])},
        attrs={"loss": "negative ELBO (Monte Carlo estimate per step)"},
    )
    if path:  # w untransformed (normal, laplace priors): its variational mean on the way
        steps, means = zip(*path, strict=True)
        feature = idata["posterior"]["w"].dims[-1]
        optimization["w"] = xr.DataArray(
            np.stack(means),
            dims=("w_step", "feature"),
            coords={"w_step": np.array(steps), "feature": idata["posterior"][feature].values},
        )
    idata["optimization"] = xr.DataTree(optimization)
    return idata
