"""What every way of fitting returns: :class:`FitResult`, a DataTree and its diagnosis."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import xarray as xr

from pm_birl.diagnostics import Diagnosis

__all__ = ["FitResult"]


class FitResult(NamedTuple):
    """What :func:`fit` (and :func:`pm_birl.fitting.avril.avril`) return.

    Attributes
    ----------
    idata : xarray.DataTree
        ``posterior`` with ``w`` (dims ``chain, draw, feature``) and the model's other free
        variables; ``posterior.attrs["method"]`` and ``posterior.attrs["point_estimate"]``
        (True only for MAP, a single draw ``chain=1, draw=1``); ``log_likelihood`` where a
        model is given (every method through :func:`fit`); ``idata.attrs["method"]``.
        Method-specific groups: ``sample_stats`` (MCMC), ``optimizer_result`` (MAP),
        ``optimization`` with the ``loss`` trace (ADVI: negative ELBO; AVRIL: its loss),
        ``variational`` (AVRIL's fitted parameters).
    diagnosis : Diagnosis or None
        :func:`pm_birl.diagnose` of the free variables for the MCMC methods (``"nuts"``,
        ``"policy_walk"``). **None** for ``"map"``, ``"advi"`` and ``"avril"``: a point or
        independent draws from a fitted approximation have no chain to converge, so R-hat,
        ESS and divergences do not apply; the optimiser's convergence is in
        ``optimizer_result`` (MAP) or the ``optimization`` loss trace.
    method : str
        One of :data:`METHODS`.
    seconds : float
        Wall-clock seconds of the whole call (compilation, fitting, log-likelihood).
    """

    idata: xr.DataTree
    diagnosis: Diagnosis | None
    method: str
    seconds: float

    @property
    def point_estimate(self) -> bool:
        """True when the posterior is a single point (MAP)."""
        return bool(self.idata["posterior"].attrs.get("point_estimate", False))

    def w_mean(self, var_name: str = "w") -> np.ndarray:
        """Posterior mean of ``var_name`` over chains and draws, shape ``(K,)``."""
        return self.idata["posterior"][var_name].mean(("chain", "draw")).values
