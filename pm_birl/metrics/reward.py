"""How good is an estimated reward? Policy-level and weight-level comparisons with the truth.

Every function that needs a world accepts a world (anything with a ``.mdp`` attribute) or
a :class:`~pm_birl.mdp.CompiledMDP`, and linear reward weights of shape ``(K,)``
(``R[s, a] = features[s, a] @ w``). The policy-level metrics compare the *optimal policy*
of the estimated reward with that of the true reward, both scored under the *true*
reward, so they are unaffected by what the likelihood cannot identify (the scale of
``w``, and in some feature sets a constant shift):

* :func:`expected_value_difference` (EVD) and :func:`normalized_evd`;
* :func:`policy_accuracy`, the fraction of states where the estimated policy acts optimally;
* :func:`centred_cosine` (:func:`cosine_similarity`), a weight-level comparison.
"""

from __future__ import annotations

import numpy as np

from pm_birl import planning
from pm_birl._validation import as_finite_float_array, as_index_array, check_weights
from pm_birl.errors import ParameterError
from pm_birl.mdp import CompiledMDP

__all__ = [
    "VALUE_RTOL",
    "centred_cosine",
    "cosine_similarity",
    "expected_value_difference",
    "normalized_evd",
    "policy_accuracy",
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

    Notes
    -----
    Every world has a non-terminal state (:class:`~pm_birl.mdp.CompiledMDP` refuses one
    without), so the average is never empty.
    """
    mdp = planning.as_mdp(world)
    w_true = _weights(mdp, "w_true", w_true)
    w_est = _weights(mdp, "w_est", w_est)
    live = np.flatnonzero(~mdp.terminal)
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
