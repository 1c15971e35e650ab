"""The MCMC methods of :func:`pm_birl.fit`, both through :func:`pymc.sample`: NUTS (nutpie by
default) and :class:`~pm_birl.fitting.policy_walk.PolicyWalk`."""

from __future__ import annotations

import inspect

import pymc as pm
import xarray as xr

__all__ = ["fit_nuts", "fit_policy_walk"]


def fit_nuts(model: pm.Model, random_seed, progressbar: bool, kwargs: dict) -> xr.DataTree:
    """``pm.sample`` with ``nuts_sampler="nutpie"`` and the convergence checks off (unless given).

    ``kwargs`` (a private copy) go to :func:`pymc.sample`.
    """
    kwargs.setdefault("nuts_sampler", "nutpie")
    kwargs.setdefault("compute_convergence_checks", False)
    return pm.sample(model=model, random_seed=random_seed, progressbar=progressbar, **kwargs)


def fit_policy_walk(model: pm.Model, random_seed, progressbar: bool, kwargs: dict) -> xr.DataTree:
    """``pm.sample(step=PolicyWalk(...))``.

    The keywords of :class:`~pm_birl.fitting.policy_walk.PolicyWalk` in ``kwargs`` (a
    private copy: ``delta``, ``rmax``, ``n_steps``, ...) go to the step, the rest to
    :func:`pymc.sample`.
    """
    from pm_birl.fitting.policy_walk import PolicyWalk

    params = inspect.signature(PolicyWalk).parameters
    step_kwargs = {k: kwargs.pop(k) for k in list(kwargs) if k in params and k != "model"}
    kwargs.setdefault("compute_convergence_checks", False)
    with model:
        step = PolicyWalk(model=model, **step_kwargs)
        return pm.sample(step=step, random_seed=random_seed, progressbar=progressbar, **kwargs)
