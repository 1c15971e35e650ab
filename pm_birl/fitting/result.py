"""What every way of fitting returns: :class:`FitResult`, a DataTree and its diagnosis."""

from __future__ import annotations

from collections.abc import Mapping
from os import PathLike
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import xarray as xr

from pm_birl.diagnostics import Diagnosis
from pm_birl.errors import ParameterError
from pm_birl.fitting import io as _io

__all__ = ["FitResult", "as_datatree", "load"]

#: What :func:`as_datatree` accepts, for error messages.
ACCEPTED_RESULTS = (
    "a pm_birl.FitResult (from pm_birl.fit or pm_birl.load), an xarray.DataTree (from "
    "pymc.sample, or loaded with xarray.open_datatree / arviz.from_netcdf) or an object "
    "whose `.idata` is one (e.g. pm_birl.TrajectoryFit)"
)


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
    config : dict or None
        What produced the result, when known: ``pm-birl fit CARD`` records the card's path
        and its experiment settings (``{"card": ..., "experiment": {...}}``); None for a
        plain :func:`fit` call. JSON-ready values only (it is saved as JSON).
    version : str or None
        The pm_birl version that made the result: None for a result of this session
        (:meth:`save` writes ``pm_birl.__version__``), the saving version for a loaded
        one (``"unknown"`` for a bare DataTree file, see :mod:`pm_birl.fitting.io`).
    """

    idata: xr.DataTree
    diagnosis: Diagnosis | None
    method: str
    seconds: float
    config: Mapping[str, Any] | None = None
    version: str | None = None

    @property
    def point_estimate(self) -> bool:
        """True when the posterior is a single point (MAP)."""
        return bool(self.idata["posterior"].attrs.get("point_estimate", False))

    def w_mean(self, var_name: str = "w") -> np.ndarray:
        """Posterior mean of ``var_name`` over chains and draws, shape ``(K,)``."""
        return self.idata["posterior"][var_name].mean(("chain", "draw")).values

    def save(self, path: str | PathLike[str]) -> Path:
        """Write the result to one netCDF file (HDF5, through h5netcdf); :func:`load`
        reads it back.

        Every group of :attr:`idata` is kept (``posterior``, ``log_likelihood``,
        ``sample_stats``, ...), with the diagnosis, method, seconds, :attr:`config` and the
        pm_birl version in the root attributes; see :mod:`pm_birl.fitting.io` for the
        layout and its format versions. The file is a plain DataTree to xarray and ArviZ
        (``xarray.open_datatree(path)``).

        Parameters
        ----------
        path : str or path-like
            The file (by convention ``.nc``); its directory must exist. An existing file is
            replaced (written next to it first, then renamed).

        Returns
        -------
        pathlib.Path
            ``path``.

        Raises
        ------
        ParameterError
            If :attr:`idata` has no ``posterior`` group, :attr:`config` or an attribute
            is not JSON-serialisable, or the directory of ``path`` does not exist.
        """
        return _io.write(
            path,
            self.idata,
            method=self.method,
            seconds=self.seconds,
            diagnosis=self.diagnosis,
            config=self.config,
            version=self.version,
        )


def as_datatree(result: Any, *, arg: str = "result") -> xr.DataTree:
    """The :class:`xarray.DataTree` of any fit result, for every function that takes one.

    Parameters
    ----------
    result : FitResult, xarray.DataTree, or an object with an ``idata`` DataTree
        A :class:`FitResult` (fresh from :func:`pm_birl.fit` or from :func:`pm_birl.load`),
        a DataTree (:func:`pymc.sample` in PyMC 6, or one read back with
        :func:`xarray.open_datatree`), or anything whose ``idata`` attribute is a DataTree
        (:class:`~pm_birl.fitting.trajectory.TrajectoryFit`).
    arg : str, default "result"
        The caller's argument name, used in the error message.

    Returns
    -------
    xarray.DataTree
        The result's DataTree itself (not a copy).

    Raises
    ------
    ParameterError
        If ``result`` is none of the accepted forms; the message names ``arg``, the type
        received and the accepted forms (never the value's repr, which can be kilobytes).
    """
    if isinstance(result, xr.DataTree):
        return result
    if isinstance(result, FitResult):
        idata = result.idata
    else:
        idata = getattr(result, "idata", None)
    if isinstance(idata, xr.DataTree):
        return idata
    got = type(result).__module__ + "." + type(result).__qualname__
    if isinstance(result, xr.Dataset | xr.DataArray):
        got += " (a single group: pass the whole DataTree)"
    raise ParameterError(f"`{arg}` must be {ACCEPTED_RESULTS}; got {got}")


def load(path: str | PathLike[str]) -> FitResult:
    """Read a result written by :meth:`FitResult.save`, by this or an earlier pm_birl.

    Parameters
    ----------
    path : str or path-like
        A file written by :meth:`FitResult.save`, or a fit's DataTree written as it is
        with ``idata.to_netcdf(path, engine="h5netcdf")`` (format 0: its diagnosis is
        recomputed, see :mod:`pm_birl.fitting.io`).

    Returns
    -------
    FitResult
        With the saved :attr:`~FitResult.idata` (every group, in memory; the file is
        closed), ``diagnosis``, ``method``, ``seconds``, ``config`` and ``version`` (the
        pm_birl that saved it). It plots, scores (:mod:`pm_birl.metrics`) and compares
        (``az.loo``, ``az.compare``) like a fresh result.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    pm_birl.fitting.io.ResultFormatError
        (a :class:`ParameterError`) if the file is not netCDF, holds no ``posterior``
        group, or was written in a newer or unknown format version.
    """
    return FitResult(**_io.read(path))
