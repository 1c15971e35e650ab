"""One entry point for fitting a pm_birl model: NUTS, PolicyWalk, MAP, ADVI or AVRIL.

:func:`fit` always returns a :class:`FitResult` whose ``idata`` has a ``posterior`` group
with ``w`` (dims ``chain, draw, feature``), so that :mod:`pm_birl.metrics` and
:mod:`pm_birl.plotting` take the result of every method alike. ``docs/fitting.md`` says what
each method returns and how to choose.
"""

from __future__ import annotations

import inspect
import logging
import time

import numpy as np
import pymc as pm
import xarray as xr

from pm_birl.diagnostics import diagnose
from pm_birl.errors import ParameterError
from pm_birl.fitting.result import FitResult

__all__ = ["METHODS", "FitResult", "fit"]

logger = logging.getLogger(__name__)

#: The methods :func:`fit` knows.
METHODS = ("nuts", "policy_walk", "map", "advi", "avril")
#: Methods whose draws form Markov chains, so that :func:`pm_birl.diagnose` applies.
MCMC_METHODS = ("nuts", "policy_walk")

#: Default number of ADVI iterations and of draws from the fitted approximation.
ADVI_N = 20_000
ADVI_DRAWS = 1000


def _check_method(method) -> str:
    if not isinstance(method, str) or method not in METHODS:
        raise ParameterError(f"`method` must be one of {METHODS}, got {method!r}")
    return method


def _free_names(model: pm.Model) -> list[str]:
    return [rv.name for rv in model.free_RVs]


def _seeds(random_seed, n: int) -> list:
    """``n`` independent integer seeds from ``random_seed`` (all None when it is None)."""
    if random_seed is None:
        return [None] * n
    if isinstance(random_seed, bool) or not isinstance(random_seed, int | np.integer):
        raise ParameterError(
            f"`random_seed` must be None or an int >= 0 for this method, got {random_seed!r}"
        )
    if random_seed < 0:
        raise ParameterError(f"`random_seed` must be an int >= 0, got {random_seed!r}")
    states = np.random.SeedSequence(int(random_seed)).spawn(n)
    return [int(s.generate_state(1)[0]) for s in states]


def _mark(idata: xr.DataTree, method: str, *, point: bool) -> xr.DataTree:
    idata["posterior"].attrs["method"] = method
    idata["posterior"].attrs["point_estimate"] = point
    idata.attrs["method"] = method
    return idata


def _log_likelihood(idata: xr.DataTree, model: pm.Model) -> xr.DataTree:
    return pm.compute_log_likelihood(idata, model=model, progressbar=False)


# --- the methods ------------------------------------------------------------------------
def _fit_nuts(model, random_seed, progressbar, kwargs):
    kwargs.setdefault("nuts_sampler", "nutpie")
    kwargs.setdefault("compute_convergence_checks", False)
    return pm.sample(model=model, random_seed=random_seed, progressbar=progressbar, **kwargs)


def _fit_policy_walk(model, random_seed, progressbar, kwargs):
    from pm_birl.fitting.policy_walk import PolicyWalk

    params = inspect.signature(PolicyWalk).parameters
    step_kwargs = {k: kwargs.pop(k) for k in list(kwargs) if k in params and k != "model"}
    kwargs.setdefault("compute_convergence_checks", False)
    with model:
        step = PolicyWalk(model=model, **step_kwargs)
        return pm.sample(step=step, random_seed=random_seed, progressbar=progressbar, **kwargs)


def _finite_start(model: pm.Model) -> bool:
    """Whether the log posterior and its gradient are finite at the model's initial point."""
    logp = model.compile_logp(jacobian=True)
    dlogp = model.compile_dlogp(jacobian=True)
    point = model.initial_point()
    return bool(np.isfinite(logp(point)) and np.all(np.isfinite(dlogp(point))))


def _fit_map(model, random_seed, progressbar, kwargs):
    if "jitter" not in kwargs and "start" not in kwargs:
        # PyMC 6.4 warns unless the choice is explicit. Start at the initial point, unless
        # the posterior or its gradient is not finite there (the unit gauge of the
        # preference model at w_raw = 0, where w is undefined): then at a point jittered
        # with random_seed.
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


def _fit_advi(model, random_seed, progressbar, kwargs):
    n_draws = kwargs.pop("n_draws", ADVI_DRAWS)
    if isinstance(n_draws, bool) or not isinstance(n_draws, int | np.integer) or n_draws < 1:
        raise ParameterError(f"`n_draws` must be an int >= 1, got {n_draws!r}")
    n = kwargs.pop("n", ADVI_N)
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ParameterError(f"`n` (ADVI iterations) must be an int >= 1, got {n!r}")
    fit_seed, draw_seed = _seeds(random_seed, 2)
    approx = pm.fit(
        n=int(n),
        method="advi",
        model=model,
        random_seed=fit_seed,
        progressbar=progressbar,
        **kwargs,
    )
    idata = approx.sample(int(n_draws), random_seed=draw_seed)
    hist = np.asarray(approx.hist, dtype=np.float64)
    idata["optimization"] = xr.DataTree(
        xr.Dataset(
            {"loss": ("step", hist)},
            coords={"step": np.arange(hist.shape[0])},
            attrs={"loss": "negative ELBO (Monte Carlo estimate per step)"},
        )
    )
    return idata


def _fit_avril(model, random_seed, progressbar, kwargs):
    from pm_birl.data.demonstrations import Demonstrations
    from pm_birl.fitting.avril import avril
    from pm_birl.likelihoods.spec import model_spec

    spec = model_spec(model, likelihood="boltzmann")
    for name in ("beta", "prior_scale", "feature_coords"):
        if name in kwargs:
            raise ParameterError(
                f"`{name}` comes from the model with method='avril' (got {name}="
                f"{kwargs[name]!r}); build the model with the value you want"
            )
    if spec.beta is None:
        raise ParameterError(
            "method='avril' needs a fixed rationality: the model has a prior on `beta`; "
            "build it with boltzmann_model(..., beta=<number>)"
        )
    if spec.prior != "normal":
        raise ParameterError(
            f"method='avril' fits a Gaussian q(w) against a N(0, prior_scale^2) prior; the "
            f"model's prior is {spec.prior!r}, expected 'normal'"
        )
    demos = Demonstrations(
        spec.data["demo_state"], spec.data["demo_action"], spec.data["demo_trajectory"]
    )
    result = avril(
        spec.world,
        demos,
        beta=spec.beta,
        prior_scale=spec.prior_scale,
        random_seed=random_seed,
        progressbar=progressbar,
        feature_coords=list(model.coords["feature"]),
        **kwargs,
    )
    return result.idata


_DISPATCH = {
    "nuts": _fit_nuts,
    "policy_walk": _fit_policy_walk,
    "map": _fit_map,
    "advi": _fit_advi,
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
        * ``"nuts"``: :func:`pymc.sample` with ``nuts_sampler="nutpie"`` (unless given)
          and PyMC's own convergence checks off; ``kwargs`` go to ``pm.sample``.
        * ``"policy_walk"``: ``pm.sample(step=PolicyWalk(...))``; the keywords of
          :class:`~pm_birl.fitting.policy_walk.PolicyWalk` in ``kwargs`` (``delta``,
          ``rmax``, ``n_steps``, ...) go to it, the rest to ``pm.sample``.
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
        ``pm.Model``, a model without the weight variable ``w``, and the methods' own
        input errors.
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
    start = time.perf_counter()
    idata = _DISPATCH[method](model, random_seed, progressbar, dict(kwargs))
    idata = _mark(idata, method, point=method == "map")
    if log_likelihood:
        idata = _log_likelihood(idata, model)
    diagnosis = None
    if method in MCMC_METHODS:
        names = [n for n in _free_names(model) if n in idata["posterior"].data_vars]
        diagnosis = diagnose(idata, var_names=names)
    seconds = time.perf_counter() - start
    idata["posterior"].attrs["fit_seconds"] = seconds
    logger.info("fit(method=%r) in %.2f s", method, seconds)
    return FitResult(idata=idata, diagnosis=diagnosis, method=method, seconds=seconds)
