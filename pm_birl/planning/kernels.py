"""numba kernels of the controller-graph planner, over the CSR arrays of a CompiledMDP.

All kernels are ``nopython``, ``nogil`` and disk-cached. They take the raw arrays
(see :mod:`pm_birl.mdp` for the index conventions) and never allocate an ``S x S``
matrix except :func:`evaluate_dense`, which the callers use only for small ``S``.

Conventions: ``Q[s, a] = -inf`` for unavailable pairs and ``0`` in terminal states;
``pi[s]`` is the action slot chosen in ``s`` (0 in terminal states); the policy's value
is ``V[s] = Q[s, pi[s]]``. Successor features of a deterministic policy are

.. math:: \\psi^\\pi(s, a) = \\phi(s, a) + \\gamma \\sum_{s'} P(s' \\mid s, a)\\,
          \\psi^\\pi(s', \\pi(s')),

so that ``Q^pi = psi^pi @ w`` for the linear reward ``R = phi @ w`` (Barreto et al. 2017).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = [
    "backup",
    "greedy",
    "is_greedy",
    "value_iteration",
    "profile_solve",
    "evaluate_dense",
    "evaluate_iterative",
    "evaluate",
    "successor_features",
    "policy_iteration",
    "q_from_psi",
    "tie_tolerance",
]

_jit = numba.njit(cache=True, nogil=True)
NEG_INF = -np.inf


@_jit
def backup(indptr, indices, probs, R, action_mask, terminal, discount, V):
    """One Bellman backup ``Q = R + discount * P V``, shape ``(S, A)``."""
    S, A = R.shape
    Q = np.empty((S, A))
    for s in range(S):
        for a in range(A):
            if terminal[s]:
                Q[s, a] = 0.0
            elif not action_mask[s, a]:
                Q[s, a] = NEG_INF
            else:
                r = s * A + a
                acc = 0.0
                for j in range(indptr[r], indptr[r + 1]):
                    acc += probs[j] * V[indices[j]]
                Q[s, a] = R[s, a] + discount * acc
    return Q


@_jit
def greedy(Q, action_mask, terminal):
    """Greedy deterministic policy ``pi[s] = argmax_a Q[s, a]`` (first maximiser)."""
    S, A = Q.shape
    pi = np.zeros(S, dtype=np.int64)
    for s in range(S):
        if terminal[s]:
            continue
        best = NEG_INF
        arg = -1
        for a in range(A):
            if action_mask[s, a] and (arg < 0 or Q[s, a] > best):
                best = Q[s, a]
                arg = a
        pi[s] = arg
    return pi


@_jit
def is_greedy(Q, pi, action_mask, terminal, atol):
    """True when no available action beats ``pi`` by more than ``atol`` in any state.

    By the policy improvement theorem, ``Q = Q^pi`` and ``is_greedy`` imply that ``pi`` is
    optimal (to within ``atol / (1 - discount)``).
    """
    S, A = Q.shape
    for s in range(S):
        if terminal[s]:
            continue
        q = Q[s, pi[s]]
        for a in range(A):
            if action_mask[s, a] and Q[s, a] > q + atol:
                return False
    return True


@_jit
def value_iteration(indptr, indices, probs, R, action_mask, terminal, discount, tol, max_iter, V0):
    """Value iteration from ``V0`` until ``||V - V*||_inf <= tol`` (by the contraction bound).

    Returns ``(V, Q, n_iter)``. Stops when the sup-norm change ``delta`` satisfies
    ``discount * delta / (1 - discount) <= tol``, which bounds the distance to ``V*``.
    """
    S, A = R.shape
    V = V0.copy()
    Vn = np.empty(S)
    n_iter = 0
    for it in range(max_iter):
        n_iter = it + 1
        delta = 0.0
        for s in range(S):
            if terminal[s]:
                Vn[s] = 0.0
                continue
            best = NEG_INF
            for a in range(A):
                if not action_mask[s, a]:
                    continue
                r = s * A + a
                acc = 0.0
                for j in range(indptr[r], indptr[r + 1]):
                    acc += probs[j] * V[indices[j]]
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
    Q = backup(indptr, indices, probs, R, action_mask, terminal, discount, V)
    return V, Q, n_iter


@_jit
def _policy_rhs(pi, rhs, terminal):
    S, A, m = rhs.shape
    out = np.zeros((S, m))
    for s in range(S):
        if not terminal[s]:
            for c in range(m):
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
    m = B.shape[1]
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
            for c in range(m):
                B[i, c] -= f * B[k, c]
    for k in range(n - 1, -1, -1):
        inv = 1.0 / M[k, k]
        for c in range(m):
            acc = B[k, c]
            for j in range(k + 1, rowmax[k] + 1):
                acc -= M[k, j] * B[j, c]
            B[k, c] = acc * inv
    return B


@_jit
def evaluate_dense(pi, indptr, indices, probs, rhs, terminal, discount):
    """Solve ``(I - discount P_pi) X = rhs_pi`` directly; ``rhs[s, a, c]``, returns ``X[s, c]``.

    Terminal states have ``X = 0``. Stores an ``S x S`` matrix and costs up to ``O(S^3)``
    (much less for banded worlds, see :func:`profile_solve`): use for small ``S`` only.
    """
    S, A, m = rhs.shape
    M = np.zeros((S, S))
    rowmax = np.arange(S)
    colmax = np.arange(S)
    b = _policy_rhs(pi, rhs, terminal)
    for s in range(S):
        M[s, s] = 1.0
        if terminal[s]:
            continue
        r = s * A + pi[s]
        for j in range(indptr[r], indptr[r + 1]):
            sp = indices[j]
            if not terminal[sp]:
                M[s, sp] -= discount * probs[j]
                if sp > rowmax[s]:
                    rowmax[s] = sp
                if s > colmax[sp]:
                    colmax[sp] = s
    if profile_work(rowmax, colmax) * 8 < S * S * S:
        return profile_solve(M, b, rowmax, colmax)
    return np.linalg.solve(M, b)  # a wide profile: LAPACK's blocked LU is faster


@_jit
def evaluate_iterative(pi, indptr, indices, probs, rhs, terminal, discount, tol, max_iter, X0):
    """Gauss-Seidel sweeps for ``X = rhs_pi + discount P_pi X`` until ``tol`` from the fixed point.

    Returns ``(X, n_sweeps)``; no ``S x S`` matrix is formed.
    """
    S, A, m = rhs.shape
    X = X0.copy()
    b = _policy_rhs(pi, rhs, terminal)
    tmp = np.empty(m)
    n = 0
    for it in range(max_iter):
        n = it + 1
        delta = 0.0
        for s in range(S):
            if terminal[s]:
                continue
            r = s * A + pi[s]
            for c in range(m):
                tmp[c] = b[s, c]
            for j in range(indptr[r], indptr[r + 1]):
                sp = indices[j]
                p = discount * probs[j]
                for c in range(m):
                    tmp[c] += p * X[sp, c]
            for c in range(m):
                d = abs(tmp[c] - X[s, c])
                if d > delta:
                    delta = d
                X[s, c] = tmp[c]
        if discount == 0.0 or discount * delta <= tol * (1.0 - discount):
            break
    return X, n


@_jit
def evaluate(
    pi, indptr, indices, probs, rhs, terminal, discount, dense_max_states, tol, max_iter, X0
):
    """Evaluate ``rhs`` columns: a direct solve if ``S <= dense_max_states``, else iterative."""
    S = rhs.shape[0]
    if S <= dense_max_states:
        return evaluate_dense(pi, indptr, indices, probs, rhs, terminal, discount)
    X, _ = evaluate_iterative(
        pi, indptr, indices, probs, rhs, terminal, discount, tol, max_iter, X0
    )
    return X


@_jit
def _lift(X, indptr, indices, probs, rhs, action_mask, terminal, discount):
    """``out[s, a, c] = rhs[s, a, c] + discount * sum_s' P(s'|s,a) X[s', c]`` (0 if masked)."""
    S, A, m = rhs.shape
    out = np.zeros((S, A, m))
    for s in range(S):
        if terminal[s]:
            continue
        for a in range(A):
            if not action_mask[s, a]:
                continue
            r = s * A + a
            for c in range(m):
                out[s, a, c] = rhs[s, a, c]
            for j in range(indptr[r], indptr[r + 1]):
                p = discount * probs[j]
                sp = indices[j]
                for c in range(m):
                    out[s, a, c] += p * X[sp, c]
    return out


@_jit
def successor_features(
    pi,
    indptr,
    indices,
    probs,
    features,
    action_mask,
    terminal,
    discount,
    dense_max_states,
    tol,
    max_iter,
):
    """Successor features ``psi[s, a, k]`` of the deterministic policy ``pi``.

    ``psi`` is 0 for unavailable pairs and in terminal states.
    """
    S, A, K = features.shape
    X0 = np.zeros((S, K))
    X = evaluate(
        pi,
        indptr,
        indices,
        probs,
        features,
        terminal,
        discount,
        dense_max_states,
        tol,
        max_iter,
        X0,
    )
    return _lift(X, indptr, indices, probs, features, action_mask, terminal, discount)


@_jit
def q_from_psi(psi, w, action_mask, terminal):
    """``Q[s, a] = psi[s, a] @ w`` with ``-inf`` for unavailable pairs and 0 in terminal states."""
    S, A, K = psi.shape
    Q = np.empty((S, A))
    for s in range(S):
        for a in range(A):
            if terminal[s]:
                Q[s, a] = 0.0
            elif not action_mask[s, a]:
                Q[s, a] = NEG_INF
            else:
                acc = 0.0
                for k in range(K):
                    acc += psi[s, a, k] * w[k]
                Q[s, a] = acc
    return Q


@_jit
def improve(Q, pi, action_mask, terminal, atol):
    """Policy improvement in place: switch ``pi[s]`` where an action beats it by > ``atol``.

    Returns the number of states whose action changed.
    """
    S, A = Q.shape
    changed = 0
    for s in range(S):
        if terminal[s]:
            continue
        cur = Q[s, pi[s]] if action_mask[s, pi[s]] else NEG_INF
        best = cur
        arg = pi[s]
        for a in range(A):
            if action_mask[s, a] and Q[s, a] > best + atol:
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
def policy_iteration(
    w, pi0, indptr, indices, probs, features, action_mask, terminal, discount,
    dense_max_states, tol, max_iter, max_policy_iter,
):  # fmt: skip
    """Howard's policy iteration for ``R = features @ w``, warm-started from ``pi0``.

    Each step evaluates the successor features of the current policy exactly (dense
    solve) or to ``tol`` (Gauss-Seidel), and improves greedily with a relative tie
    tolerance, so it terminates at an optimal policy.

    Returns ``(pi, psi, Q, n_steps)`` with ``Q = psi @ w = Q*``.
    """
    S, A, K = features.shape
    pi = pi0.copy()
    for s in range(S):
        if not terminal[s] and (pi[s] < 0 or pi[s] >= A or not action_mask[s, pi[s]]):
            for a in range(A):
                if action_mask[s, a]:
                    pi[s] = a
                    break
    X = np.zeros((S, K))
    psi = np.zeros((S, A, K))
    Q = np.zeros((S, A))
    steps = 0
    for it in range(max_policy_iter):
        steps = it + 1
        X = evaluate(
            pi,
            indptr,
            indices,
            probs,
            features,
            terminal,
            discount,
            dense_max_states,
            tol,
            max_iter,
            X,
        )
        psi = _lift(X, indptr, indices, probs, features, action_mask, terminal, discount)
        Q = q_from_psi(psi, w, action_mask, terminal)
        atol = tie_tolerance(Q, tol, S > dense_max_states)
        if improve(Q, pi, action_mask, terminal, atol) == 0:
            break
    return pi, psi, Q, steps
