"""numba kernels of policy evaluation over the CSR arrays of a CompiledMDP.

The linear system ``X = rhs_pi + discount P_pi X`` of a deterministic policy ``pi`` is
solved directly (:func:`evaluate_dense`, within the matrix profile of
:func:`profile_solve`) or by Gauss-Seidel sweeps (:func:`evaluate_iterative`);
:func:`evaluate` picks by the world's size, and :func:`successor_features` evaluates the
features themselves, ``psi^pi``. Every kernel takes the world as one
:class:`~pm_birl.mdp.MDPArrays` ``m`` and the solver settings as one
:class:`SolverSettings`; :mod:`pm_birl.planning.kernels` builds policy iteration on them
(and re-exports them). ``rhs[s, a, c]`` has one column ``c`` per quantity evaluated,
``X[s, c]`` is 0 in terminal states.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

import pm_birl._numba_cache  # noqa: F401  (numba's cache folder for these kernels)

__all__ = [
    "SolverSettings",
    "converged",
    "matrix_profile",
    "profile_work",
    "profile_solve",
    "evaluate_dense",
    "evaluate_iterative",
    "evaluate",
    "lift",
    "successor_features",
]

_jit = numba.njit(cache=True, nogil=True)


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
def converged(discount, delta, tol):
    """The contraction bound: a sweep that changed values by ``delta`` is within ``tol``.

    ``discount * delta / (1 - discount)`` bounds the distance of the new values to the
    fixed point of a ``discount``-contraction.
    """
    return discount == 0.0 or discount * delta <= tol * (1.0 - discount)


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
        if converged(discount, delta, tol):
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
def lift(m, X, rhs):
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
    return lift(m, X, m.features)
