"""One entry point for fitting a pm_birl model: NUTS, PolicyWalk, MAP, ADVI or AVRIL.

This module only checks the common arguments and dispatches: each method's body lives in its
own module (:mod:`~pm_birl.fitting.mcmc`, :mod:`~pm_birl.fitting.map`,
:mod:`~pm_birl.fitting.advi`, :mod:`~pm_birl.fitting.avril`).

:func:`fit` always returns a :class:`FitResult` whose ``idata`` has a ``posterior`` group
with ``w`` (dims ``chain, draw, feature``), so that :mod:`pm_birl.metrics` and
:mod:`pm_birl.plotting` take the result of every method alike. ``docs/fitting.md`` says what
each method returns and how to choose.
"""

from __future__ import annotations

import logging
import time

import pymc as pm
import xarray as xr

from pm_birl._validation import check_int
from pm_birl.diagnostics import diagnose
from pm_birl.errors import ParameterError
from pm_birl.fitting.advi import ADVI_DRAWS, ADVI_N, fit_advi
from pm_birl.fitting.map import fit_map
from pm_birl.fitting.mcmc import fit_nuts, fit_policy_walk
from pm_birl.fitting.result import FitResult

__all__ = ["ADVI_DRAWS", "ADVI_N", "METHODS", "FitResult", "fit"]

logger = logging.getLogger(__name__)

#: The methods :func:`fit` knows.
METHODS = ("nuts", "policy_walk", "map", "advi", "avril")
#: Methods whose draws form Markov chains, so that :func:`pm_birl.diagnose` applies.
MCMC_METHODS = ("nuts", "policy_walk")


def _method_key(name: str) -> str:
    return "".join(ch for ch in name.casefold() if ch not in "_- ")


#: Method names as :func:`fit` compares them: case, ``_``, ``-`` and spaces ignored.
_METHOD_KEYS = {_method_key(m): m for m in METHODS}


def _check_method(method) -> str:
    """The canonical name of ``method``: case-insensitive, and ``_``, ``-`` or spaces
    between words are ignored ("NUTS", "PolicyWalk", "policy-walk" all work)."""
    if isinstance(method, str) and _method_key(method) in _METHOD_KEYS:
        return _METHOD_KEYS[_method_key(method)]
    raise ParameterError(
        f"`method` must be one of {METHODS} (any case; '_', '-' or spaces between words "
        f"are ignored), got {method!r}"
    )


#: The sampler counts of the MCMC methods and the least value each may take.
_MCMC_COUNTS = {"draws": 1, "tune": 0, "chains": 1, "cores": 1}


def _check_mcmc_counts(kwargs: dict) -> None:
    """Refuse a ``draws``, ``tune``, ``chains`` or ``cores`` that is not an int in range,
    before anything is compiled (``draws=0`` would otherwise fail after sampling)."""
    for name, lower in _MCMC_COUNTS.items():
        if name in kwargs and not (name == "cores" and kwargs[name] is None):
            check_int(name, kwargs[name], lower=lower)


def _mark(idata: xr.DataTree, method: str, *, point: bool) -> xr.DataTree:
    idata["posterior"].attrs["method"] = method
    idata["posterior"].attrs["point_estimate"] = point
    idata.attrs["method"] = method
    return idata


def _fit_avril(model, random_seed, progressbar, kwargs):
    from pm_birl.fitting.avril.fit import fit_model  # AVRIL's PyTensor loss, on first use

    return fit_model(model, random_seed, progressbar, kwargs)


#: Method -> ``body(model, random_seed, progressbar, kwargs) -> DataTree``; ``kwargs`` is a
#: private copy the body may consume.
_DISPATCH = {
    "nuts": fit_nuts,
    "policy_walk": fit_policy_walk,
    "map": fit_map,
    "advi": fit_advi,
    "avril": _fit_avril,
}


def fit(
    model: pm.Model,
    *,
    method: str = "nuts",
    random_seed=None,
    progressbar: bool = False,
    log_likelihood: bool = True,
    **kwargs,
) -> FitResult:
    """Fit a pm_birl model by one of :data:`METHODS` and return a :class:`FitResult`.

    Parameters
    ----------
    model : pm.Model
        A model from a pm_birl builder (``boltzmann_model``, ``preference_model``, ...).
        ``"avril"`` needs a Boltzmann model and ``"policy_walk"`` a Boltzmann or
        trajectory-sample model (they read its :class:`~pm_birl.likelihoods.spec.ModelSpec`).
    method : {"nuts", "policy_walk", "map", "advi", "avril"}, default "nuts"
        Case-insensitive, and ``_``, ``-`` or spaces between words are ignored
        (``"NUTS"``, ``"PolicyWalk"`` and ``"policy-walk"`` work); the result records the
        canonical name.

        * ``"nuts"``: nutpie on :func:`~pm_birl.fitting.compile_nutpie.compile_nutpie`'s
          disk-cached compile (about a second after the first compile of a graph, in any
          process), with the seed ``pm.sample`` would give nutpie, so the draws equal
          ``pm.sample(..., nuts_sampler="nutpie")``'s. It takes ``draws``, ``tune``,
          ``chains``, ``cores``, ``nuts`` (a dict of nutpie settings), ``target_accept``,
          ``var_names``, ``initvals`` and ``discard_tuned_samples``; defaults 4 chains x
          (1000 + 1000), ``nuts={"adaptation": "low_rank"}`` and ``target_accept=0.97``
          (:data:`~pm_birl.fitting.mcmc.NUTS_DEFAULTS`, which says why). Another ``nuts_sampler``
          (``"pymc"``, ...) goes to :func:`pymc.sample` with ``kwargs`` as they are.
        * ``"policy_walk"``: ``pm.sample(step=PolicyWalk(...))``; the keywords of
          :class:`~pm_birl.fitting.policy_walk.PolicyWalk` in ``kwargs`` (``delta``,
          ``rmax``, ``n_steps``, ...) go to it, the rest to ``pm.sample``, with
          :data:`~pm_birl.fitting.mcmc.POLICY_WALK_DEFAULTS` (4 chains, and draws enough
          for R-hat < 1.01 on the standard task). Without ``rmax`` the lattice box is
          derived from the prior: a uniform prior's own box, 5 scales of a normal prior,
          15 of a Laplace prior
          (:data:`~pm_birl.fitting.policy_walk.step.RMAX_PRIOR_SCALES`); draws on the
          box's edge are logged (a warning above 0.1% of them).
        * ``"map"``: :func:`pymc.find_MAP` (L-BFGS-B) from the initial point, or from a point
          jittered with ``random_seed`` where the log posterior or its gradient is not
          finite there (e.g. ``normalize="unit"`` at ``w_raw = 0``; ``jitter=`` overrides);
          one draw, ``posterior.attrs["point_estimate"] = True``.
        * ``"advi"``: ``pm.fit(n, method="advi")`` (``n`` default :data:`ADVI_N`) then
          ``approx.sample(n_draws)`` (``n_draws`` default :data:`ADVI_DRAWS`); other
          ``kwargs`` go to ``pm.fit``.
        * ``"avril"``: :func:`pm_birl.fitting.avril.avril` on the world, demonstrations,
          ``beta`` and ``prior_scale`` the model was built from; ``kwargs`` go to it
          (``reward``, ``lam``, ``n_steps``, ``learning_rate``, ``n_draws``, ``td_pairs``).
    random_seed : int, optional
        Seed of the sampler, optimiser jitter or draws.
    progressbar : bool, default False
    log_likelihood : bool, default True
        Add the ``log_likelihood`` group (:func:`pymc.compute_log_likelihood`) for
        ``az.loo`` / ``az.compare``; for AVRIL it evaluates the model's Boltzmann likelihood
        (with the planner) at its draws.
    **kwargs
        Passed on to the method, as above.

    Returns
    -------
    FitResult
        See :class:`FitResult`; ``diagnosis`` is :func:`pm_birl.diagnose` of the free
        variables for ``"nuts"`` and ``"policy_walk"`` and None otherwise.

    Raises
    ------
    ParameterError
        For an unknown ``method`` (the valid ones are listed), a ``model`` that is not a
        ``pm.Model``, a model without the weight variable ``w``, for ``"nuts"`` and
        ``"policy_walk"`` a ``draws``, ``chains`` or ``cores`` that is not an int >= 1 or
        a ``tune`` that is not an int >= 0, for ``"nuts"`` with nutpie a keyword it does
        not take (all checked before compiling), and the methods' own input errors.
    """
    method = _check_method(method)
    if not isinstance(model, pm.Model):
        raise ParameterError(
            f"`model` must be a pm.Model from a pm_birl builder, got {type(model).__name__}"
        )
    if "w" not in model.named_vars:
        raise ParameterError(
            f"`model` has no variable 'w' (variables: {sorted(model.named_vars)}); "
            "fit needs the reward weights 'w' with dims 'feature'"
        )
    if not isinstance(progressbar, bool):
        raise ParameterError(f"`progressbar` must be True or False, got {progressbar!r}")
    if method in MCMC_METHODS:
        _check_mcmc_counts(kwargs)
    start = time.perf_counter()
    idata = _DISPATCH[method](model, random_seed, progressbar, dict(kwargs))
    idata = _mark(idata, method, point=method == "map")
    if log_likelihood:
        idata = pm.compute_log_likelihood(idata, model=model, progressbar=False)
    diagnosis = None
    if method in MCMC_METHODS:
        names = [rv.name for rv in model.free_RVs if rv.name in idata["posterior"].data_vars]
        diagnosis = diagnose(idata, var_names=names)
    seconds = time.perf_counter() - start
    idata["posterior"].attrs["fit_seconds"] = seconds
    logger.info("fit(method=%r) in %.2f s", method, seconds)
    return FitResult(idata=idata, diagnosis=diagnosis, method=method, seconds=seconds)
