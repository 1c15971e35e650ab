"""Posterior-level metrics: the reward metrics at the posterior mean, the EVD of each draw's
optimal policy, and the risk of a policy's return under the posterior (B-REX).

Draws of ``w`` come as an array of shape ``(n_draws, K)``, or as a fit result -- a
:class:`~pm_birl.FitResult` (fresh from :func:`pm_birl.fit` or from :func:`pm_birl.load`),
an :class:`xarray.DataTree` (:func:`pymc.sample`) or an object whose ``idata`` is one --
whose ``posterior`` has ``w`` over dims ``(chain, draw, feature)``; chains are flattened
chain-major (see :func:`pm_birl.fitting.result.as_datatree`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import xarray as xr

from pm_birl import planning
from pm_birl._validation import as_finite_float_array, check_int, is_real
from pm_birl.errors import ParameterError
from pm_birl.fitting.result import ACCEPTED_RESULTS, FitResult, as_datatree
from pm_birl.metrics.reward import (
    VALUE_RTOL,
    _evd_nevd,
    _mean_gap,
    _start_states,
    _weights,
    centred_cosine,
    policy_accuracy,
)

__all__ = ["PolicyRisk", "PosteriorEVD", "policy_return_var", "posterior_evd", "posterior_metrics"]


# --- posterior summaries ----------------------------------------------------------------
def _is_result(value) -> bool:
    """A FitResult (a NamedTuple: never read it as an array) or another ``idata`` holder."""
    return isinstance(value, FitResult) or isinstance(getattr(value, "idata", None), xr.DataTree)


def _posterior_draws(
    draws_or_idata, var_name: str, n_features: int, *, arg: str = "draws_or_idata"
) -> np.ndarray:
    """Posterior draws of ``var_name`` as ``(n_draws, K)``, from an array or a DataTree.

    ``arg`` is the argument's name in the messages.
    """
    if isinstance(draws_or_idata, xr.DataTree) or _is_result(draws_or_idata):
        tree = as_datatree(draws_or_idata, arg=arg)
        if "posterior" not in tree.children:
            groups = sorted(tree.children)
            raise ParameterError(f"`{arg}` has no 'posterior' group (groups: {groups})")
        post = tree["posterior"].to_dataset()
        if var_name not in post.data_vars:
            raise ParameterError(
                f"`var_name` = {var_name!r} is not a posterior variable; `{arg}` has no "
                f"posterior variable {var_name!r} (variables: {sorted(map(str, post.data_vars))})"
            )
        da = post[var_name]
        other = [d for d in da.dims if d not in ("chain", "draw")]
        if "chain" not in da.dims or "draw" not in da.dims or len(other) != 1:
            raise ParameterError(
                f"posterior variable {var_name!r} must have dims (chain, draw, feature), "
                f"got dims {da.dims} with shape {da.shape}"
            )
        if da.sizes["chain"] * da.sizes["draw"] == 0:
            raise ParameterError(f"posterior variable {var_name!r} has no draws: shape {da.shape}")
        draws = da.transpose("chain", "draw", other[0]).values.reshape(-1, da.sizes[other[0]])
        draws = as_finite_float_array(f"posterior[{var_name!r}]", draws, error=ParameterError)
    elif isinstance(draws_or_idata, xr.Dataset | xr.DataArray):
        raise ParameterError(
            f"`{arg}` must be an ndarray of shape (n_draws, K), or {ACCEPTED_RESULTS} with a "
            f"'posterior' group; got an {type(draws_or_idata).__name__} (a single group: "
            "pass the whole DataTree)"
        )
    elif not isinstance(draws_or_idata, np.ndarray | list | tuple):
        got = type(draws_or_idata).__module__ + "." + type(draws_or_idata).__qualname__
        raise ParameterError(
            f"`{arg}` must be an ndarray of shape (n_draws, K), or {ACCEPTED_RESULTS} with a "
            f"'posterior' group; got {got}"
        )
    else:
        draws = as_finite_float_array(arg, draws_or_idata, ndim=2, error=ParameterError)
        if draws.shape[0] == 0:
            raise ParameterError(f"`{arg}` has no draws: shape {draws.shape}")
    if draws.shape[1] != n_features:
        raise ParameterError(
            f"`{arg}` must hold draws of shape (n_draws, {n_features}), one column per "
            f"feature, got draws of shape {draws.shape}"
        )
    return draws


def _posterior_mean(draws_or_idata, var_name: str, n_features: int) -> np.ndarray:
    return _posterior_draws(draws_or_idata, var_name, n_features).mean(axis=0)


def posterior_metrics(
    world, w_true, draws_or_idata, *, var_name: str = "w", start_states=None
) -> dict[str, float]:
    """The recovery metrics at the posterior mean of the reward weights.

    Parameters
    ----------
    world : world or CompiledMDP
    w_true : array_like, shape (K,)
        True reward weights.
    draws_or_idata : ndarray of shape (n_draws, K), FitResult or xarray.DataTree
        Posterior draws of ``w``, or a fit result: a :class:`~pm_birl.FitResult` (of
        :func:`pm_birl.fit` or :func:`pm_birl.load`), the DataTree of :func:`pymc.sample`,
        or an object whose ``idata`` is one, whose ``"posterior"`` group has the variable
        ``var_name`` with dims ``(chain, draw, feature)`` (the feature dim may have any
        name).
    var_name : str, default "w"
        Name of the weight variable in the posterior group.
    start_states : array_like of int, optional
        States the EVDs average over; ``mdp.start_states`` by default.

    Returns
    -------
    dict
        ``{"nevd": ..., "evd": ..., "policy_accuracy": ..., "cosine": ...}``, computed at
        ``w_hat = mean of the draws``: :func:`normalized_evd`,
        :func:`expected_value_difference`, :func:`policy_accuracy` and
        :func:`centred_cosine` of ``(w_true, w_hat)``.

    Raises
    ------
    ParameterError
        For draws of the wrong shape, non-finite draws, a missing posterior group or
        variable, and the cases of the individual metrics.
    """
    mdp = planning.as_mdp(world)
    w_true = _weights(mdp, "w_true", w_true)
    starts = _start_states(mdp, start_states)
    w_hat = _posterior_mean(draws_or_idata, var_name, mdp.n_features)
    evd, nevd = _evd_nevd(mdp, w_true, w_hat, starts, normalize=True)
    return {
        "nevd": nevd,
        "evd": evd,
        "policy_accuracy": policy_accuracy(mdp, w_true, w_hat),
        "cosine": centred_cosine(w_true, w_hat),
    }


# --- risk of a policy under the posterior (B-REX) ---------------------------------------
@dataclass(frozen=True)
class PolicyRisk:
    """Posterior return of a policy, from :func:`policy_return_var`.

    Attributes
    ----------
    mean : float
        Posterior mean of the return, ``mean_d G_d``.
    value_at_risk : float
        The ``alpha``-value-at-risk: the ``alpha``-quantile of the returns ``G_d``
        (``numpy.quantile``, linear interpolation). With ``alpha = 0.05`` the policy
        returns at least this much under 95% of the posterior.
    alpha : float
    conditional_value_at_risk : float
        Mean of the returns at or below ``value_at_risk`` (the expected shortfall).
    feature_counts : ndarray, shape (K,)
        The policy's expected discounted feature counts ``mu``, averaged over the start
        states.
    returns : ndarray, shape (n_draws,)
        ``G_d = w_d . mu`` for each posterior draw ``w_d`` (chains flattened, chain-major).
    """

    mean: float
    value_at_risk: float
    alpha: float
    conditional_value_at_risk: float
    feature_counts: np.ndarray
    returns: np.ndarray


def _weight_draws(draws_or_idata, n_features: int) -> np.ndarray:
    """Posterior draws of ``w`` as ``(n_draws, K)``, from an array or a DataTree."""
    return _posterior_draws(draws_or_idata, "w", n_features, arg="w_draws_or_idata")


def policy_return_var(
    world, policy, w_draws_or_idata, *, alpha: float = 0.05, start_states=None
) -> PolicyRisk:
    """Posterior mean and ``alpha``-value-at-risk of a policy's return (B-REX's risk output).

    The policy's expected discounted feature counts from the start states,

    .. math:: \\mu = \\frac{1}{|S_0|} \\sum_{s \\in S_0}
        \\mathbb{E}_\\pi\\Big[\\sum_t \\gamma^t \\phi(s_t, a_t) \\,\\Big|\\, s_0 = s\\Big],

    are computed once (column ``k`` is the exact value ``V^pi`` of the reward
    ``features[..., k]``, :func:`pm_birl.planning.policy_evaluation`); the return under
    draw ``w_d`` is then ``G_d = w_d . mu``, so no planner runs per draw.

    Parameters
    ----------
    world : world or CompiledMDP
    policy : array_like
        Deterministic, shape ``(S,)`` of action slots, or stochastic, shape ``(S, A)`` of
        probabilities over the available actions.
    w_draws_or_idata : ndarray of shape (n_draws, K), FitResult or xarray.DataTree
        Posterior draws of ``w``, or a fit result (a :class:`~pm_birl.FitResult`, fresh or
        loaded, or a DataTree) whose ``"posterior"`` group has ``w`` with dims
        ``(chain, draw, feature)``. Compare policies under the same gauge as the
        fit (with ``normalize="unit"``, the returns are those of unit-norm rewards).
    alpha : float, default 0.05
        Quantile level in ``(0, 1)``.
    start_states : array_like of int, optional
        States ``S_0``; ``mdp.start_states`` by default.

    Returns
    -------
    PolicyRisk
        ``mean``, ``value_at_risk``, ``alpha``, ``conditional_value_at_risk``,
        ``feature_counts`` (K,) and ``returns`` (n_draws,).

    Raises
    ------
    ParameterError
        For draws of the wrong shape or non-finite, a missing posterior group or variable,
        ``alpha`` outside ``(0, 1)`` or bad ``start_states``.
    WorldError
        For a malformed policy (see :func:`pm_birl.planning.policy_evaluation`).
    """
    mdp = planning.as_mdp(world)
    if not is_real(alpha) or not 0.0 < alpha < 1.0:
        raise ParameterError(f"`alpha` must be a number in (0, 1), got {alpha!r}")
    alpha = float(alpha)
    starts = _start_states(mdp, start_states)
    draws = _weight_draws(w_draws_or_idata, mdp.n_features)
    eye = np.eye(mdp.n_features)
    mu_s = np.stack([planning.policy_evaluation(mdp, policy, e) for e in eye], axis=1)  # (S, K)
    mu = mu_s[starts].mean(axis=0)
    returns = draws @ mu
    var = float(np.quantile(returns, alpha))
    cvar = float(returns[returns <= var].mean()) if (returns <= var).any() else var
    mu.setflags(write=False)
    returns.setflags(write=False)
    return PolicyRisk(
        mean=float(returns.mean()),
        value_at_risk=var,
        alpha=alpha,
        conditional_value_at_risk=cvar,
        feature_counts=mu,
        returns=returns,
    )


# --- the EVD of the posterior's policies ------------------------------------------------
@dataclass(frozen=True)
class PosteriorEVD:
    """Normalised EVD of the optimal policy of each scored posterior draw.

    Attributes
    ----------
    nevd : ndarray, shape (n,)
        ``normalized_evd(world, w_true, w_d)`` for each scored draw ``w_d``.
    evd : ndarray, shape (n,)
        The same, unnormalised.
    draws : ndarray of int, shape (n,)
        Which draws were scored (indices into the chain-major flattened draws).
    """

    nevd: np.ndarray
    evd: np.ndarray
    draws: np.ndarray

    @property
    def mean(self) -> float:
        """Posterior mean of the normalised EVD."""
        return float(self.nevd.mean())

    def quantile(self, q) -> np.ndarray | float:
        """Posterior quantile(s) of the normalised EVD (``numpy.quantile``)."""
        out = np.quantile(self.nevd, q)
        return float(out) if np.ndim(out) == 0 else out


def posterior_evd(
    world,
    w_true,
    draws_or_idata,
    *,
    var_name: str = "w",
    n_draws: int | None = 200,
    start_states=None,
) -> PosteriorEVD:
    """The (normalised) EVD of the posterior's policies, one optimal policy per draw.

    :func:`posterior_metrics` scores the optimal policy of the posterior *mean*; this
    scores the optimal policy of each posterior draw ``w_d`` under the true reward, which
    says how much value a policy picked from the posterior loses: the posterior of the
    policy loss. Likelihoods that fit without the planner (B-REX, AVRIL) are scored by the
    planner here.

    Parameters
    ----------
    world : world or CompiledMDP
    w_true : array_like, shape (K,)
    draws_or_idata : ndarray of shape (n_draws, K), FitResult or xarray.DataTree
        As in :func:`posterior_metrics`.
    var_name : str, default "w"
    n_draws : int or None, default 200
        Score this many draws, evenly spaced over the chain-major flattened draws (each
        are solved in one compiled call, :func:`pm_birl.planning.policy_values`, each
        warm-started from the previous one's policy); None scores every draw.
    start_states : array_like of int, optional
        States the EVDs average over; ``mdp.start_states`` by default.

    Returns
    -------
    PosteriorEVD

    Raises
    ------
    ParameterError
        For bad draws (as in :func:`posterior_metrics`), ``n_draws`` < 1 or not an int,
        and a ``w_true`` for which the normalised EVD is undefined.
    """
    mdp = planning.as_mdp(world)
    w_true = _weights(mdp, "w_true", w_true)
    starts = _start_states(mdp, start_states)
    draws = _posterior_draws(draws_or_idata, var_name, mdp.n_features)
    if n_draws is not None:
        n_draws = check_int("n_draws", n_draws, lower=1)
    total = draws.shape[0]
    if n_draws is None or n_draws >= total:
        index = np.arange(total)
    else:
        index = np.unique(np.linspace(0, total - 1, int(n_draws)).round().astype(np.int64))
    v_opt = planning.policy_evaluation(mdp, planning.optimal_policy(mdp, w_true), w_true)
    v_unif = planning.policy_evaluation(mdp, planning.uniform_policy(mdp), w_true)
    denom = _mean_gap(v_opt, v_unif, starts)
    scale = float(np.mean(np.abs(v_opt[starts])))
    if denom <= VALUE_RTOL * (1.0 + scale):
        raise ParameterError(
            "normalized EVD is undefined for this `w_true`: the uniform random policy is as "
            f"good as the optimal one from the start states (value gap {denom:.3g})"
        )
    # every scored draw in one compiled call, warm-started from the previous draw's policy;
    # the truth's own row first, so that a draw with the optimal policy is valued by the
    # same arithmetic as V* and loses exactly 0
    values, _, _ = planning.policy_values(mdp, np.vstack([w_true, draws[index]]), w_true)
    evd = np.array([_mean_gap(values[0], v_d, starts) for v_d in values[1:]])
    for arr in (evd, index):
        arr.setflags(write=False)
    nevd = evd / denom
    nevd.setflags(write=False)
    return PosteriorEVD(nevd=nevd, evd=evd, draws=index)
