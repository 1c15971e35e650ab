"""The MAP method of :func:`pm_birl.fit`: :func:`pymc.find_MAP` (L-BFGS-B), one draw."""

from __future__ import annotations

import logging

import numpy as np
import pymc as pm
import xarray as xr

__all__ = ["fit_map"]

logger = logging.getLogger(__name__)


def _finite_start(model: pm.Model) -> bool:
    """Whether the log posterior and its gradient are finite at the model's initial point."""
    logp = model.compile_logp(jacobian=True)
    dlogp = model.compile_dlogp(jacobian=True)
    point = model.initial_point()
    return bool(np.isfinite(logp(point)) and np.all(np.isfinite(dlogp(point))))


def fit_map(model: pm.Model, random_seed, progressbar: bool, kwargs: dict) -> xr.DataTree:
    """:func:`pymc.find_MAP` from the initial point, jittered where it is not finite.

    Without ``jitter`` or ``start`` in ``kwargs`` (a private copy, passed on to
    ``find_MAP``), the optimiser starts at the model's initial point, unless the log
    posterior or its gradient is not finite there (the unit gauge of the preference model
    at ``w_raw = 0``, where ``w`` is undefined): then at a point jittered with
    ``random_seed``. A failure the optimiser reports is logged as a warning.
    """
    if "jitter" not in kwargs and "start" not in kwargs:
        # PyMC 6.4 warns unless the choice is explicit
        kwargs["jitter"] = not _finite_start(model)
        if kwargs["jitter"]:
            logger.info("the log posterior is not finite at the initial point: jittering it")
    idata = pm.find_MAP(
        model=model,
        random_seed=random_seed,
        progressbar=progressbar,
        return_inferencedata=True,
        **kwargs,
    )
    if "optimizer_result" in idata.children:
        res = idata["optimizer_result"]
        if "success" in res.data_vars and not bool(res["success"].values):
            logger.warning(
                "find_MAP's optimiser did not report success: %s",
                str(res["message"].values) if "message" in res.data_vars else "(no message)",
            )
    return idata
