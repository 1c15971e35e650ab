"""How good is an estimated reward? Policy-level and weight-level comparisons with the truth.

Every function that needs a world accepts a world (anything with a ``.mdp`` attribute) or
a :class:`~pm_birl.mdp.CompiledMDP`, and linear reward weights of shape ``(K,)``
(``R[s, a] = features[s, a] @ w``). The policy-level metrics compare the *optimal policy*
of the estimated reward with that of the true reward, both scored under the *true*
reward, so they are unaffected by what the likelihood cannot identify (the scale of
``w``, and in some feature sets a constant shift):

* :func:`expected_value_difference` (EVD) and :func:`normalized_evd`;
* :func:`policy_accuracy`, the fraction of states where the estimated policy acts optimally;
* :func:`centred_cosine` (:func:`cosine_similarity`), a weight-level comparison;
* :func:`posterior_metrics`, all of them at the posterior mean of ``w``;
* :func:`posterior_evd`, the normalised EVD of the optimal policy of each posterior draw;
* :func:`policy_return_var`, the posterior mean and value-at-risk of a policy's return.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import xarray as xr

from pm_birl import planning
from pm_birl._validation import as_finite_float_array, as_index_array, check_weights
from pm_birl.errors import ParameterError, WorldError
from pm_birl.mdp import CompiledMDP

__all__ = [
    "expected_value_difference",
    "normalized_evd",
    "policy_accuracy",
    "centred_cosine",
    "cosine_similarity",
    "posterior_metrics",
    "PolicyRisk",
    "policy_return_var",
    "PosteriorEVD",
    "posterior_evd",
]

#: Relative tolerance of the value comparisons: two values ``x <= y`` closer than
#: ``VALUE_RTOL * (1 + |y|)`` are treated as equal (ties, round-off of the linear solves).
VALUE_RTOL = 1e-9


# --- input checks -----------------------------------------------------------------------
def _weights(mdp: CompiledMDP, name: str, w) -> np.ndarray:
    return check_weights(name, w, mdp.feature_names)


def _start_states(mdp: CompiledMDP, start_states) -> np.ndarray:
    if start_states is None:
        return mdp.start_states
    starts = as_index_array(
        "start_states", start_states, upper=mdp.n_states, error=ParameterError, what="state"
    )
    if starts.size == 0:
        raise ParameterError("`start_states` must hold at least one state, got an empty array")
    return starts


def _pair(a, b, names: tuple[str, str]) -> tuple[np.ndarray, np.ndarray]:
    x = as_finite_float_array(names[0], a, ndim=1, error=ParameterError)
    y = as_finite_float_array(names[1], b, ndim=1, error=ParameterError)
    if x.shape != y.shape:
        raise ParameterError(
            f"`{names[0]}` and `{names[1]}` must have the same shape (K,), "
            f"got {x.shape} and {y.shape}"
        )
    if x.size == 0:
        raise ParameterError(f"`{names[0]}` and `{names[1]}` must not be empty, got shape (0,)")
    return x, y


# --- policy-level metrics ---------------------------------------------------------------
def _mean_gap(v_opt: np.ndarray, v_pi: np.ndarray, starts: np.ndarray) -> float:
    """``mean(V*[starts] - V^pi[starts])``, with round-off negatives returned as 0."""
    gap = float(np.mean(v_opt[starts] - v_pi[starts]))
    scale = float(np.mean(np.abs(v_opt[starts])))
    # V* >= V^pi holds exactly; a tiny negative gap is round-off of the two solves.
    return 0.0 if -VALUE_RTOL * (1.0 + scale) <= gap < 0.0 else gap


def _evd_nevd(
    mdp: CompiledMDP, w_true: np.ndarray, w_est: np.ndarray, starts: np.ndarray, *, normalize: bool
) -> tuple[float, float]:
    """EVD and (if ``normalize``) normalized EVD, sharing the solve for ``V*``."""
    v_opt = planning.policy_evaluation(mdp, planning.optimal_policy(mdp, w_true), w_true)
    v_est = planning.policy_evaluation(mdp, planning.optimal_policy(mdp, w_est), w_true)
    evd = _mean_gap(v_opt, v_est, starts)
    if not normalize:
        return evd, np.nan
    v_unif = planning.policy_evaluation(mdp, planning.uniform_policy(mdp), w_true)
    denom = _mean_gap(v_opt, v_unif, starts)
    scale = float(np.mean(np.abs(v_opt[starts])))
    if denom <= VALUE_RTOL * (1.0 + scale):
        raise ParameterError(
            f"normalized EVD is undefined for this `w_true`: the uniform random policy is "
            f"as good as the optimal one from the start states (value gap {denom:.3g}), so "
            "every policy is equally good; use expected_value_difference instead"
        )
    return evd, evd / denom


def expected_value_difference(world, w_true, w_est, *, start_states=None) -> float:
    """Expected value difference (EVD) of the estimated reward's optimal policy.

    .. math::

        \\mathrm{EVD} = \\frac{1}{|S_0|} \\sum_{s \\in S_0}
            \\left( V^{\\pi^*_{w}}_{w}(s) - V^{\\pi^*_{\\hat w}}_{w}(s) \\right)

    where ``w`` is ``w_true``, ``\\hat w`` is ``w_est``, ``\\pi^*_u`` is a greedy optimal
    policy of the reward ``features @ u`` (:func:`pm_birl.planning.optimal_policy`) and
    ``V^\\pi_w`` is the exact value of ``\\pi`` under the *true* reward
    (:func:`pm_birl.planning.policy_evaluation`).

    Parameters
    ----------
    world : world or CompiledMDP
    w_true : array_like, shape (K,)
        True reward weights.
    w_est : array_like, shape (K,)
        Estimated reward weights.
    start_states : array_like of int, shape (n,), optional
        States ``S_0`` to average over; ``mdp.start_states`` by default.

    Returns
    -------
    float
        ``>= 0``, in units of the true reward; 0 when the estimated reward's optimal
        policy is optimal for the true reward from every start state. Round-off
        negatives (``> -1e-9 (1 + mean |V*|)``) are returned as 0.

    Raises
    ------
    ParameterError
        If a weight vector is not finite or not of shape ``(K,)``, or ``start_states``
        is not a non-empty array of state indices.
    """
    mdp = planning.as_mdp(world)
    w_true = _weights(mdp, "w_true", w_true)
    w_est = _weights(mdp, "w_est", w_est)
    starts = _start_states(mdp, start_states)
    return _evd_nevd(mdp, w_true, w_est, starts, normalize=False)[0]


def normalized_evd(world, w_true, w_est, *, start_states=None) -> float:
    """EVD relative to the EVD of acting uniformly at random.

    .. math::

        \\mathrm{nEVD} = \\frac{\\sum_{s \\in S_0} V^{\\pi^*_{w}}_{w}(s)
                - V^{\\pi^*_{\\hat w}}_{w}(s)}
            {\\sum_{s \\in S_0} V^{\\pi^*_{w}}_{w}(s) - V^{\\pi_u}_{w}(s)}

    with ``\\pi_u`` the uniform random policy over the available actions
    (:func:`pm_birl.planning.uniform_policy`); see :func:`expected_value_difference`.

    **0 is perfect** (the estimate's optimal policy is optimal for the true reward) and
    **1 is as bad as acting at random**. Values above 1 mean the estimate's policy is
    worse than random (for example ``w_est = -w_true``). The ratio is invariant to
    positive rescaling of either weight vector.

    Parameters
    ----------
    world : world or CompiledMDP
    w_true, w_est : array_like, shape (K,)
        True and estimated reward weights.
    start_states : array_like of int, shape (n,), optional
        States to average over; ``mdp.start_states`` by default.

    Returns
    -------
    float
        ``>= 0``.

    Raises
    ------
    ParameterError
        For malformed inputs (see :func:`expected_value_difference`), and when the
        denominator is 0 (within ``1e-9 (1 + mean |V*|)``): every policy is then as good
        as the optimal one under ``w_true`` (for example ``w_true = 0``), and no estimate
        can be better or worse than another.
    """
    mdp = planning.as_mdp(world)
    w_true = _weights(mdp, "w_true", w_true)
    w_est = _weights(mdp, "w_est", w_est)
    starts = _start_states(mdp, start_states)
    return _evd_nevd(mdp, w_true, w_est, starts, normalize=True)[1]


def policy_accuracy(world, w_true, w_est) -> float:
    """Fraction of non-terminal states where the estimated reward's policy acts optimally.

    .. math::

        \\mathrm{acc} = \\frac{1}{|S_{live}|} \\sum_{s \\in S_{live}}
            \\mathbb{1}\\left[ Q^*_{w}(s, \\pi^*_{\\hat w}(s))
                \\ge \\max_a Q^*_{w}(s, a) - 10^{-9} (1 + |\\max_a Q^*_{w}(s, a)|) \\right]

    ``Q^*_w`` is the optimal action value of the true reward and ``\\pi^*_{\\hat w}`` a
    greedy optimal policy of the estimated reward; an action that ties with the best
    true action counts as correct.

    Parameters
    ----------
    world : world or CompiledMDP
    w_true, w_est : array_like, shape (K,)
        True and estimated reward weights.

    Returns
    -------
    float
        In ``[0, 1]``.

    Raises
    ------
    ParameterError
        If a weight vector is not finite or not of shape ``(K,)``.
    WorldError
        If the world has no non-terminal state.
    """
    mdp = planning.as_mdp(world)
    w_true = _weights(mdp, "w_true", w_true)
    w_est = _weights(mdp, "w_est", w_est)
    live = np.flatnonzero(~mdp.terminal)
    if live.size == 0:
        raise WorldError("policy_accuracy needs a world with at least one non-terminal state")
    Q = planning.optimal_q(mdp, w_true)[live]
    pi = planning.optimal_policy(mdp, w_est)[live]
    q_best = Q.max(axis=1)
    q_pi = Q[np.arange(live.size), pi]
    correct = q_pi >= q_best - VALUE_RTOL * (1.0 + np.abs(q_best))
    return float(correct.mean())


# --- weight-level metric ----------------------------------------------------------------
def cosine_similarity(w_true, w_est, *, centre: bool = True) -> float:
    """Cosine of the angle between two weight vectors, after centring each by default.

    .. math::

        \\cos(w, \\hat w) = \\frac{(w - \\bar w) \\cdot (\\hat w - \\bar{\\hat w})}
            {\\lVert w - \\bar w \\rVert \\, \\lVert \\hat w - \\bar{\\hat w} \\rVert}

    Why a cosine, and why centred:

    * **Scale.** The Boltzmann likelihood ``pi(a | s) ∝ exp(beta Q*(s, a))`` depends on
      ``beta * w`` only (``Q*`` is linear in ``w``), so the length of ``w`` is not
      identified separately from the rationality ``beta``; only its direction is, and
      the cosine compares directions.
    * **Shift.** With one-hot state (or state-action) features, every ``(s, a)`` has
      feature sum 1, so adding a constant ``c`` to every weight adds ``c`` to every
      reward and, in a world without terminal states, ``c / (1 - gamma)`` to every
      ``Q*(s, a)``. That changes no policy and no Boltzmann probability, so the
      likelihood cannot identify the mean of ``w`` either; subtracting each vector's
      mean removes it. (With terminal states a constant per-step reward changes the
      incentive to finish, and with features that do not sum to a constant the mean of
      ``w`` *is* identified; pass ``centre=False`` for those.)

    Parameters
    ----------
    w_true, w_est : array_like, shape (K,)
    centre : bool, default True
        Subtract each vector's mean first.

    Returns
    -------
    float
        In ``[-1, 1]``; 1 when the (centred) vectors point the same way.

    Raises
    ------
    ParameterError
        If the vectors are not finite, not 1-D of the same shape, or one has zero norm
        after centring (a constant vector carries no identified information; with
        ``K = 1`` every vector is constant).
    """
    x, y = _pair(w_true, w_est, ("w_true", "w_est"))
    if centre:
        x = x - x.mean()
        y = y - y.mean()
    what = "after subtracting its mean " if centre else ""
    for name, v, orig in (("w_true", x, w_true), ("w_est", y, w_est)):
        n = float(np.linalg.norm(v))
        if not n > 0.0:
            raise ParameterError(
                f"`{name}` has zero norm {what}(shape {v.shape}, value "
                f"{np.asarray(orig)!r:.80}); its direction is undefined"
            )
    cos = float(x @ y / (np.linalg.norm(x) * np.linalg.norm(y)))
    return min(1.0, max(-1.0, cos))


def centred_cosine(w_true, w_est) -> float:
    """Cosine similarity of the mean-centred weights; see :func:`cosine_similarity`."""
    return cosine_similarity(w_true, w_est, centre=True)


# --- posterior summaries ----------------------------------------------------------------
def _posterior_draws(
    draws_or_idata, var_name: str, n_features: int, *, arg: str = "draws_or_idata"
) -> np.ndarray:
    """Posterior draws of ``var_name`` as ``(n_draws, K)``, from an array or a DataTree.

    ``arg`` is the argument's name in the messages.
    """
    if isinstance(draws_or_idata, xr.DataTree):
        if "posterior" not in draws_or_idata.children:
            raise ParameterError(
                f"`{arg}` has no 'posterior' group (groups: {sorted(draws_or_idata.children)})"
            )
        post = draws_or_idata["posterior"].to_dataset()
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
            f"`{arg}` must be an ndarray of shape (n_draws, K) or an xarray.DataTree "
            f"with a 'posterior' group, got {type(draws_or_idata).__name__}"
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
    draws_or_idata : ndarray of shape (n_draws, K), or xarray.DataTree
        Posterior draws of ``w``, or the result of :func:`pymc.sample` (a DataTree with a
        ``"posterior"`` group whose variable ``var_name`` has dims
        ``(chain, draw, feature)``; the feature dim may have any name).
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
    w_draws_or_idata : ndarray of shape (n_draws, K), or xarray.DataTree
        Posterior draws of ``w``, or a DataTree whose ``"posterior"`` group has ``w`` with
        dims ``(chain, draw, feature)``. Compare policies under the same gauge as the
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
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float, np.floating)):
        raise ParameterError(f"`alpha` must be a number in (0, 1), got {alpha!r}")
    if not 0.0 < float(alpha) < 1.0:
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
    draws_or_idata : ndarray of shape (n_draws, K), or xarray.DataTree
        As in :func:`posterior_metrics`.
    var_name : str, default "w"
    n_draws : int or None, default 200
        Score this many draws, evenly spaced over the chain-major flattened draws (each
        costs one planner solve and one policy evaluation); None scores every draw.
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
    if n_draws is not None and (
        isinstance(n_draws, bool) or not isinstance(n_draws, int | np.integer) or n_draws < 1
    ):
        raise ParameterError(f"`n_draws` must be None or an int >= 1, got {n_draws!r}")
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
    evd = np.empty(index.size)
    for i, d in enumerate(index):
        v_d = planning.policy_evaluation(mdp, planning.optimal_policy(mdp, draws[d]), w_true)
        evd[i] = _mean_gap(v_opt, v_d, starts)
    for arr in (evd, index):
        arr.setflags(write=False)
    nevd = evd / denom
    nevd.setflags(write=False)
    return PosteriorEVD(nevd=nevd, evd=evd, draws=index)
