"""numba kernels of the controller-graph planner, over the CSR arrays of a CompiledMDP.

All kernels are ``nopython``, ``nogil`` and disk-cached. Every kernel that reads the
world takes it as one :class:`~pm_birl.mdp.MDPArrays` tuple ``m`` (first argument; see
:mod:`pm_birl.mdp` for the index conventions), and every kernel that evaluates a policy
takes its solver settings as one :class:`SolverSettings` tuple, so no kernel has its own
positional order of world arrays. No kernel allocates an ``S x S`` matrix except
:func:`evaluate_dense`, which the callers use only for small ``S``.

Conventions: ``Q[s, a] = -inf`` for unavailable pairs and ``0`` in terminal states;
``pi[s]`` is the action slot chosen in ``s`` (0 in terminal states); the policy's value
is ``V[s] = Q[s, pi[s]]``. Successor features of a deterministic policy are

.. math:: \\psi^\\pi(s, a) = \\phi(s, a) + \\gamma \\sum_{s'} P(s' \\mid s, a)\\,
          \\psi^\\pi(s', \\pi(s')),

so that ``Q^pi = psi^pi @ w`` for the linear reward ``R = phi @ w`` (Barreto et al. 2017).
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

__all__ = [
    "SolverSettings",
    "backup",
    "greedy",
    "is_greedy",
    "improve",
    "value_iteration",
    "profile_solve",
    "evaluate_dense",
    "evaluate_iterative",
    "evaluate",
    "successor_features",
    "policy_iteration",
    "warm_start",
    "q_from_psi",
    "tie_tolerance",
]

_jit = numba.njit(cache=True, nogil=True)
NEG_INF = -np.inf


class SolverSettings(NamedTuple):
    """Settings of policy evaluation and policy iteration, in the one order the kernels take.

    Attributes
    ----------
    dense_max_states : int
        Worlds with at most this many states are evaluated by a direct solve
        (:func:`evaluate_dense`), larger ones by Gauss-Seidel sweeps.
    tol : float
        Sup-norm tolerance of the Gauss-Seidel evaluation.
    max_iter : int
        Most Gauss-Seidel sweeps per evaluation.
    max_policy_iter : int
        Most improvement steps of policy iteration.
    """

    dense_max_states: int
    tol: float
    max_iter: int
    max_policy_iter: int


@_jit
def backup(m, R, V):
    """One Bellman backup ``Q = R + discount * P V``, shape ``(S, A)``."""
    S, A = R.shape
    Q = np.empty((S, A))
    for s in range(S):
        for a in range(A):
            if m.terminal[s]:
                Q[s, a] = 0.0
            elif not m.action_mask[s, a]:
                Q[s, a] = NEG_INF
            else:
                r = s * A + a
                acc = 0.0
                for j in range(m.indptr[r], m.indptr[r + 1]):
                    acc += m.probs[j] * V[m.indices[j]]
                Q[s, a] = R[s, a] + m.discount * acc
    return Q


@_jit
def greedy(m, Q):
    """Greedy deterministic policy ``pi[s] = argmax_a Q[s, a]`` (first maximiser)."""
    S, A = Q.shape
    pi = np.zeros(S, dtype=np.int64)
    for s in range(S):
        if m.terminal[s]:
            continue
        best = NEG_INF
        arg = -1
        for a in range(A):
            if m.action_mask[s, a] and (arg < 0 or Q[s, a] > best):
                best = Q[s, a]
                arg = a
        pi[s] = arg
    return pi


@_jit
def is_greedy(m, Q, pi, atol):
    """True when no available action beats ``pi`` by more than ``atol`` in any state.

    By the policy improvement theorem, ``Q = Q^pi`` and ``is_greedy`` imply that ``pi`` is
    optimal (to within ``atol / (1 - discount)``).
    """
    S, A = Q.shape
    for s in range(S):
        if m.terminal[s]:
            continue
        q = Q[s, pi[s]]
        for a in range(A):
            if m.action_mask[s, a] and Q[s, a] > q + atol:
                return False
    return True


@_jit
def value_iteration(m, R, tol, max_iter, V0):
    """Value iteration from ``V0`` until ``||V - V*||_inf <= tol`` (by the contraction bound).

    ``R[s, a]`` is the reward, shape ``(S, A)``. Returns ``(V, Q, n_iter)``. Stops when the
    sup-norm change ``delta`` satisfies ``discount * delta / (1 - discount) <= tol``, which
    bounds the distance to ``V*``.
    """
    S, A = R.shape
    discount = m.discount
    V = V0.copy()
    Vn = np.empty(S)
    n_iter = 0
    for it in range(max_iter):
        n_iter = it + 1
        delta = 0.0
        for s in range(S):
            if m.terminal[s]:
                Vn[s] = 0.0
                continue
            best = NEG_INF
            for a in range(A):
                if not m.action_mask[s, a]:
                    continue
                r = s * A + a
                acc = 0.0
                for j in range(m.indptr[r], m.indptr[r + 1]):
                    acc += m.probs[j] * V[m.indices[j]]
                q = R[s, a] + discount * acc
                if q > best:
                    best = q
            Vn[s] = best
            d = abs(best - V[s])
            if d > delta:
                delta = d
        V, Vn = Vn, V
        if discount == 0.0 or discount * delta <= tol * (1.0 - discount):
            break
    Q = backup(m, R, V)
    return V, Q, n_iter


@_jit
def _policy_rhs(m, pi, rhs):
    S, A, c_ = rhs.shape
    out = np.zeros((S, c_))
    for s in range(S):
        if not m.terminal[s]:
            for c in range(c_):
                out[s, c] = rhs[s, pi[s], c]
    return out


@_jit
def matrix_profile(M):
    """``(rowmax, colmax)``: the last nonzero column of each row and row of each column."""
    n = M.shape[0]
    rowmax = np.zeros(n, dtype=np.int64)
    colmax = np.zeros(n, dtype=np.int64)
    for i in range(n):
        for j in range(n):
            if M[i, j] != 0.0:
                if j > rowmax[i]:
                    rowmax[i] = j
                if i > colmax[j]:
                    colmax[j] = i
    return rowmax, colmax


@_jit
def profile_work(rowmax, colmax):
    """Multiply-adds of :func:`profile_solve` for a profile, if fill-in did not widen it."""
    work = 0
    for k in range(rowmax.shape[0]):
        work += (colmax[k] - k) * (rowmax[k] - k)
    return work


@_jit
def profile_solve(M, B, rowmax, colmax):
    """Solve ``M X = B`` in place by Gaussian elimination without pivoting, within the profile.

    ``M`` must be strictly diagonally dominant by rows, as ``I - discount * P_pi`` is for
    ``discount < 1``: elimination without pivoting is then stable (growth factor <= 2) and
    its Schur complements stay dominant. Work is restricted to the matrix profile (the
    columns up to the last nonzero of each row, ``rowmax``, the rows down to the last
    nonzero of each column, ``colmax``, both as given by :func:`matrix_profile`, widened by
    fill-in as elimination proceeds), so banded worlds such as grids cost ``O(S b^2)`` for band
    ``b`` instead of ``O(S^3)``. ``M`` is overwritten by ``U`` and ``B`` by ``X``.
    """
    n = M.shape[0]
    c_ = B.shape[1]
    rowmax = rowmax.copy()
    colmax = colmax.copy()
    for k in range(n):
        inv = 1.0 / M[k, k]
        ck = rowmax[k]
        for i in range(k + 1, colmax[k] + 1):
            f = M[i, k]
            if f == 0.0:
                continue
            f *= inv
            M[i, k] = 0.0
            for j in range(k + 1, ck + 1):
                M[i, j] -= f * M[k, j]
                if colmax[j] < i:
                    colmax[j] = i
            if ck > rowmax[i]:
                rowmax[i] = ck
            for c in range(c_):
                B[i, c] -= f * B[k, c]
    for k in range(n - 1, -1, -1):
        inv = 1.0 / M[k, k]
        for c in range(c_):
            acc = B[k, c]
            for j in range(k + 1, rowmax[k] + 1):
                acc -= M[k, j] * B[j, c]
            B[k, c] = acc * inv
    return B


@_jit
def evaluate_dense(m, pi, rhs):
    """Solve ``(I - discount P_pi) X = rhs_pi`` directly; ``rhs[s, a, c]``, returns ``X[s, c]``.

    Terminal states have ``X = 0``. Stores an ``S x S`` matrix and costs up to ``O(S^3)``
    (much less for banded worlds, see :func:`profile_solve`): use for small ``S`` only.
    """
    S, A, _ = rhs.shape
    M = np.zeros((S, S))
    rowmax = np.arange(S)
    colmax = np.arange(S)
    b = _policy_rhs(m, pi, rhs)
    for s in range(S):
        M[s, s] = 1.0
        if m.terminal[s]:
            continue
        r = s * A + pi[s]
        for j in range(m.indptr[r], m.indptr[r + 1]):
            sp = m.indices[j]
            if not m.terminal[sp]:
                M[s, sp] -= m.discount * m.probs[j]
                if sp > rowmax[s]:
                    rowmax[s] = sp
                if s > colmax[sp]:
                    colmax[sp] = s
    if profile_work(rowmax, colmax) * 8 < S * S * S:
        return profile_solve(M, b, rowmax, colmax)
    return np.linalg.solve(M, b)  # a wide profile: LAPACK's blocked LU is faster


@_jit
def evaluate_iterative(m, pi, rhs, tol, max_iter, X0):
    """Gauss-Seidel sweeps for ``X = rhs_pi + discount P_pi X`` until ``tol`` from the fixed point.

    Returns ``(X, n_sweeps)``; no ``S x S`` matrix is formed.
    """
    S, A, c_ = rhs.shape
    discount = m.discount
    X = X0.copy()
    b = _policy_rhs(m, pi, rhs)
    tmp = np.empty(c_)
    n = 0
    for it in range(max_iter):
        n = it + 1
        delta = 0.0
        for s in range(S):
            if m.terminal[s]:
                continue
            r = s * A + pi[s]
            for c in range(c_):
                tmp[c] = b[s, c]
            for j in range(m.indptr[r], m.indptr[r + 1]):
                sp = m.indices[j]
                p = discount * m.probs[j]
                for c in range(c_):
                    tmp[c] += p * X[sp, c]
            for c in range(c_):
                d = abs(tmp[c] - X[s, c])
                if d > delta:
                    delta = d
                X[s, c] = tmp[c]
        if discount == 0.0 or discount * delta <= tol * (1.0 - discount):
            break
    return X, n


@_jit
def evaluate(m, pi, rhs, settings, X0):
    """Evaluate ``rhs`` columns: a direct solve if ``S <= dense_max_states``, else iterative.

    ``X0`` (shape ``(S, c)``) starts the iterative evaluation.
    """
    if rhs.shape[0] <= settings.dense_max_states:
        return evaluate_dense(m, pi, rhs)
    X, _ = evaluate_iterative(m, pi, rhs, settings.tol, settings.max_iter, X0)
    return X


@_jit
def _lift(m, X, rhs):
    """``out[s, a, c] = rhs[s, a, c] + discount * sum_s' P(s'|s,a) X[s', c]`` (0 if masked)."""
    S, A, c_ = rhs.shape
    out = np.zeros((S, A, c_))
    for s in range(S):
        if m.terminal[s]:
            continue
        for a in range(A):
            if not m.action_mask[s, a]:
                continue
            r = s * A + a
            for c in range(c_):
                out[s, a, c] = rhs[s, a, c]
            for j in range(m.indptr[r], m.indptr[r + 1]):
                p = m.discount * m.probs[j]
                sp = m.indices[j]
                for c in range(c_):
                    out[s, a, c] += p * X[sp, c]
    return out


@_jit
def successor_features(m, pi, settings):
    """Successor features ``psi[s, a, k]`` of the deterministic policy ``pi``.

    ``psi`` is 0 for unavailable pairs and in terminal states.
    """
    S, A, K = m.features.shape
    X = evaluate(m, pi, m.features, settings, np.zeros((S, K)))
    return _lift(m, X, m.features)


@_jit
def q_from_psi(m, psi, w):
    """``Q[s, a] = psi[s, a] @ w`` with ``-inf`` for unavailable pairs and 0 in terminal states."""
    S, A, K = psi.shape
    Q = np.empty((S, A))
    for s in range(S):
        for a in range(A):
            if m.terminal[s]:
                Q[s, a] = 0.0
            elif not m.action_mask[s, a]:
                Q[s, a] = NEG_INF
            else:
                acc = 0.0
                for k in range(K):
                    acc += psi[s, a, k] * w[k]
                Q[s, a] = acc
    return Q


@_jit
def improve(m, Q, pi, atol):
    """Policy improvement in place: switch ``pi[s]`` where an action beats it by > ``atol``.

    Returns the number of states whose action changed.
    """
    S, A = Q.shape
    changed = 0
    for s in range(S):
        if m.terminal[s]:
            continue
        cur = Q[s, pi[s]] if m.action_mask[s, pi[s]] else NEG_INF
        best = cur
        arg = pi[s]
        for a in range(A):
            if m.action_mask[s, a] and Q[s, a] > best + atol:
                best = Q[s, a]
                arg = a
        if arg != pi[s]:
            pi[s] = arg
            changed += 1
    return changed


@_jit
def tie_tolerance(Q, tol, iterative):
    """Tolerance below which two action values tie in policy improvement.

    ``1e-12 * (1 + max |Q|)`` over the finite entries, plus ``tol`` when the policy values
    come from the iterative (Gauss-Seidel) evaluation, whose error is bounded by ``tol``.
    """
    S, A = Q.shape
    scale = 0.0
    for s in range(S):
        for a in range(A):
            if np.isfinite(Q[s, a]) and abs(Q[s, a]) > scale:
                scale = abs(Q[s, a])
    atol = 1e-12 * (1.0 + scale)
    if iterative:
        atol += tol
    return atol


@_jit
def policy_iteration(m, w, pi0, settings):
    """Howard's policy iteration for ``R = features @ w``, warm-started from ``pi0``.

    Each step evaluates the successor features of the current policy exactly (dense
    solve) or to ``settings.tol`` (Gauss-Seidel), and improves greedily with the tie
    tolerance of :func:`tie_tolerance`, so it terminates at an optimal policy. A ``pi0``
    entry that is not an available action starts from the first available one.

    Returns ``(pi, psi, Q, n_steps)`` with ``Q = psi @ w = Q*``.
    """
    S, A, K = m.features.shape
    pi = pi0.copy()
    for s in range(S):
        if not m.terminal[s] and (pi[s] < 0 or pi[s] >= A or not m.action_mask[s, pi[s]]):
            for a in range(A):
                if m.action_mask[s, a]:
                    pi[s] = a
                    break
    X = np.zeros((S, K))
    psi = np.zeros((S, A, K))
    Q = np.zeros((S, A))
    steps = 0
    iterative = S > settings.dense_max_states
    for it in range(settings.max_policy_iter):
        steps = it + 1
        X = evaluate(m, pi, m.features, settings, X)
        psi = _lift(m, X, m.features)
        Q = q_from_psi(m, psi, w)
        atol = tie_tolerance(Q, settings.tol, iterative)
        if improve(m, Q, pi, atol) == 0:
            break
    return pi, psi, Q, steps


@_jit
def warm_start(m, w, pi, psi, settings):
    """``(pi*, psi*, Q*, n_steps)`` at the reward ``features @ w``, from a known policy ``pi``.

    ``pi`` (shape ``(S,)``) is optimal for some earlier ``w`` and ``psi`` (shape
    ``(S, A, K)``) are its successor features, so ``Q^pi = psi @ w`` at the *new* ``w``
    costs one product. If ``pi`` is greedy for it within :func:`tie_tolerance`, ``pi`` is
    optimal at ``w`` (policy improvement theorem) and ``(pi, psi, Q^pi, 0)`` is returned
    with no solve. Otherwise ``pi`` is improved on that ``Q^pi`` (with the same tolerance),
    so that policy iteration starts by evaluating the improved policy, and ``n_steps >= 1``
    are the improvement steps policy iteration took from there.

    The returned ``pi``/``psi`` may be the input arrays themselves: callers must not write
    to them. Both the policy cache of :class:`~pm_birl.ops.OptimalQ` and PolicyWalk move
    between rewards through this kernel.
    """
    Q = q_from_psi(m, psi, w)
    atol = tie_tolerance(Q, settings.tol, m.features.shape[0] > settings.dense_max_states)
    if is_greedy(m, Q, pi, atol):
        return pi, psi, Q, 0
    pi1 = pi.copy()
    improve(m, Q, pi1, atol)
    return policy_iteration(m, w, pi1, settings)
