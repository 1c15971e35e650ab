"""Compare fits of different likelihoods on one common held-out predictive.

``az.compare`` of each fit's own ``log_likelihood`` group (PSIS-LOO) ranks models only when
they observe the *same* data: a B-REX fit observes preferences, a BIRL fit state-action
pairs, a trajectory-sample fit expert trajectories against generated ones, so their
log-likelihoods are densities of different things and their elpd's cannot be compared.
:func:`compare` scores every fit on one predictive they all define: the probability of
held-out demonstrations under the Boltzmann policy of each posterior draw ``w_d``,

.. math:: \\log p(a \\mid s, w_d) = \\beta Q^*(s, a; w_d)
          - \\log \\sum_{b \\in A(s)} \\exp(\\beta Q^*(s, b; w_d)),

at one **fixed** ``beta`` for every fit, and returns ``az.compare``'s table of the
held-out elpd's. For held-out data the elpd of an observation is the plain log
posterior-predictive density, ``log mean_d p(y_i | w_d)``: no leave-one-out and no
Pareto smoothing, because the observation was never in the fit. A point estimate (MAP,
one draw) gets the log density at its point, a plug-in that ignores posterior
uncertainty; the table says which fits that is. ``docs/fitting.md`` ("Comparing fits")
says when LOO is meaningful, when only held-out scoring is, and why ``beta`` is fixed.

No Python runs per draw or per pair: the optimal policy of every draw comes from one
compiled call (:func:`pm_birl.planning.policy_values`, each draw warm-started from the
previous one's policy), the successor features of each *distinct* policy are solved once,
and ``Q*`` at the held-out states and its log-softmax are batched array products.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd
import xarray as xr
from arviz_stats import ELPDData
from scipy.special import logsumexp

from pm_birl import planning
from pm_birl._validation import check_positive, is_int
from pm_birl.data.demonstrations import Demonstrations
from pm_birl.errors import DemonstrationError, ParameterError
from pm_birl.fitting.result import as_datatree
from pm_birl.mdp import CompiledMDP
from pm_birl.metrics.posterior import _posterior_draws

__all__ = ["HeldOutELPD", "compare", "held_out_elpd", "held_out_log_likelihood"]

logger = logging.getLogger(__name__)

#: The observation units of the held-out predictive.
BY = ("trajectory", "pair")
#: ``az.compare``'s weighting methods (case-insensitive there and here).
WEIGHT_METHODS = ("stacking", "bb-pseudo-bma", "pseudo-bma")
#: The world arrays a fit's ``constant_data`` may hold (every planner-based model
#: registers them, :func:`pm_birl.likelihoods.boltzmann.world_data`), and the
#: :class:`CompiledMDP` attribute each must equal.
_WORLD_DATA = {
    "features": "features",
    "action_mask": "action_mask",
    "terminal": "terminal",
    "transition_indptr": "indptr",
    "transition_indices": "indices",
    "transition_probs": "probs",
}
#: The name of the held-out log-likelihood variable and of its observation dim.
VAR_NAME = "held_out"
OBS_DIM = "held_out_obs"


class HeldOutELPD(ELPDData):
    """A held-out elpd in ArviZ's container, so that ``az.compare`` takes it precomputed.

    ``kind`` is ``"held_out"`` (printed as ``elpd_held_out``). ``elpd_i[i]`` is
    ``log mean_d p(y_i | w_d)`` for held-out observation ``i``; ``elpd`` their sum and
    ``se = sqrt(n * var(elpd_i))`` (the standard error ArviZ gives a sum of pointwise
    elpd's). ``p`` is NaN: an effective number of parameters is a LOO/WAIC quantity and
    has no meaning for data that were not fitted. ``pareto_k`` and ``good_k`` are None (no
    importance sampling).
    """

    _kind = "held_out"


# --- the predictive ---------------------------------------------------------------------
#: Entries of ``psi`` per block of draws in the ``Q*`` product (bounds memory to ~16 MB).
_BLOCK_ENTRIES = 2**21


def _pair_log_probs(mdp: CompiledMDP, W: np.ndarray, beta: float, states, actions) -> np.ndarray:
    """``out[d, i] = log softmax_b(beta Q*(s_i, b; W[d]))[a_i]`` over the available ``b``.

    The optimal policy of every draw comes from one compiled call
    (:func:`pm_birl.planning.policy_values`, warm-started draw to draw); the successor
    features ``psi`` of each *distinct* policy are solved once
    (:func:`pm_birl.planning.successor_features`), and ``Q*(s, ., w_d) = psi[s] @ w_d`` at
    the held-out states is one batched product.
    """
    _, policies, _ = planning.policy_values(mdp, W, np.zeros(mdp.n_features))
    unique, inverse = np.unique(policies, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    cells, cell_of = np.unique(states, return_inverse=True)
    psi = np.stack([planning.successor_features(mdp, pi)[cells] for pi in unique])  # (U,C,A,K)
    mask = mdp.action_mask[cells]  # (C, A)
    out = np.empty((W.shape[0], states.shape[0]))
    block = max(1, _BLOCK_ENTRIES // psi[0].size)
    for lo in range(0, W.shape[0], block):
        hi = min(lo + block, W.shape[0])
        z = beta * np.einsum("dcak,dk->dca", psi[inverse[lo:hi]], W[lo:hi])
        z = np.where(mask, z, -np.inf)
        log_p = z - logsumexp(z, axis=2, keepdims=True)
        out[lo:hi] = log_p[:, cell_of, actions]
    logger.debug("held-out Q*: %d draws, %d distinct policies", W.shape[0], unique.shape[0])
    return out


# --- validation -------------------------------------------------------------------------
def _type_name(value) -> str:
    return type(value).__module__ + "." + type(value).__qualname__


def _check_held_out(mdp: CompiledMDP, held_out) -> Demonstrations:
    if not isinstance(held_out, Demonstrations):
        raise DemonstrationError(
            "`held_out` must be pm_birl.Demonstrations (held-out state-action pairs with "
            f"trajectory ids, e.g. from pm_birl.demonstrate or Demonstrations.from_dataframe), "
            f"got {_type_name(held_out)}"
        )
    return held_out.check(mdp)


def _check_choice(name: str, value, choices: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value.lower() not in choices:
        raise ParameterError(f"`{name}` must be one of {choices}, got {value!r}")
    return value.lower()


def _check_world_data(tree: xr.DataTree, mdp: CompiledMDP, arg: str) -> None:
    """Refuse a fit whose ``constant_data`` holds world arrays unlike ``mdp``'s."""
    if "constant_data" not in tree.children:
        return
    data = tree["constant_data"].to_dataset()
    for name, attr in _WORLD_DATA.items():
        if name not in data.data_vars:
            continue
        have = np.asarray(data[name].values)
        want = np.asarray(getattr(mdp, attr))
        same = have.shape == want.shape and (
            np.allclose(have, want, rtol=1e-12, atol=0.0)
            if np.issubdtype(want.dtype, np.floating)
            else np.array_equal(have, want)
        )
        if not same:
            raise ParameterError(
                f"`{arg}` was fitted on a different world: its constant_data[{name!r}] "
                f"(shape {have.shape}) differs from `world`'s (shape {want.shape}); every "
                "result must be a fit on the world the held-out data are scored in"
            )


def _weight_draws(result, mdp: CompiledMDP, var_name: str, arg: str):
    """``(tree, draws (n, K), (chains, draws))`` of one result, checked against ``mdp``."""
    tree = as_datatree(result, arg=arg)
    post = tree["posterior"] if "posterior" in tree.children else None
    if post is not None and var_name in post.data_vars:
        da = post[var_name]
        feature_dims = [d for d in da.dims if d not in ("chain", "draw")]
        if len(feature_dims) == 1:
            k = da.sizes[feature_dims[0]]
            if k != mdp.n_features:
                raise ParameterError(
                    f"`{arg}` has {k} features (posterior {var_name!r} of shape {da.shape}) "
                    f"but `world` has {mdp.n_features} ({list(mdp.feature_names)}): every "
                    "result must be a fit on the world the held-out data are scored in"
                )
            if feature_dims[0] == "feature" and "feature" in da.coords:
                names = [str(v) for v in da["feature"].values]
                if names != [str(v) for v in mdp.feature_names]:
                    raise ParameterError(
                        f"`{arg}` was fitted on a different world: its features are {names}, "
                        f"`world`'s are {list(mdp.feature_names)}"
                    )
    draws = _posterior_draws(tree, var_name, mdp.n_features, arg=arg)
    _check_world_data(tree, mdp, arg)
    da = tree["posterior"][var_name]
    return tree, draws, (da.sizes["chain"], da.sizes["draw"])


# --- the held-out log-likelihood --------------------------------------------------------
def _pointwise(mdp: CompiledMDP, draws: np.ndarray, held_out: Demonstrations, beta: float, by):
    """``(log-likelihood (n, n_obs), observation labels (n_obs,))`` of the held-out data."""
    ll = _pair_log_probs(mdp, draws, beta, held_out.states, held_out.actions)
    if by == "pair":
        return ll, np.arange(ll.shape[1])
    ids, inverse = np.unique(held_out.trajectory, return_inverse=True)
    order = np.argsort(inverse, kind="stable")
    starts = np.searchsorted(inverse[order], np.arange(ids.size))
    return np.add.reduceat(ll[:, order], starts, axis=1), ids


def _held_out_tree(tree, mdp, draws, shape, held_out, beta, by, var_name) -> xr.DataTree:
    ll, labels = _pointwise(mdp, draws, held_out, beta, by)
    post = tree["posterior"].to_dataset()
    chain, draw = post["chain"].values, post["draw"].values
    log_lik = xr.Dataset(
        {VAR_NAME: (("chain", "draw", OBS_DIM), ll.reshape(*shape, ll.shape[1]))},
        coords={"chain": chain, "draw": draw, OBS_DIM: labels},
        attrs={
            "beta": beta,
            "by": by,
            "kind": "held-out Boltzmann log-likelihood at a fixed beta (not for az.loo)",
        },
    )
    constant = xr.Dataset(
        {
            "held_out_state": ("held_out_pair", held_out.states),
            "held_out_action": ("held_out_pair", held_out.actions),
            "held_out_trajectory": ("held_out_pair", held_out.trajectory),
        }
    )
    out = xr.DataTree.from_dict(
        {
            "posterior": post[[var_name]],
            "log_likelihood": log_lik,
            "constant_data": constant,
        }
    )
    out.attrs = {
        "method": tree.attrs.get("method", post.attrs.get("method", "unknown")),
        "point_estimate": bool(post.attrs.get("point_estimate", draws.shape[0] == 1)),
        "beta": beta,
        "by": by,
    }
    return out


def held_out_log_likelihood(
    result,
    *,
    world,
    held_out: Demonstrations,
    beta: float,
    by: str = "trajectory",
    var_name: str = "w",
) -> xr.DataTree:
    """The log-likelihood of held-out demonstrations under each posterior draw of a fit.

    Parameters
    ----------
    result : FitResult, xarray.DataTree, or an object with an ``idata`` DataTree
        A fit of any likelihood and method (:func:`pm_birl.fit`, :func:`pm_birl.avril`,
        :func:`pm_birl.load`, :func:`pymc.sample`) whose ``posterior`` has ``var_name``
        with dims ``(chain, draw, feature)``; see
        :func:`pm_birl.fitting.result.as_datatree`.
    world : world or CompiledMDP
        The world the fit was made on and the held-out data live in.
    held_out : Demonstrations
        Held-out pairs ``(s_i, a_i)``, ``N`` of them, with trajectory ids; validated
        against ``world``. They must not be pairs the fit was trained on.
    beta : float
        The fixed rationality ``> 0`` of the Boltzmann policy every draw is scored with
        (see :func:`compare` and ``docs/fitting.md`` on why it is fixed).
    by : {"trajectory", "pair"}, default "trajectory"
        The observation unit: one held-out trajectory (the sum of its pairs' log
        probabilities; the transition probabilities do not depend on ``w`` and are left
        out), or one pair.
    var_name : str, default "w"
        The weight variable of the posterior.

    Returns
    -------
    xarray.DataTree
        ``posterior`` (``var_name`` only, dims ``chain, draw, feature``);
        ``log_likelihood`` with ``held_out`` of dims ``(chain, draw, held_out_obs)``
        (``held_out_obs`` labelled by trajectory id, or by pair index with
        ``by="pair"``); ``constant_data`` with the held-out pairs (``held_out_state``,
        ``held_out_action``, ``held_out_trajectory``, dims ``held_out_pair``); root
        attributes ``method``, ``point_estimate``, ``beta`` and ``by``. Its elpd is
        :func:`held_out_elpd`, **not** ``az.loo`` (LOO re-weights in-sample draws; these
        observations were never in the fit).

    Raises
    ------
    ParameterError
        For a result of an unknown type or without ``posterior[var_name]``, a result of
        another world (a different feature count or names, or ``constant_data`` world
        arrays unlike ``world``'s), non-finite draws, ``beta`` not a finite number > 0 or
        an unknown ``by``.
    DemonstrationError
        If ``held_out`` is not :class:`~pm_birl.Demonstrations` or does not fit ``world``.
    """
    mdp = planning.as_mdp(world)
    beta = check_positive("beta", beta)
    by = _check_choice("by", by, BY)
    held_out = _check_held_out(mdp, held_out)
    tree, draws, shape = _weight_draws(result, mdp, var_name, "result")
    return _held_out_tree(tree, mdp, draws, shape, held_out, beta, by, var_name)


def held_out_elpd(tree: xr.DataTree) -> HeldOutELPD:
    """The held-out elpd of a :func:`held_out_log_likelihood` DataTree.

    Parameters
    ----------
    tree : xarray.DataTree
        From :func:`held_out_log_likelihood`: ``log_likelihood["held_out"]`` of dims
        ``(chain, draw, held_out_obs)``.

    Returns
    -------
    HeldOutELPD
        ``elpd_i = logsumexp_d(ll[d, i]) - log(n_draws)`` (dims ``held_out_obs``), their
        sum, ``se = sqrt(n_obs * var(elpd_i))``, ``p`` NaN, ``n_samples`` the number of
        draws. For a single draw (MAP) ``elpd_i`` is the log density at that point.

    Raises
    ------
    ParameterError
        If ``tree`` is not a DataTree with that variable.
    """
    if (
        not isinstance(tree, xr.DataTree)
        or "log_likelihood" not in tree.children
        or VAR_NAME not in tree["log_likelihood"].data_vars
    ):
        raise ParameterError(
            "`tree` must be the DataTree of pm_birl.metrics.held_out_log_likelihood, with "
            f"log_likelihood[{VAR_NAME!r}] of dims (chain, draw, {OBS_DIM}); got "
            f"{_type_name(tree)}"
        )
    da = tree["log_likelihood"][VAR_NAME].transpose("chain", "draw", OBS_DIM)
    ll = da.values.reshape(-1, da.sizes[OBS_DIM])
    n = ll.shape[0]
    elpd_i = logsumexp(ll, axis=0) - np.log(n)
    n_obs = elpd_i.size
    return HeldOutELPD(
        elpd=float(elpd_i.sum()),
        se=float(np.sqrt(n_obs * np.var(elpd_i))),
        p=float("nan"),
        n_samples=n,
        n_data_points=n_obs,
        scale="log",
        warning=False,
        good_k=None,
        elpd_i=xr.DataArray(elpd_i, dims=[OBS_DIM], coords={OBS_DIM: da[OBS_DIM].values}),
    )


# --- the comparison ---------------------------------------------------------------------
def _check_results(results) -> dict[str, Any]:
    if not isinstance(results, Mapping):
        raise ParameterError(
            "`results` must be a mapping {name: result} of at least two fits (FitResult, "
            f"DataTree or loaded results), got {_type_name(results)}"
        )
    if len(results) < 2:
        raise ParameterError(
            f"`results` must hold at least two fits to compare, got {len(results)} "
            f"({sorted(map(str, results))}); score one fit with held_out_log_likelihood"
        )
    bad = [k for k in results if not isinstance(k, str) or not k]
    if bad:
        raise ParameterError(
            f"`results` keys must be non-empty strings (model names), got {bad!r}"
        )
    return dict(results)


def compare(
    results: Mapping[str, Any],
    *,
    world,
    held_out: Demonstrations,
    beta: float,
    by: str = "trajectory",
    var_name: str = "w",
    method: str = "stacking",
    reference: str | None = None,
    round_to: int | str = "auto",
) -> pd.DataFrame:
    """Rank fits of any likelihood by their predictive density of held-out demonstrations.

    Each fit's posterior draws ``w_d`` are scored on the same held-out data with the same
    likelihood, the Boltzmann policy ``P(a | s) ∝ exp(beta Q*(s, a; w_d))`` at one fixed
    ``beta`` (:func:`held_out_log_likelihood`); each fit's held-out elpd is
    ``sum_i log mean_d p(y_i | w_d)`` (:func:`held_out_elpd`); and ``az.compare`` ranks
    and weights them. So a B-REX, a BIRL, an AVRIL and a trajectory-sample fit of one
    world compare on one scale, which LOO over their own ``log_likelihood`` groups cannot
    give (those observe different data). See ``docs/fitting.md``, "Comparing fits".

    Parameters
    ----------
    results : mapping of str to FitResult, xarray.DataTree, or an object with ``idata``
        At least two fits by name: from :func:`pm_birl.fit` (any method),
        :func:`pm_birl.avril`, :func:`pm_birl.load` or :func:`pymc.sample`, each with
        ``posterior[var_name]`` of dims ``(chain, draw, feature)``, all on ``world``.
    world : world or CompiledMDP
        The world of every fit and of the held-out data.
    held_out : Demonstrations
        ``N`` held-out pairs with trajectory ids (not used by any fit), validated against
        ``world``.
    beta : float
        The one rationality ``> 0`` every fit is scored at. Fixed, not fitted: the
        likelihoods identify ``beta * w`` (and B-REX with ``normalize="unit"`` or AVRIL
        each fix the scale of ``w`` their own way), so the scale of ``w`` means something
        different in each fit and a per-fit ``beta`` would be a free parameter fitted on
        the held-out data. Use the ``beta`` of the demonstrator model if it is known
        (``boltzmann_model``'s default is 5).
    by : {"trajectory", "pair"}, default "trajectory"
        Observation unit of the elpd: a held-out trajectory or a single pair.
    var_name : str, default "w"
        The weight variable of every posterior.
    method : {"stacking", "bb-pseudo-bma", "pseudo-bma"}, default "stacking"
        ``az.compare``'s weighting of the fits.
    reference : str, optional
        The name of the fit ``elpd_diff`` is measured from (``az.compare``'s
        ``reference``); the best fit by default.
    round_to : int or {"auto", "none"}, default "auto"
        ``az.compare``'s rounding of the table; ``"none"`` keeps the raw numbers.

    Returns
    -------
    pandas.DataFrame
        ``az.compare``'s table, one row per fit, best first: ``rank``, ``elpd_diff``,
        ``dse``, ``p_worse`` (``p_better`` with a ``reference``), ``diag_diff``,
        ``diag_elpd`` (empty: no Pareto k), ``p`` (NaN: no effective number of parameters
        for held-out data), ``elpd`` (the held-out elpd, **not** LOO), ``se``,
        ``weight``; and two columns of its own: ``n_draws`` (posterior draws scored) and
        ``predictive``, ``"posterior"`` (the mean predictive density over the draws) or
        ``"plug-in"`` (a point estimate, MAP: the density at one ``w``, which ignores
        posterior uncertainty and so favours itself less fairly than it looks).
        ``attrs`` records ``elpd_kind="held_out"``, ``beta``, ``by`` and ``n_obs``.

    Raises
    ------
    ParameterError
        For ``results`` that are not a mapping of at least two named fits, a result of an
        unknown type or without ``posterior[var_name]``, results of different worlds (a
        feature count or names unlike ``world``'s, or ``constant_data`` world arrays that
        differ from it), ``beta`` not a finite number > 0, an unknown ``by`` or
        ``method``, and a ``reference`` that is not a name in ``results``.
    DemonstrationError
        If ``held_out`` is not :class:`~pm_birl.Demonstrations` or does not fit ``world``.

    Examples
    --------
    >>> import pm_birl
    >>> world = pm_birl.GridWorld(size=4, n_features=2, seed=0)
    >>> train = pm_birl.demonstrate(world, [1.0, -1.0], rng=0)
    >>> test = pm_birl.demonstrate(world, [1.0, -1.0], rng=1)
    >>> model = pm_birl.boltzmann_model(world, train)
    >>> fits = {"map": pm_birl.fit(model, method="map"),
    ...         "avril": pm_birl.avril(world, train, beta=5.0, random_seed=0)}
    >>> table = pm_birl.compare(fits, world=world, held_out=test, beta=5.0)  # doctest: +SKIP
    """
    import arviz as az

    results = _check_results(results)
    mdp = planning.as_mdp(world)
    beta = check_positive("beta", beta)
    by = _check_choice("by", by, BY)
    method = _check_choice("method", method, WEIGHT_METHODS)
    if reference is not None and reference not in results:
        raise ParameterError(
            f"`reference` must be one of the names in `results` {sorted(results)}, "
            f"got {reference!r}"
        )
    if not (isinstance(round_to, str) and round_to.lower() in ("auto", "none")) and not (
        is_int(round_to) and round_to >= 0
    ):
        raise ParameterError(f"`round_to` must be an int >= 0, 'auto' or 'none', got {round_to!r}")
    round_to = round_to.lower() if isinstance(round_to, str) else int(round_to)
    held_out = _check_held_out(mdp, held_out)
    checked = {
        name: _weight_draws(res, mdp, var_name, f"results[{name!r}]")
        for name, res in results.items()
    }
    elpds, n_draws, predictive = {}, {}, {}
    for name, (tree, draws, shape) in checked.items():
        scored = _held_out_tree(tree, mdp, draws, shape, held_out, beta, by, var_name)
        elpds[name] = held_out_elpd(scored)
        n_draws[name] = draws.shape[0]
        predictive[name] = "plug-in" if scored.attrs["point_estimate"] else "posterior"
        logger.debug("held-out elpd of %r: %.4g", name, elpds[name].elpd)
    table = az.compare(elpds, method=method, reference=reference, round_to=round_to)
    table["n_draws"] = pd.Series(n_draws).reindex(table.index).astype(int)
    table["predictive"] = pd.Series(predictive).reindex(table.index).astype("string")
    table.attrs.update(
        {"elpd_kind": "held_out", "beta": beta, "by": by, "n_obs": elpds[name].n_data_points}
    )
    return table
