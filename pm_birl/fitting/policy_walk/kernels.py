"""numba kernels of PolicyWalk's inner loop (Ramachandran & Amir, 2007).

All kernels are ``nopython``, ``nogil`` and disk-cached, allocate only local arrays and
keep no global state, so several chains (threads or processes) can run them at once.
They move between rewards with the planner's warm start
(:func:`pm_birl.planning.kernels.warm_start`, the same kernel as the Ops' policy cache).

Index conventions follow :mod:`pm_birl.planning.kernels`: ``Q[s, a]`` is ``-inf`` for
unavailable pairs and 0 in terminal states, ``pi[s]`` is an action slot,
``psi[s, a, k]`` are the successor features of ``pi`` (``Q^pi = psi @ w``). A lattice point
is an integer vector ``idx[k]`` with ``w = idx * delta`` and ``|idx[k]| <= nmax``.

The log posterior is split into :func:`log_prior` (closed-form named priors, selected by
``PRIOR_CODES``) and :func:`log_likelihood`, a dispatch on ``LIKELIHOOD_CODES`` over
likelihoods that are functions of ``Q*`` only: the Boltzmann likelihood of state-action
pairs (:func:`boltzmann_loglik`, over the distinct pairs and their counts) and the
trajectory-sample likelihood (:func:`trajectory_loglik`,
``logits = beta * [zeta_e, zeta_1, ..., zeta_G]`` with ``zeta = counts . Q*``). Each
likelihood's data go in ``lik_index`` (int64, 2-d) and ``lik_value`` (float64, 2-d), which
the walk passes through untouched; a further likelihood of ``Q*`` is one more kernel and
one more branch. :func:`walk` takes the world as one :class:`~pm_birl.mdp.MDPArrays`, the
planner settings as one :class:`~pm_birl.planning.kernels.SolverSettings` and the log
posterior as one :class:`Target`.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

import pm_birl._numba_cache  # noqa: F401  (numba's cache folder for these kernels)
from pm_birl.planning.kernels import memo_warm_start, warm_start

__all__ = [
    "PRIOR_CODES",
    "LIKELIHOOD_CODES",
    "log_prior",
    "boltzmann_data",
    "boltzmann_loglik",
    "trajectory_loglik",
    "trajectory_data",
    "log_likelihood",
    "Target",
    "log_posterior",
    "walk",
]

_jit = numba.njit(cache=True, nogil=True)

#: Closed-form priors of ``w``: ``N(0, scale)``, ``Laplace(0, scale)`` and the open box
#: ``(-scale, scale)^K`` (the boundary has log density ``-inf``, as it maps to ``+-inf``
#: under PyMC's interval transform).
PRIOR_CODES = {"normal": 0, "laplace": 1, "uniform": 2}
#: Likelihoods of ``Q*`` the walk can evaluate.
LIKELIHOOD_CODES = {"boltzmann": 0, "trajectory": 1}

_LOG_2PI = float(np.log(2.0 * np.pi))


@_jit
def log_prior(w, prior_kind, scale):
    """Log density of the named prior at ``w`` (shape ``(K,)``), normalised as PyMC's."""
    K = w.shape[0]
    lp = 0.0
    if prior_kind == 0:
        for k in range(K):
            z = w[k] / scale
            lp += -0.5 * z * z
        return lp - K * (np.log(scale) + 0.5 * _LOG_2PI)
    if prior_kind == 1:
        for k in range(K):
            lp -= abs(w[k]) / scale
        return lp - K * np.log(2.0 * scale)
    if prior_kind == 2:
        for k in range(K):
            if not abs(w[k]) < scale:
                return -np.inf
        return -K * np.log(2.0 * scale)
    raise ValueError("unknown prior code")


def boltzmann_data(demo_state, demo_action, n_actions: int) -> tuple[np.ndarray, np.ndarray]:
    """Distinct ``(lik_index, lik_value)`` of the Boltzmann likelihood of state-action pairs.

    Parameters
    ----------
    demo_state, demo_action : array_like of int, shape (N,)
        The demonstrated pairs (available, never in terminal states: checked when the
        demonstrations were built).
    n_actions : int
        ``A``, the world's action slots.

    Returns
    -------
    lik_index : ndarray of int64, shape (2, U)
        Row 0 the state, row 1 the action of each of the ``U`` distinct pairs, sorted by
        state, then action.
    lik_value : ndarray of float64, shape (1, U)
        How many times each distinct pair was demonstrated.

    The log-likelihood depends on the pairs only through these counts, and ``U <= S A``
    however many pairs there are: :func:`boltzmann_loglik` normalises each demonstrated
    state once, ``O(U + S_d A)`` per evaluation for ``S_d`` distinct states instead of
    ``O(N A)`` (3340 pairs at the survey study's 100% coverage on an 8x8 grid, at most 256
    distinct ones).
    """
    s = np.asarray(demo_state, dtype=np.int64)
    a = np.asarray(demo_action, dtype=np.int64)
    flat, counts = np.unique(s * n_actions + a, return_counts=True)  # sorted
    index = np.ascontiguousarray(np.stack([flat // n_actions, flat % n_actions]))
    return index, np.ascontiguousarray(counts[None, :], dtype=np.float64)


@_jit
def boltzmann_loglik(Q, beta, lik_index, lik_value, action_mask):
    """``sum_n beta Q[s_n, a_n] - logsumexp_{b available in s_n} beta Q[s_n, b]``.

    Over the distinct pairs of :func:`boltzmann_data` (``lik_index`` shape ``(2, U)``,
    sorted by state; ``lik_value`` shape ``(1, U)`` their counts): each state's
    log-normaliser is computed once and weighted by the state's number of pairs.
    """
    A = Q.shape[1]
    U = lik_index.shape[1]
    total = 0.0
    u = 0
    while u < U:
        s = lik_index[0, u]
        m = -np.inf
        for b in range(A):
            if action_mask[s, b] and Q[s, b] > m:
                m = Q[s, b]
        acc = 0.0
        for b in range(A):
            if action_mask[s, b]:
                acc += np.exp(beta * (Q[s, b] - m))
        log_z = np.log(acc)
        while u < U and lik_index[0, u] == s:
            total += lik_value[0, u] * (beta * (Q[s, lik_index[1, u]] - m) - log_z)
            u += 1
    return total


def trajectory_data(expert_counts, generated_counts) -> tuple[np.ndarray, np.ndarray]:
    """Sparse ``(lik_index, lik_value)`` of the trajectory-sample likelihood.

    Parameters
    ----------
    expert_counts : array_like, shape (E, S, A)
        Visit counts of the ``E >= 1`` expert trajectories.
    generated_counts : array_like, shape (G, S, A)
        Visit counts of the ``G >= 1`` generated trajectories.

    Returns
    -------
    lik_index : ndarray of int64, shape (2, 1 + nnz)
        Column 0 is the header ``(E, G)``. Column ``1 + t`` is ``(j, s * A + a)`` for the
        ``t``-th nonzero count: candidate ``j`` (``0 .. E-1`` the expert trajectories,
        ``E .. E+G-1`` the generated ones, ascending) and the flat state-action pair.
    lik_value : ndarray of float64, shape (1, nnz)
        ``lik_value[0, t]`` is the count of column ``1 + t``.

    Only nonzero counts are stored, so ``Q*`` is read at visited pairs only (which are
    available and non-terminal: the planner's ``-inf`` at unavailable pairs is never
    touched) and a contraction costs ``O(nnz)``, not ``O((E + G) S A)``.
    """
    ce = np.asarray(expert_counts, dtype=np.float64)
    cg = np.asarray(generated_counts, dtype=np.float64)
    E, G = ce.shape[0], cg.shape[0]
    flat = np.concatenate([ce.reshape(E, -1), cg.reshape(G, -1)])
    j, pair = np.nonzero(flat)  # row-major: candidates ascending
    index = np.empty((2, 1 + j.size), dtype=np.int64)
    index[:, 0] = (E, G)
    index[0, 1:] = j
    index[1, 1:] = pair
    value = np.ascontiguousarray(flat[j, pair][None, :], dtype=np.float64)
    return index, value


@_jit
def trajectory_loglik(Q, beta, lik_index, lik_value):
    """Trajectory-sample log-likelihood, summed over the expert trajectories.

    With ``zeta_j = sum_{s,a} counts[j, s, a] Q[s, a]`` and, for each expert trajectory
    ``e``, ``logits_e = beta * [zeta_e, zeta_E, ..., zeta_{E+G-1}]``, returns
    ``sum_e logits_e[0] - logsumexp(logits_e)``.

    ``Q``: shape ``(S, A)``; ``lik_index`` (shape ``(2, 1 + nnz)``) and ``lik_value``
    (shape ``(1, nnz)``) as made by :func:`trajectory_data`. The generated candidates'
    terms are summed once, against their own maximum, and rescaled for each expert
    trajectory, so the cost is ``O(nnz + E + G)``.
    """
    A = Q.shape[1]
    E = lik_index[0, 0]
    G = lik_index[1, 0]
    zeta = np.zeros(E + G)
    for t in range(lik_value.shape[1]):
        j = lik_index[0, t + 1]
        p = lik_index[1, t + 1]
        zeta[j] += lik_value[0, t] * Q[p // A, p % A]
    m_g = -np.inf
    for i in range(E, E + G):
        if beta * zeta[i] > m_g:
            m_g = beta * zeta[i]
    s_g = 0.0  # sum_i exp(beta zeta_i - m_g) over the generated candidates, >= 1
    for i in range(E, E + G):
        s_g += np.exp(beta * zeta[i] - m_g)
    total = 0.0
    for e in range(E):
        x = beta * zeta[e]
        if x >= m_g:  # logsumexp = x + log(1 + exp(m_g - x) s_g)
            total -= np.log1p(np.exp(m_g - x) * s_g)
        else:  # logsumexp = m_g + log(exp(x - m_g) + s_g)
            total += x - m_g - np.log(np.exp(x - m_g) + s_g)
    return total


@_jit
def log_likelihood(lik_kind, Q, beta, lik_index, lik_value, action_mask):
    """Log-likelihood of the data given ``Q*`` (shape ``(S, A)``) and ``beta``.

    ``lik_kind`` is a value of :data:`LIKELIHOOD_CODES`.

    * Boltzmann (0): ``lik_index``, ``lik_value`` from :func:`boltzmann_data` (the
      distinct pairs and their counts).
    * Trajectory (1): ``lik_index``, ``lik_value`` from :func:`trajectory_data`;
      ``action_mask`` is unused (only visited, available pairs are read).
    """
    if lik_kind == 0:
        return boltzmann_loglik(Q, beta, lik_index, lik_value, action_mask)
    if lik_kind == 1:
        return trajectory_loglik(Q, beta, lik_index, lik_value)
    raise ValueError("unknown likelihood code")


class Target(NamedTuple):
    """The log posterior the walk samples, in the one order :func:`walk` takes it.

    Attributes
    ----------
    beta : float
        Rationality of the likelihood.
    prior_kind : int
        A value of :data:`PRIOR_CODES`.
    prior_scale : float
        Scale of the named prior.
    lik_kind : int
        A value of :data:`LIKELIHOOD_CODES`.
    lik_index : ndarray of int64, 2-D
    lik_value : ndarray of float64, 2-D
        The likelihood's data, as :func:`log_likelihood` reads them.
    """

    beta: float
    prior_kind: int
    prior_scale: float
    lik_kind: int
    lik_index: np.ndarray
    lik_value: np.ndarray


@_jit
def log_posterior(m, target, w, Q):
    """Log prior plus log-likelihood at ``w`` with ``Q = Q*(w)`` (``-inf`` off the support)."""
    lp = log_prior(w, target.prior_kind, target.prior_scale)
    if lp == -np.inf:
        return lp
    return lp + log_likelihood(
        target.lik_kind, Q, target.beta, target.lik_index, target.lik_value, m.action_mask
    )


@_jit
def walk(m, settings, target, idx, pi, psi, Q, logpost, delta, nmax, moves, log_u, meta, mpsi):
    """``len(moves)`` PolicyWalk iterations from the lattice point ``idx``.

    Iteration ``t`` proposes the neighbour ``idx + sign * e_k`` with ``k = moves[t] // 2``
    and ``sign = +1`` if ``moves[t]`` is odd, else ``-1`` (``moves[t]`` uniform on
    ``[0, 2K)`` gives a uniform, symmetric choice among the ``2K`` neighbours). A
    proposal off the lattice (``|idx[k]| > nmax``) or outside the prior's support is
    rejected. Otherwise ``Q*`` is found by
    :func:`~pm_birl.planning.kernels.warm_start` from the current policy and the proposal
    is accepted when ``log_u[t] < logpost' - logpost``, i.e. with probability
    ``min(1, exp(logpost' - logpost))``. A rejected proposal leaves the state as it was.

    With a memo (``meta.shape[0] >= 2``: a world of at most ``settings.dense_max_states``
    states) every evaluation of policy iteration goes through
    :func:`~pm_birl.planning.kernels.memo_warm_start`: the walk moves back and forth between
    a few policies, and one evaluated before costs a look-up instead of a dense solve. The
    result is bitwise that of ``warm_start`` (a dense solve depends on the policy alone),
    so the memo changes the cost, never a draw. An accepted ``psi`` is copied out of the
    memo, which may later replace the slot it came from.

    Parameters
    ----------
    m : MDPArrays
        The world.
    settings : SolverSettings
        Planner settings of the re-solves.
    target : Target
        The log posterior.
    idx : int64 array, shape (K,)
        Current lattice point; updated in place.
    pi, psi, Q : arrays, shapes (S,), (S, A, K), (S, A)
        Optimal policy, its successor features and ``Q*`` at ``idx * delta``.
    logpost : float
        Log posterior (up to a constant) at ``idx * delta``.
    delta : float
        Lattice step.
    nmax : int
        Largest ``|idx[k]|`` on the lattice.
    moves : int64 array, shape (n,)
    log_u : float64 array, shape (n,)
        Logs of uniform draws on ``(0, 1)``.
    meta, mpsi : float64 arrays, shapes (M, 2 + S), (M, S, A, K)
        The memo of evaluated policies (:func:`~pm_birl.planning.kernels.memo_evaluate`;
        all zeros when new), updated in place; ``M = 0`` for none.

    Returns
    -------
    tuple
        ``(pi, psi, Q, logpost, n_accepted, n_resolves, accept_prob_sum)``: the final
        state (``idx`` is updated in place), the numbers of accepted proposals and of
        planner re-solves, and the sum over iterations of ``min(1, exp(log ratio))``
        (0 for a proposal off the lattice or the prior's support).
    """
    K = idx.shape[0]
    w = np.empty(K)
    for k in range(K):
        w[k] = idx[k] * delta
    w_prop = w.copy()
    n_acc = 0
    n_res = 0
    acc_sum = 0.0
    for t in range(moves.shape[0]):
        k = moves[t] >> 1
        j = idx[k] + 1 if moves[t] & 1 else idx[k] - 1
        if j < -nmax or j > nmax:
            continue
        for c in range(K):
            w_prop[c] = w[c]
        w_prop[k] = j * delta
        if log_prior(w_prop, target.prior_kind, target.prior_scale) == -np.inf:
            continue
        if meta.shape[0] >= 2:
            pi1, psi1, Q1, steps, _, _ = memo_warm_start(m, w_prop, pi, psi, settings, meta, mpsi)
        else:
            pi1, psi1, Q1, steps = warm_start(m, w_prop, pi, psi, settings)
        if steps > 0:
            n_res += 1
        lp = log_posterior(m, target, w_prop, Q1)
        log_ratio = lp - logpost
        acc_sum += 1.0 if log_ratio >= 0.0 else np.exp(log_ratio)
        if log_u[t] < log_ratio:
            idx[k] = j
            w[k] = w_prop[k]
            pi = pi1
            psi = psi1.copy() if steps > 0 and meta.shape[0] >= 2 else psi1
            Q = Q1
            logpost = lp
            n_acc += 1
    return pi, psi, Q, logpost, n_acc, n_res, acc_sum
