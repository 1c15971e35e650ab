"""numba kernels of policy evaluation over the CSR arrays of a CompiledMDP.

The linear system ``X = rhs_pi + discount P_pi X`` of a deterministic policy ``pi`` is
solved directly in an ``S x S`` array (:func:`evaluate_dense`, within the matrix profile of
:func:`profile_solve`; small worlds), directly in the sparse envelope of the matrix
(:func:`evaluate_envelope`: no ``S x S`` array, exact at any discount), or by Gauss-Seidel
sweeps warm-started from a known solution and stopped by their residual
(:func:`evaluate_iterative`); :func:`evaluate` picks by the world's size and, above
``dense_max_states``, by the measured cost model of :func:`choose_solver`.
:func:`successor_features` evaluates the features themselves, ``psi^pi``. Every kernel
takes the world as one :class:`~pm_birl.mdp.MDPArrays` ``m`` and the solver settings as one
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
    "AUTO",
    "DIRECT",
    "GAUSS_SEIDEL",
    "DENSE",
    "ENVELOPE_MAX_ENTRIES",
    "GS_COST_RATIO",
    "converged",
    "residual_target",
    "policy_residual",
    "envelope",
    "envelope_work",
    "evaluate_envelope",
    "gauss_seidel_work",
    "choose_solver",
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

#: ``SolverSettings.solver`` codes: pick by the cost model, the envelope's direct solve, or
#: Gauss-Seidel (worlds of at most ``dense_max_states`` states are always solved densely);
#: :func:`choose_solver` also returns :data:`DENSE`.
AUTO, DIRECT, GAUSS_SEIDEL, DENSE = 0, 1, 2, 3

#: Most stored entries of the envelope factors (float64: 64 MiB); a policy whose envelope is
#: larger is evaluated by Gauss-Seidel, whatever the cost model says.
ENVELOPE_MAX_ENTRIES = 1 << 23

#: CPU time of one predicted Gauss-Seidel multiply-add over one of the envelope's direct
#: solve: the median of 0.53 to 3.3 (0.61) over grids of 16x16 to 64x64 and random controller
#: graphs of 10^3 to 10^5 vertices, K = 8, at discounts 0.95 and 0.999, measured by
#: ``benchmarks/bench_scaling.py --only solvers`` (benchmarks/README.md, "Solver choice").
#: :func:`choose_solver` compares ``GS_COST_RATIO * gauss_seidel_work`` with the direct work.
GS_COST_RATIO = 0.6

_EPS = np.finfo(np.float64).eps


class SolverSettings(NamedTuple):
    """Settings of policy evaluation and policy iteration, in the one order the kernels take.

    Attributes
    ----------
    dense_max_states : int
        Worlds with at most this many states are evaluated by a direct solve in an ``S x S``
        array (:func:`evaluate_dense`), larger ones as ``solver`` says.
    tol : float
        Sup-norm error bound of the Gauss-Seidel evaluation: it stops at the residual
        :func:`residual_target`, ``tol * (1 - discount)``, or float64's floor.
    max_iter : int
        Most Gauss-Seidel sweeps per evaluation.
    max_policy_iter : int
        Most improvement steps of policy iteration.
    solver : int, default AUTO
        Evaluation of worlds above ``dense_max_states``: :data:`AUTO` (the cost model of
        :func:`choose_solver`), :data:`DIRECT` (:func:`evaluate_envelope`, Gauss-Seidel only
        where the envelope exceeds :data:`ENVELOPE_MAX_ENTRIES`) or :data:`GAUSS_SEIDEL`.
    """

    dense_max_states: int
    tol: float
    max_iter: int
    max_policy_iter: int
    solver: int = AUTO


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
        last = -1  # the last row that row k updated: it fills columns k+1..ck
        for i in range(k + 1, colmax[k] + 1):
            f = M[i, k]
            if f == 0.0:
                continue
            f *= inv
            M[i, k] = 0.0
            for j in range(k + 1, ck + 1):  # no branch in this loop (colmax: below)
                M[i, j] -= f * M[k, j]
            last = i
            if ck > rowmax[i]:
                rowmax[i] = ck
            for c in range(c_):
                B[i, c] -= f * B[k, c]
        for j in range(k + 1, ck + 1):
            if colmax[j] < last:
                colmax[j] = last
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
def residual_target(discount, tol, xmax, bmax):
    """The residual at which an iterative evaluation stops: ``tol * (1 - discount)``, floored.

    A residual ``r = rhs_pi + discount P_pi X - X`` bounds the error,
    ``||X - X*||_inf <= ||r||_inf / (1 - discount)`` (``P_pi`` is sub-stochastic), so
    ``||r|| <= tol (1 - discount)`` gives an error of at most ``tol``. Near ``discount = 1``
    that residual can lie below what float64 resolves for values of size ``xmax`` (at
    ``discount = 0.999`` and ``tol = 1e-12`` it would be 1e-15 for values near 1000), and a
    rule that demands it never stops; the target is then ``16 eps (xmax + bmax)``, the
    rounding of one residual evaluation, which leaves the error of a direct solve
    (``cond <= (1 + discount) / (1 - discount)`` times the rounding).
    """
    floor = 16.0 * _EPS * (xmax + bmax)
    target = tol * (1.0 - discount)
    return target if target > floor else floor


@_jit
def policy_residual(m, pi, rhs, X):
    """``max |rhs_pi + discount P_pi X - X|`` over the non-terminal states and the columns."""
    S, A, c_ = rhs.shape
    worst = 0.0
    for s in range(S):
        if m.terminal[s]:
            continue
        r = s * A + pi[s]
        for c in range(c_):
            acc = rhs[s, pi[s], c] - X[s, c]
            for j in range(m.indptr[r], m.indptr[r + 1]):
                acc += m.discount * m.probs[j] * X[m.indices[j], c]
            if abs(acc) > worst:
                worst = abs(acc)
    return worst


@_jit
def evaluate_iterative(m, pi, rhs, tol, max_iter, X0):
    """Gauss-Seidel sweeps for ``X = rhs_pi + discount P_pi X``, from ``X0``, to a residual bound.

    After a sweep that changed no entry by more than ``delta`` the residual is at most
    ``discount * delta`` (each state was updated exactly; only the entries updated after it
    in the sweep, itself included, moved since). The sweeps stop when that bound is at most
    :func:`residual_target`, so ``||X - X*||_inf <= tol`` wherever float64 can resolve it,
    at any discount: the old rule on ``delta`` alone demanded a residual of
    ``tol * (1 - discount)`` even where that was below rounding, and at ``discount = 0.999``
    ran to ``max_iter``. ``X0`` (shape ``(S, c)``) is the warm start: the solution of a
    nearby policy (the cached one) needs far fewer sweeps than zeros.

    Returns ``(X, n_sweeps)``; no ``S x S`` matrix is formed.
    """
    S, A, c_ = rhs.shape
    discount = m.discount
    X = X0.copy()
    b = _policy_rhs(m, pi, rhs)
    bmax = 0.0
    for s in range(S):
        for c in range(c_):
            if m.terminal[s]:
                X[s, c] = 0.0
            if abs(b[s, c]) > bmax:
                bmax = abs(b[s, c])
    tmp = np.empty(c_)
    n = 0
    for it in range(max_iter):
        n = it + 1
        delta = 0.0
        xmax = 0.0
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
                if abs(tmp[c]) > xmax:
                    xmax = abs(tmp[c])
                X[s, c] = tmp[c]
        if discount * delta <= residual_target(discount, tol, xmax, bmax):
            break
    return X, n


@_jit
def envelope(m, pi):
    """The envelope of ``I - discount P_pi``: ``(first, top, lo_ptr, up_ptr)``.

    ``first[i]`` is the first column of row ``i`` with a nonzero left of the diagonal (``i``
    if none), ``top[j]`` the first row of column ``j`` with a nonzero above it (``j`` if
    none); the factors of :func:`evaluate_envelope` store row ``i`` of ``L`` in
    ``lo[lo_ptr[i]:lo_ptr[i + 1]]`` (columns ``first[i]..i-1``) and column ``j`` of ``U``
    in ``up[up_ptr[j]:up_ptr[j + 1]]`` (rows ``top[j]..j-1``). Columns of terminal states
    are left out (their ``X`` is 0), so are their rows.
    """
    S = m.terminal.shape[0]
    A = m.action_mask.shape[1]
    first = np.arange(S)
    top = np.arange(S)
    for s in range(S):
        if m.terminal[s]:
            continue
        r = s * A + pi[s]
        for j in range(m.indptr[r], m.indptr[r + 1]):
            sp = m.indices[j]
            if m.terminal[sp] or m.probs[j] == 0.0:
                continue
            if sp < first[s]:
                first[s] = sp
            if s < top[sp]:
                top[sp] = s
    lo_ptr = np.zeros(S + 1, dtype=np.int64)
    up_ptr = np.zeros(S + 1, dtype=np.int64)
    for i in range(S):
        lo_ptr[i + 1] = lo_ptr[i] + i - first[i]
        up_ptr[i + 1] = up_ptr[i] + i - top[i]
    return first, top, lo_ptr, up_ptr


@_jit
def envelope_work(first, top):
    """Multiply-adds of the factorisation of :func:`evaluate_envelope` in this envelope.

    The LU factors of a matrix keep its envelope (no fill outside it), so the count is
    exact: each entry ``(i, j)`` of the factors costs the overlap of row ``i`` of ``L``
    and column ``j`` of ``U`` left of / above it.
    """
    S = first.shape[0]
    work = 0
    for k in range(S):
        for i in range(top[k], k):
            work += i - max(first[i], top[k])
        for j in range(first[k], k):
            work += j - max(first[k], top[j])
        work += k - max(first[k], top[k])
    return work


@_jit
def evaluate_envelope(m, pi, rhs):
    """Solve ``(I - discount P_pi) X = rhs_pi`` directly within the matrix envelope.

    Doolittle LU without pivoting (the matrix is strictly diagonally dominant by rows, so
    elimination is stable with growth factor <= 2, as in :func:`profile_solve`), row by row
    of ``L`` and column by column of ``U`` in the compact envelope storage of
    :func:`envelope`: memory ``O(S + envelope)`` and work :func:`envelope_work`, ``O(S b^2)``
    for a band ``b`` (a ``n x n`` grid: ``b = n``). No ``S x S`` array is formed. The result
    depends on ``pi`` alone (not on any starting point) and is exact to rounding at any
    discount: at ``discount -> 1`` it costs what it costs at 0.95.
    """
    S, A, c_ = rhs.shape
    first, top, lo_ptr, up_ptr = envelope(m, pi)
    lo = np.zeros(lo_ptr[S])
    up = np.zeros(up_ptr[S])
    diag = np.ones(S)
    for s in range(S):
        if m.terminal[s]:
            continue
        r = s * A + pi[s]
        for j in range(m.indptr[r], m.indptr[r + 1]):
            sp = m.indices[j]
            if m.terminal[sp]:
                continue
            v = m.discount * m.probs[j]
            if sp == s:
                diag[s] -= v
            elif sp < s:
                lo[lo_ptr[s] + sp - first[s]] -= v
            else:
                up[up_ptr[sp] + s - top[sp]] -= v
    for k in range(S):
        uk = up_ptr[k] - top[k]  # up[uk + i] is U[i, k]
        lk = lo_ptr[k] - first[k]  # lo[lk + j] is L[k, j]
        for i in range(top[k], k):
            acc = up[uk + i]
            li = lo_ptr[i] - first[i]
            for p in range(max(first[i], top[k]), i):
                acc -= lo[li + p] * up[uk + p]
            up[uk + i] = acc
        for j in range(first[k], k):
            acc = lo[lk + j]
            uj = up_ptr[j] - top[j]
            for p in range(max(first[k], top[j]), j):
                acc -= lo[lk + p] * up[uj + p]
            lo[lk + j] = acc / diag[j]
        acc = diag[k]
        for p in range(max(first[k], top[k]), k):
            acc -= lo[lk + p] * up[uk + p]
        diag[k] = acc
    X = _policy_rhs(m, pi, rhs)
    for k in range(S):  # L y = b, L unit lower triangular
        lk = lo_ptr[k] - first[k]
        for j in range(first[k], k):
            v = lo[lk + j]
            if v != 0.0:
                for c in range(c_):
                    X[k, c] -= v * X[j, c]
    for k in range(S - 1, -1, -1):  # U x = y, by columns
        inv = 1.0 / diag[k]
        for c in range(c_):
            X[k, c] *= inv
        uk = up_ptr[k] - top[k]
        for i in range(top[k], k):
            v = up[uk + i]
            if v != 0.0:
                for c in range(c_):
                    X[i, c] -= v * X[k, c]
    return X


@_jit
def gauss_seidel_work(m, pi, rhs, tol):
    """Predicted multiply-adds of a cold Gauss-Seidel evaluation: sweeps times sweep cost.

    The sweeps are those the contraction bound predicts from zeros, ``log(target / |b|) /
    log(discount)`` with the :func:`residual_target` of values of size ``|b| / (1 -
    discount)``; a sweep costs ``(nnz_pi + S) c`` for ``c`` columns.
    """
    S, A, c_ = rhs.shape
    nnz = 0
    bmax = 0.0
    for s in range(S):
        if m.terminal[s]:
            continue
        r = s * A + pi[s]
        nnz += m.indptr[r + 1] - m.indptr[r]
        for c in range(c_):
            if abs(rhs[s, pi[s], c]) > bmax:
                bmax = abs(rhs[s, pi[s], c])
    discount = m.discount
    if discount == 0.0 or bmax == 0.0:
        sweeps = 1.0
    else:
        target = residual_target(discount, tol, bmax / (1.0 - discount), bmax)
        sweeps = max(1.0, np.log(target / bmax) / np.log(discount))
    return sweeps * (nnz + S) * c_


@_jit
def choose_solver(m, pi, rhs, settings):
    """The evaluation of ``pi`` that :func:`evaluate` runs: DENSE, DIRECT or GAUSS_SEIDEL.

    ``DENSE`` for ``S <= settings.dense_max_states``. Above it, ``settings.solver`` unless
    it is :data:`AUTO`, where the envelope's direct solve is chosen when its exact work,
    :func:`envelope_work` plus the two triangular solves, is at most
    :data:`GS_COST_RATIO` times :func:`gauss_seidel_work` (the constant is measured, see
    :data:`GS_COST_RATIO`). An envelope of more than :data:`ENVELOPE_MAX_ENTRIES` entries
    is never factorised.
    """
    S = rhs.shape[0]
    if S <= settings.dense_max_states:
        return DENSE
    if settings.solver == GAUSS_SEIDEL:
        return GAUSS_SEIDEL
    first, top, lo_ptr, up_ptr = envelope(m, pi)
    entries = lo_ptr[S] + up_ptr[S]
    if entries > ENVELOPE_MAX_ENTRIES:
        return GAUSS_SEIDEL
    if settings.solver == DIRECT:
        return DIRECT
    direct = envelope_work(first, top) + 2.0 * entries * rhs.shape[2] + S
    if direct <= GS_COST_RATIO * gauss_seidel_work(m, pi, rhs, settings.tol):
        return DIRECT
    return GAUSS_SEIDEL


@_jit
def evaluate(m, pi, rhs, settings, X0):
    """Evaluate ``rhs`` columns by the solver of :func:`choose_solver`.

    ``X0`` (shape ``(S, c)``) starts the Gauss-Seidel evaluation (the direct solves do not
    need one, and their result depends on ``pi`` alone).
    """
    how = choose_solver(m, pi, rhs, settings)
    if how == DENSE:
        return evaluate_dense(m, pi, rhs)
    if how == DIRECT:
        return evaluate_envelope(m, pi, rhs)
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
