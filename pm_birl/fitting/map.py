"""The MAP method of :func:`pm_birl.fit`: :func:`pymc.find_MAP` (L-BFGS-B), one draw."""

from __future__ import annotations

import logging

import numpy as np
import pymc as pm
import xarray as xr

from pm_birl._blas import single_blas_thread

__all__ = ["fit_map"]

logger = logging.getLogger(__name__)


def _finite_start(model: pm.Model) -> bool:
    """Whether the log posterior and its gradient are finite at the model's initial point."""
    logp = model.compile_logp(jacobian=True)
    dlogp = model.compile_dlogp(jacobian=True)
    point = model.initial_point()
    return bool(np.isfinite(logp(point)) and np.all(np.isfinite(dlogp(point))))


class _PathRecorder:
    """An optimiser callback keeping ``w`` after each step, where ``w``'s value variable is
    ``w`` itself (an untransformed prior: normal, laplace); ``ok`` is False otherwise.

    ``find_MAP`` optimises the model's continuous value variables, raveled in order, so
    ``w`` is the slice of the iterate at its offset.
    """

    def __init__(self, model: pm.Model) -> None:
        point = model.initial_point()
        names = [v.name for v in model.continuous_value_vars]
        self.ok = "w" in names
        self.path: list[np.ndarray] = []
        offset = 0
        for name in names:
            size = int(np.size(point[name]))
            if name == "w":
                self.slice = slice(offset, offset + size)
            offset += size

    def __call__(self, x, *args, **kwargs) -> None:
        x = np.asarray(getattr(x, "x", x), dtype=np.float64)
        self.path.append(x[self.slice].copy())


def fit_map(model: pm.Model, random_seed, progressbar: bool, kwargs: dict) -> xr.DataTree:
    """:func:`pymc.find_MAP` from the initial point, jittered where it is not finite.

    Without ``jitter`` or ``start`` in ``kwargs`` (a private copy, passed on to
    ``find_MAP``), the optimiser starts at the model's initial point, unless the log
    posterior or its gradient is not finite there (the unit gauge of the preference model
    at ``w_raw = 0``, where ``w`` is undefined): then at a point jittered with
    ``random_seed``. A failure the optimiser reports is logged as a warning. Where
    ``w`` is optimised untransformed, an ``optimization`` group holds its iterate after
    each step (``w``, dims ``(step, feature)``).
    """
    if "jitter" not in kwargs and "start" not in kwargs:
        # PyMC 6.4 warns unless the choice is explicit
        kwargs["jitter"] = not _finite_start(model)
        if kwargs["jitter"]:
            logger.info("the log posterior is not finite at the initial point: jittering it")
    record = _PathRecorder(model) if "callback" not in kwargs and "vars" not in kwargs else None
    if record is not None and record.ok:
        kwargs["callback"] = record
    with single_blas_thread():  # L-BFGS-B's tiny BLAS calls: see pm_birl._blas
        idata = pm.find_MAP(
            model=model,
            random_seed=random_seed,
            progressbar=progressbar,
            return_inferencedata=True,
            **kwargs,
        )
    if record is not None and record.ok and record.path:
        path = np.stack(record.path)
        idata["optimization"] = xr.DataTree(
            xr.Dataset(
                {"w": (("step", "feature"), path)},
                coords={"step": np.arange(path.shape[0]),
                        "feature": idata["posterior"]["w"].coords[
                            idata["posterior"]["w"].dims[-1]].values},
                attrs={"w": "the optimiser's iterate of w after each step"},
            )
        )  # fmt: skip
    if "optimizer_result" in idata.children:
        res = idata["optimizer_result"]
        if "success" in res.data_vars and not bool(res["success"].values):
            logger.warning(
                "find_MAP's optimiser did not report success: %s",
                str(res["message"].values) if "message" in res.data_vars else "(no message)",
            )
    return idata
