"""The MCMC methods of :func:`pm_birl.fit`: NUTS (nutpie, compiled through
:func:`~pm_birl.fitting.compile_nutpie.compile_nutpie`, or any sampler of :func:`pymc.sample`)
and :class:`~pm_birl.fitting.policy_walk.PolicyWalk` (through :func:`pymc.sample`)."""

from __future__ import annotations

import inspect
import logging
import time

import numpy as np
import pymc as pm
import xarray as xr

from pm_birl.errors import ParameterError

__all__ = [
    "NUTS_DEFAULTS",
    "NUTS_OPTIONS",
    "POLICY_WALK_DEFAULTS",
    "fit_nuts",
    "fit_policy_walk",
]

logger = logging.getLogger(__name__)

#: The defaults of ``fit(method="nuts")``: 4 chains (R-hat needs several); the low-rank
#: mass matrix, which the one-hot and correlated features of these models need (the
#: diagonal one adapts poorly to a posterior that is flat along the constant direction);
#: and ``target_accept = 0.97``: the Boltzmann log-likelihood bends sharply where a
#: demonstrated action stops being optimal (a softmax of ``beta * Q*`` whose slope jumps by
#: ``beta`` times the change of successor features, summed over every state whose policy
#: switches at once, many with few one-hot features at full coverage), and the step size
#: nutpie adapts at 0.8 (nutpie's default) overshoots those bends: on a 6x6 grid with 3
#: features at full coverage 6 of 8 seeds diverged (1 to 9 transitions of 4000) at 0.8,
#: 2 of 16 at 0.9, 4 of 24 at 0.95 and 0 of 32 at 0.97 (about twice the gradient
#: evaluations of 0.8; docs/fitting.md).
NUTS_DEFAULTS = {
    "draws": 1000,
    "tune": 1000,
    "chains": 4,
    "adaptation": "low_rank",
    "target_accept": 0.97,
}

#: The keywords ``fit(method="nuts")`` takes with nutpie (the default ``nuts_sampler``):
#: ``nuts`` is a dict of nutpie settings (``adaptation``, ``target_accept``, ``maxdepth``,
#: ...), as for ``pm.sample(nuts={...})``.
NUTS_OPTIONS = (
    "draws",
    "tune",
    "chains",
    "cores",
    "nuts",
    "target_accept",
    "var_names",
    "initvals",
    "discard_tuned_samples",
    "compute_convergence_checks",
    "nuts_sampler",
)


def _check_options(kwargs: dict) -> None:
    unknown = sorted(set(kwargs) - set(NUTS_OPTIONS))
    if unknown:
        raise ParameterError(
            f"fit(method='nuts') got unknown keyword(s) {unknown}; it takes {list(NUTS_OPTIONS)} "
            "(nutpie settings go in nuts={...}; pass nuts_sampler='pymc' for pm.sample's own "
            "keywords)"
        )
    nuts = kwargs.get("nuts", {})
    if not isinstance(nuts, dict):
        raise ParameterError(f"`nuts` must be a dict of nutpie settings, got {nuts!r}")
    initvals = kwargs.get("initvals")
    if initvals is not None and not isinstance(initvals, dict):
        raise ParameterError(
            f"`initvals` must be one dict of initial values for every chain, got "
            f"{type(initvals).__name__}"
        )


def _nutpie_seed(random_seed, chains: int) -> int:
    """The seed ``pm.sample`` hands nutpie for ``random_seed``, so both draw alike."""
    from pymc.util import get_random_generator

    rngs = get_random_generator(random_seed).spawn(chains)
    return int(rngs[0].integers(2**30))


def fit_nuts(model: pm.Model, random_seed, progressbar: bool, kwargs: dict) -> xr.DataTree:
    """NUTS: nutpie on :func:`compile_nutpie`'s disk-cached compile, or ``pm.sample``.

    With ``nuts_sampler`` unset or ``"nutpie"`` the model is compiled by
    :func:`~pm_birl.fitting.compile_nutpie.compile_nutpie` (about a second after the first
    compile of a graph, in any process) and sampled by :func:`nutpie.sample` with the seed
    ``pm.sample`` would give it, so the draws equal ``pm.sample(..., nuts_sampler="nutpie")``'s
    for the same ``random_seed`` (tested); only the keywords of :data:`NUTS_OPTIONS` are
    taken, checked before compiling. Any other ``nuts_sampler`` goes to :func:`pymc.sample`
    with ``kwargs`` as they are. Defaults: :data:`NUTS_DEFAULTS`.
    """
    sampler = kwargs.get("nuts_sampler", "nutpie")
    if sampler != "nutpie":
        kwargs.setdefault("compute_convergence_checks", False)
        kwargs.setdefault("chains", NUTS_DEFAULTS["chains"])
        return pm.sample(model=model, random_seed=random_seed, progressbar=progressbar, **kwargs)
    _check_options(kwargs)
    import nutpie
    from pymc.backends.arviz import patch_nutpie_idata

    from pm_birl.fitting.compile_nutpie import compile_nutpie

    draws = kwargs.get("draws", NUTS_DEFAULTS["draws"])
    tune = max(kwargs.get("tune", NUTS_DEFAULTS["tune"]), 1)  # nuts-rs needs one tuning step
    chains = kwargs.get("chains", NUTS_DEFAULTS["chains"])
    settings = {
        "adaptation": NUTS_DEFAULTS["adaptation"],
        "target_accept": NUTS_DEFAULTS["target_accept"],
        **kwargs.get("nuts", {}),
    }
    if "target_accept" in kwargs:
        settings["target_accept"] = kwargs["target_accept"]
    if "max_treedepth" in settings:
        settings["maxdepth"] = settings.pop("max_treedepth")
    compiled = compile_nutpie(
        model, var_names=kwargs.get("var_names"), initial_points=kwargs.get("initvals")
    )
    start = time.time()
    idata = nutpie.sample(
        compiled,
        draws=draws,
        tune=tune,
        chains=chains,
        cores=kwargs.get("cores"),
        seed=_nutpie_seed(random_seed, chains),
        save_warmup=not kwargs.get("discard_tuned_samples", True),
        progress_bar=progressbar,
        **settings,
    )
    patch_nutpie_idata(idata, model, sampling_time=time.time() - start)
    return idata


#: The sampler defaults of ``fit(method="policy_walk")``: 4 chains of 500 tuning and 5000
#: recorded draws, each draw 50 walk iterations (PolicyWalk's own ``n_steps``) on its
#: ``delta = 0.1`` lattice: 2.5e5 iterations per chain. A lattice walk mixes slowly: on
#: the standard 8x8 task at 50% coverage (N(0, 1) prior) these gave R-hat 1.007 and bulk
#: ESS 595, where 2 chains, or ``delta = 0.05`` with as many draws (R-hat 1.03, ESS 222),
#: fail (docs/policy_walk.md).
POLICY_WALK_DEFAULTS = {"draws": 5000, "tune": 500, "chains": 4}

#: Fraction of the draws on the edge of the lattice box above which the walk warns that
#: the box truncates the posterior.
BOX_EDGE_FRACTION = 1e-3


def _at_the_box(idata: xr.DataTree, step) -> float:
    """Fraction of the draws with some weight on the edge of the box ``[-rmax, rmax]^K``."""
    w = np.asarray(idata["posterior"]["w"].values)
    edge = step.nmax * step.delta * (1.0 - 1e-9)
    return float(np.mean(np.any(np.abs(w) >= edge, axis=-1)))


def fit_policy_walk(model: pm.Model, random_seed, progressbar: bool, kwargs: dict) -> xr.DataTree:
    """``pm.sample(step=PolicyWalk(...))``.

    The keywords of :class:`~pm_birl.fitting.policy_walk.PolicyWalk` in ``kwargs`` (a
    private copy: ``delta``, ``rmax``, ``n_steps``, ...) go to the step, the rest to
    :func:`pymc.sample`, with :data:`POLICY_WALK_DEFAULTS` for ``draws``, ``tune`` and
    ``chains``. ``rmax`` defaults to a box derived from the prior
    (:data:`~pm_birl.fitting.policy_walk.step.RMAX_PRIOR_SCALES`); with a normal or
    Laplace prior, more than :data:`BOX_EDGE_FRACTION` of the draws on the box's edge is
    logged as a warning (the walk then samples the posterior truncated to the box: raise
    ``rmax``), fewer at info level.
    """
    from pm_birl.fitting.policy_walk import PolicyWalk

    params = inspect.signature(PolicyWalk).parameters
    step_kwargs = {k: kwargs.pop(k) for k in list(kwargs) if k in params and k != "model"}
    kwargs.setdefault("compute_convergence_checks", False)
    for name, value in POLICY_WALK_DEFAULTS.items():
        kwargs.setdefault(name, value)
    with model:
        step = PolicyWalk(model=model, **step_kwargs)
        idata = pm.sample(step=step, random_seed=random_seed, progressbar=progressbar, **kwargs)
    # a uniform prior's box is its support (the walk never reaches its edge): no truncation
    edge = _at_the_box(idata, step) if step.prior != "uniform" else 0.0
    if edge:
        log = logger.warning if edge > BOX_EDGE_FRACTION else logger.info
        log(
            "PolicyWalk: %.2g of the draws lie on the edge of the lattice box [-%g, %g]^K "
            "(rmax = %g, from the %s prior unless given)%s",
            edge,
            step.rmax,
            step.rmax,
            step.rmax,
            step.prior,
            ": the draws are of the posterior truncated to the box; pass a larger `rmax`"
            if edge > BOX_EDGE_FRACTION
            else "",
        )
    return idata
