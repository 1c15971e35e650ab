"""The per-thread policy cache behind :class:`~pm_birl.ops.optimal_q.OptimalQ`.

For linear rewards ``Q^pi = psi^pi @ w``. If the cached policy ``pi`` is still greedy for
``psi^pi @ w`` at a new ``w`` then, by the policy improvement theorem, ``pi`` is optimal
for ``w`` and ``Q* = psi^pi @ w`` costs one ``S x A x K`` product: nothing is re-solved.
Otherwise policy iteration restarts from ``pi`` (a warm start, usually one or two
improvement steps; a Gauss-Seidel evaluation starts from the cached successor features too,
while the dense and envelope solves of :mod:`pm_birl.planning.evaluation` need no start and
give a result that depends on the policy alone) and the cache takes the new policy and its
successor features.

Each thread owns a directory of :data:`N_SLOTS` entries (see :mod:`pm_birl.ops._tls`). An
entry holds a copy of the world's arrays (the cache key: a hit requires them to be equal,
element by element, so ``pm.set_data`` or a second world in the same graph can never read
another world's policy), the policy and its successor features. When all slots are taken
the least recently used entry is replaced.

An entry of a world of at most ``dense_max_states`` states also holds a **memo** of the
last :func:`memo_slots` policies that policy iteration evaluated in it, with their
successor features (:func:`~pm_birl.planning.kernels.memo_warm_start`): along a sampler's
path the optimal policy moves back and forth between a few policies, and one met before
costs a look-up instead of a dense solve. The dense solve depends on the policy alone, so
the memo changes no result, to the bit.

Memory layout (8-byte words). Directory (int64): ``[n_slots, clock, hits, misses,
policy_steps, memo_found, solves, 0, slot addresses...]``. Entry (float64): a header
``[n_words, last_used, S, A, K, nnz, discount, n_memo, n_comp]`` followed by ``indptr,
indices, probs, features, action_mask, terminal, pi, psi`` and the world's condensation
``comp (S), order (S), comp_ptr (S + 1), cyclic (S)``
(:func:`~pm_birl.planning.components.condensation`, ``n_comp`` components; integers stored
exactly as float64), then the memo: ``n_memo`` rows ``[stamp, hash, pi]`` and ``n_memo``
successor features ``psi``. ``n_comp`` is 0 where no condensation was computed (worlds of
at most ``dense_max_states`` states, the only ones with a memo), -1 where it was and the
whole-world path is taken (:func:`~pm_birl.planning.components.use_components` said no),
else the number of components: the SCC path of :mod:`pm_birl.planning.components` solves
the world's cache misses.
"""

from __future__ import annotations

import functools
import hashlib
import threading
from pathlib import Path

import llvmlite.binding as llvm
import numba
import numpy as np
from numba import types

import pm_birl._numba_cache  # noqa: F401  (numba's cache folder for these kernels)
from pm_birl import mdp as _mdp
from pm_birl.mdp import MDPArrays
from pm_birl.ops import _tls
from pm_birl.planning import checks as _checks
from pm_birl.planning import components as _components
from pm_birl.planning import evaluation as _evaluation
from pm_birl.planning import kernels as _kernels
from pm_birl.planning.checks import check_world, raise_world_error
from pm_birl.planning.kernels import (
    SolverSettings,
    greedy,
    mask_unavailable,
    memo_warm_start,
    policy_iteration,
    warm_start,
)

__all__ = [
    "N_SLOTS",
    "SOLVE_SYMBOL",
    "SOLVE_SIGNATURE",
    "key",
    "register_symbol",
    "solve",
    "cache_stats",
    "memo_stats",
    "memo_slots",
    "clear_cache",
    "check_world",
    "raise_world_error",
]

N_SLOTS = 8
_DIR_HEADER = 8
_ENTRY_HEADER = 9  # ... n_memo (word 7), n_comp (word 8)
#: Gauss-Seidel sweeps per evaluation and improvement steps per solve of the Op's planner.
_MAX_ITER, _MAX_POLICY_ITER = 1_000_000, 100_000

#: Most policies memoised per entry of a dense world, and most float64 words of one memo
#: (2 MiB): ``memo_slots`` takes the fewer. Measured along PyMC NUTS paths of the survey's
#: 8x8 BIRL fits (docs/study.md): a memo of 8 / 16 / 32 / 64 answered 29 / 44 / 59 / 74%
#: of the evaluations at 4 features and 25% coverage (10 / 16 / 22 / 29% at 8 features),
#: 95-96% at 100% coverage; a look-up costs a hash of ``pi`` and one compare per slot.
_MEMO_SLOTS, _MEMO_MAX_WORDS = 64, 1 << 18

_jit = numba.njit(cache=True, nogil=True)


def _destroy_directory(ptr):  # pragma: no cover - runs when a thread exits
    addr = _tls._ptr_to_int(ptr)
    head = _tls.i64_view(addr, _DIR_HEADER)
    full = _tls.i64_view(addr, _DIR_HEADER + head[0])
    for i in range(head[0]):
        _tls.release(full[_DIR_HEADER + i])
    _tls.release(addr)


_lock = threading.Lock()


@functools.cache
def _destructor():
    # a cfunc compiles when it is built: built on first use (and disk-cached), never at import
    return numba.cfunc(types.void(types.voidptr), cache=True)(_destroy_directory)


def key() -> int:
    """Thread-specific key of the cache directory (-1 where the cache is unavailable).

    Created on the first call (this compiles, or loads from numba's disk cache, the
    directory's destructor), then the same for the life of the process.
    """
    with _lock:
        return _key()


@functools.cache
def _key() -> int:
    return _tls.make_key(_destructor()) if _tls.AVAILABLE else -1


@_jit
def _directory(key):
    addr = _tls.tls_get(key)
    if addr == 0:
        addr = _tls.alloc(_DIR_HEADER + N_SLOTS)
        if addr == 0:
            return _tls.i64_view(addr, 0), False
        _tls.tls_set(key, addr)
        d = _tls.i64_view(addr, _DIR_HEADER + N_SLOTS)
        d[0] = N_SLOTS
        return d, True
    return _tls.i64_view(addr, _DIR_HEADER + N_SLOTS), True


@_jit
def _offsets(S, A, K, nnz):
    o_indptr = _ENTRY_HEADER
    o_indices = o_indptr + S * A + 1
    o_probs = o_indices + nnz
    o_feat = o_probs + nnz
    o_mask = o_feat + S * A * K
    o_term = o_mask + S * A
    o_pi = o_term + S
    o_psi = o_pi + S
    total = o_psi + S * A * K + _SCC_WORDS * S + 1  # the condensation after psi: _scc_offset
    return o_indptr, o_indices, o_probs, o_feat, o_mask, o_term, o_pi, o_psi, total


_SCC_WORDS = 4  # comp, order, comp_ptr (S + 1 words), cyclic


@_jit
def _scc_offset(S, A, K, nnz):
    """Where the condensation (``comp, order, comp_ptr, cyclic``) starts in an entry."""
    o_psi = _offsets(S, A, K, nnz)[7]
    return o_psi + S * A * K


@_jit
def memo_slots(S, A, K, dense_max):
    """Policies memoised in the cache entry of a world of shape ``(S, A, K)``: 0 (no memo)
    above ``dense_max`` states or where fewer than 2 fit in ``_MEMO_MAX_WORDS`` words."""
    if S > dense_max:
        return 0
    n = min(_MEMO_SLOTS, _MEMO_MAX_WORDS // (2 + S + S * A * K))
    return n if n >= 2 else 0


@_jit
def _memo_views(addr, S, A, K, nnz, n_memo):
    """The memo of the entry at ``addr``: ``meta (n_memo, 2 + S)``, ``psi (n_memo, S, A, K)``."""
    total = _offsets(S, A, K, nnz)[8]
    meta = _tls.f64_view(addr + 8 * total, n_memo * (2 + S)).reshape((n_memo, 2 + S))
    o_mpsi = total + n_memo * (2 + S)
    mpsi = _tls.f64_view(addr + 8 * o_mpsi, n_memo * S * A * K).reshape((n_memo, S, A, K))
    return meta, mpsi


@_jit
def _matches(e, m):
    S, A, K = m.features.shape
    nnz = m.indices.shape[0]
    if e[2] != S or e[3] != A or e[4] != K or e[5] != nnz or e[6] != m.discount:
        return False
    o_indptr, o_indices, o_probs, o_feat, o_mask, o_term, _, _, _ = _offsets(S, A, K, nnz)
    for i in range(S * A + 1):
        if e[o_indptr + i] != m.indptr[i]:
            return False
    for j in range(nnz):
        if e[o_indices + j] != m.indices[j] or e[o_probs + j] != m.probs[j]:
            return False
    i = 0
    for s in range(S):
        if e[o_term + s] != (1.0 if m.terminal[s] else 0.0):
            return False
        for a in range(A):
            if e[o_mask + s * A + a] != (1.0 if m.action_mask[s, a] else 0.0):
                return False
            for k in range(K):
                if e[o_feat + i] != m.features[s, a, k]:
                    return False
                i += 1
    return True


@_jit
def _find(d, m):
    for i in range(d[0]):
        addr = d[_DIR_HEADER + i]
        if addr == 0:
            continue
        head = _tls.f64_view(addr, _ENTRY_HEADER)
        e = _tls.f64_view(addr, int(head[0]))
        if _matches(e, m):
            return i
    return -1


@_jit
def _store(d, slot, clock, m, pi, psi, n_memo):
    S, A, K = m.features.shape
    nnz = m.indices.shape[0]
    o_indptr, o_indices, o_probs, o_feat, o_mask, o_term, o_pi, o_psi, total = _offsets(
        S, A, K, nnz
    )
    total += n_memo * (2 + S + S * A * K)
    same_world = slot >= 0  # the slot holds this world (found by _find): keep it and its memo
    if slot < 0:
        oldest = clock + 1
        for i in range(d[0]):
            addr = d[_DIR_HEADER + i]
            if addr == 0:
                slot = i
                break
            used = _tls.f64_view(addr, _ENTRY_HEADER)[1]
            if used < oldest:
                oldest = used
                slot = i
    addr = d[_DIR_HEADER + slot]
    if addr != 0 and _tls.f64_view(addr, _ENTRY_HEADER)[0] != total:
        _tls.release(addr)
        addr = 0
        same_world = False
    if addr == 0:
        addr = _tls.alloc(total)
        d[_DIR_HEADER + slot] = addr
        if addr == 0:
            return -1
    e = _tls.f64_view(addr, total)
    if same_world:
        e[1] = clock
        i = 0
        for s in range(S):
            e[o_pi + s] = pi[s]
            for a in range(A):
                for k in range(K):
                    e[o_psi + i] = psi[s, a, k]
                    i += 1
        return slot
    e[0] = total
    e[1] = clock
    e[2] = S
    e[3] = A
    e[4] = K
    e[5] = nnz
    e[6] = m.discount
    e[7] = n_memo
    e[8] = 0.0  # no condensation yet: _store_condensation writes it
    if n_memo > 0:  # a new world: an empty memo
        meta, _ = _memo_views(addr, S, A, K, nnz, n_memo)
        meta[:, 0] = 0.0
    for i in range(S * A + 1):
        e[o_indptr + i] = m.indptr[i]
    for j in range(nnz):
        e[o_indices + j] = m.indices[j]
        e[o_probs + j] = m.probs[j]
    i = 0
    for s in range(S):
        e[o_term + s] = 1.0 if m.terminal[s] else 0.0
        e[o_pi + s] = pi[s]
        for a in range(A):
            e[o_mask + s * A + a] = 1.0 if m.action_mask[s, a] else 0.0
            for k in range(K):
                e[o_feat + i] = m.features[s, a, k]
                e[o_psi + i] = psi[s, a, k]
                i += 1
    return slot


@_jit
def _no_condensation():
    z = np.zeros(0, dtype=np.int64)
    return z, z, np.zeros(1, dtype=np.int64), np.zeros(0, dtype=np.bool_)


@_jit
def _condense(m, dense_max):
    """``(code, cond)`` of a world: its condensation
    (:func:`~pm_birl.planning.components.condensation`) when it has more than
    ``dense_max`` states, with the entry's ``code`` (0: none computed, -1: the whole-world
    path, ``n_comp > 0``: the SCC path, as
    :func:`~pm_birl.planning.components.use_components` says)."""
    S = m.features.shape[0]
    if S <= dense_max:
        return 0, _no_condensation()
    cond = _components.condensation(m)
    if _components.use_components(cond[2], S, dense_max):
        return cond[2].shape[0] - 1, cond
    return -1, cond


@_jit
def _entry_code(d, slot):
    """The condensation code in the header of ``slot``'s entry (0 for no entry)."""
    if slot < 0:
        return 0
    return int(_tls.f64_view(d[_DIR_HEADER + slot], _ENTRY_HEADER)[8])


@_jit
def _entry_condensation(d, slot, m, n):
    """The condensation of ``n > 0`` components stored in ``slot``'s entry (copies)."""
    S, A, K = m.features.shape
    addr = d[_DIR_HEADER + slot]
    e = _tls.f64_view(addr, int(_tls.f64_view(addr, _ENTRY_HEADER)[0]))
    o = _scc_offset(S, A, K, m.indices.shape[0])
    comp = np.empty(S, dtype=np.int64)
    order = np.empty(S, dtype=np.int64)
    comp_ptr = np.empty(n + 1, dtype=np.int64)
    cyclic = np.empty(n, dtype=np.bool_)
    for s in range(S):
        comp[s] = int(e[o + s])
        order[s] = int(e[o + S + s])
    for c in range(n + 1):
        comp_ptr[c] = int(e[o + 2 * S + c])
    for c in range(n):
        cyclic[c] = e[o + 3 * S + 1 + c] != 0.0
    return comp, order, comp_ptr, cyclic


@_jit
def _store_condensation(d, slot, m, code, cond):
    """Write ``code`` (see :func:`_condense`) and, for the SCC path, ``cond`` into the
    entry of ``slot`` (just stored by :func:`_store`); a ``cond`` of no states keeps the
    entry's stored condensation (the same world's)."""
    if slot < 0:
        return
    S, A, K = m.features.shape
    addr = d[_DIR_HEADER + slot]
    head = _tls.f64_view(addr, _ENTRY_HEADER)
    head[8] = code
    if code <= 0 or cond[0].shape[0] != S:
        return
    e = _tls.f64_view(addr, int(head[0]))
    o = _scc_offset(S, A, K, m.indices.shape[0])
    comp, order, comp_ptr, cyclic = cond
    for s in range(S):
        e[o + s] = comp[s]
        e[o + S + s] = order[s]
    for c in range(code + 1):
        e[o + 2 * S + c] = comp_ptr[c]
    for c in range(code):
        e[o + 3 * S + 1 + c] = 1.0 if cyclic[c] else 0.0


@_jit
def _load(d, slot, m):
    """The cached policy of ``slot`` (a copy) and its successor features (a view of the entry).

    The view is read before anything is stored again, and copied out by the caller.
    """
    S, A, K = m.features.shape
    _, _, _, _, _, _, o_pi, o_psi, total = _offsets(S, A, K, m.indices.shape[0])
    addr = d[_DIR_HEADER + slot]
    e = _tls.f64_view(addr, total)
    pi = np.empty(S, dtype=np.int64)
    for s in range(S):
        pi[s] = int(e[o_pi + s])
    psi = _tls.f64_view(addr + 8 * o_psi, S * A * K).reshape((S, A, K))
    return pi, psi


@_jit
def _myopic_policy(m, w):
    S, A, K = m.features.shape
    R = np.zeros((S, A))
    for s in range(S):
        for a in range(A):
            for k in range(K):
                R[s, a] += m.features[s, a, k] * w[k]
    return greedy(m, R)


@_jit
def _solve_uncached(m, w, settings):
    code, cond = _condense(m, settings.dense_max_states)
    if code > 0:
        _, psi, Q, _ = _components.solve_components(m, w, cond, settings)
        return mask_unavailable(m, Q, 0.0), psi
    _, psi, Q, _ = policy_iteration(m, w, _myopic_policy(m, w), settings)
    return mask_unavailable(m, Q, 0.0), psi


@_jit
def _solve(key, use_cache, m, w, dense_max, tol):
    """:func:`solve`, whether ``psi`` is a view of the cache (to be copied at once), and the
    :func:`check_world` code (nonzero: nothing was solved, ``Q`` and ``psi`` are empty).

    The world is checked only when it is not in the cache: an entry is used only if its
    arrays equal the world's element by element, and only checked worlds are stored.
    """
    settings = SolverSettings(dense_max, tol, _MAX_ITER, _MAX_POLICY_ITER, _kernels.AUTO)
    S, A, K = m.features.shape
    if not use_cache or key < 0:
        code = check_world(m)
        if code != 0:
            return np.empty((0, 0)), np.empty((0, 0, 0)), False, code
        Q, psi = _solve_uncached(m, w, settings)
        return Q, psi, False, 0
    d, ok = _directory(key)
    if not ok:  # out of memory for the directory: solve without the cache
        code = check_world(m)
        if code != 0:
            return np.empty((0, 0)), np.empty((0, 0, 0)), False, code
        Q, psi = _solve_uncached(m, w, settings)
        return Q, psi, False, 0
    slot = _find(d, m)
    if slot < 0:
        code = check_world(m)
        if code != 0:
            return np.empty((0, 0)), np.empty((0, 0, 0)), False, code
    d[1] += 1
    clock = d[1]
    n_memo = memo_slots(S, A, K, dense_max)
    code = _entry_code(d, slot)
    if slot >= 0 and code > 0 and S > dense_max:  # the SCC path (pm_birl.planning.components)
        pi0, psi0 = _load(d, slot, m)
        hit, Q = _components.still_optimal(m, w, pi0, psi0, settings)
        if hit:
            _tls.f64_view(d[_DIR_HEADER + slot], _ENTRY_HEADER)[1] = clock
            d[2] += 1
            return mask_unavailable(m, Q, 0.0), psi0, True, 0
        cond = _entry_condensation(d, slot, m, code)
        pi, psi, Q, steps = _components.solve_components(m, w, cond, settings)
        steps += 1  # the solve itself, as warm_start counts its first improvement
        solved = steps
    elif slot >= 0:
        pi0, psi0 = _load(d, slot, m)
        addr = d[_DIR_HEADER + slot]
        if n_memo > 0 and _tls.f64_view(addr, _ENTRY_HEADER)[7] == n_memo:
            meta, mpsi = _memo_views(addr, S, A, K, m.indices.shape[0], n_memo)
            pi, psi, Q, steps, solved, found = memo_warm_start(
                m, w, pi0, psi0, settings, meta, mpsi
            )
            d[5] += found
        else:
            pi, psi, Q, steps = warm_start(m, w, pi0, psi0, settings)
            solved = steps
        if steps == 0:
            _tls.f64_view(addr, _ENTRY_HEADER)[1] = clock
            d[2] += 1
            return mask_unavailable(m, Q, 0.0), psi, True, 0
        if code == 0:
            code, cond = _condense(m, dense_max)
        else:
            cond = _no_condensation()  # the entry's own is kept
    else:
        code, cond = _condense(m, dense_max)
        if code > 0:
            pi, psi, Q, steps = _components.solve_components(m, w, cond, settings)
            steps += 1
        else:
            pi, psi, Q, steps = policy_iteration(m, w, _myopic_policy(m, w), settings)
        solved = steps
    d[3] += 1
    d[4] += steps
    d[6] += solved
    slot = _store(d, slot, clock, m, pi, psi, n_memo)
    _store_condensation(d, slot, m, code, cond)
    return mask_unavailable(m, Q, 0.0), psi, True, 0


@_jit
def solve(key, use_cache, m, w, dense_max, tol):
    """``(Q*, psi)`` for ``R = features @ w``, through the calling thread's cache if ``use_cache``.

    ``m`` is the world's :class:`~pm_birl.mdp.MDPArrays`, ``w`` the weights (shape
    ``(K,)``), ``key`` the cache's thread-specific key (:func:`key`). A cached policy of
    the same world is moved to ``w`` by :func:`~pm_birl.planning.kernels.warm_start`; a
    world not in the cache is solved by policy iteration from the myopic policy.

    ``Q*[s, a]`` is returned with 0 (not ``-inf``) for unavailable pairs and terminal
    states, so that it can be multiplied and differentiated safely; ``psi[s, a, k]`` are
    the successor features of the optimal policy found (arrays of their own).

    Raises :class:`~pm_birl.errors.WorldError` naming the array, the index and the bound
    where the arrays are not a valid MDP (:func:`check_world`: CSR structure, indices,
    probabilities and row sums, a non-terminal state without an action or no non-terminal
    state, features NaN, infinite or above ``MAX_MAGNITUDE``); the shapes of ``m`` must
    agree (the Op checks them).
    """
    Q, psi, view, code = _solve(key, use_cache, m, w, dense_max, tol)
    if code != 0:
        S, A, K = m.features.shape
        raise_world_error(code, S, A, K, m.indices.shape[0])
    return Q, psi.copy() if view else psi


@_jit
def _stats(key):
    if key < 0:
        return 0, 0, 0, 0
    addr = _tls.tls_get(key)
    if addr == 0:
        return 0, 0, 0, 0
    d = _tls.i64_view(addr, _DIR_HEADER + N_SLOTS)
    used = 0
    for i in range(d[0]):
        if d[_DIR_HEADER + i] != 0:
            used += 1
    return d[2], d[3], d[4], used


@_jit
def _memo_stats(key):
    if key < 0:
        return 0, 0
    addr = _tls.tls_get(key)
    if addr == 0:
        return 0, 0
    d = _tls.i64_view(addr, _DIR_HEADER + N_SLOTS)
    return d[5], d[6]


@_jit
def _clear(key):
    if key < 0:
        return
    addr = _tls.tls_get(key)
    if addr == 0:
        return
    d = _tls.i64_view(addr, _DIR_HEADER + N_SLOTS)
    for i in range(d[0]):
        _tls.release(d[_DIR_HEADER + i])
        d[_DIR_HEADER + i] = 0
    for i in range(1, _DIR_HEADER):
        d[i] = 0


#: C signature of :func:`_solve_c`: ``(key, use_cache, w, features, S, A, K, indptr,
#: indices, nnz, probs, action_mask, terminal, discount, dense_max, tol, Q_out, psi_out)``,
#: returning the :func:`check_world` code (0: ``Q_out`` and ``psi_out`` written).
SOLVE_SIGNATURE = types.int64(
    types.int64, types.int64, types.voidptr, types.voidptr, types.int64, types.int64, types.int64,
    types.voidptr, types.voidptr, types.int64, types.voidptr, types.voidptr, types.voidptr,
    types.float64, types.int64, types.float64, types.voidptr, types.voidptr,
)  # fmt: skip


def _solve_c(key, use_cache, w_p, feat_p, S, A, K, indptr_p, indices_p, nnz, probs_p, mask_p,
             term_p, discount, dense_max, tol, q_out, psi_out):  # fmt: skip
    """C-ABI entry point of :func:`solve`: raw pointers in, ``Q`` and ``psi`` written out.

    Returns the :func:`check_world` code: a cfunc cannot raise, so the caller raises
    (:func:`raise_world_error`); nothing is written where it is nonzero.
    """
    m = MDPArrays(
        numba.carray(indptr_p, (S * A + 1,), np.int64),
        numba.carray(indices_p, (nnz,), np.int64),
        numba.carray(probs_p, (nnz,), np.float64),
        numba.carray(feat_p, (S, A, K), np.float64),
        numba.carray(mask_p, (S, A), np.bool_),
        numba.carray(term_p, (S,), np.bool_),
        discount,
    )
    w = numba.carray(w_p, (K,), np.float64)
    Q, psi, _, code = _solve(key, use_cache != 0, m, w, dense_max, tol)  # psi copied out
    if code != 0:
        return code
    Qo = numba.carray(q_out, (S, A), np.float64)
    psio = numba.carray(psi_out, (S, A, K), np.float64)
    Qo[:, :] = Q
    psio[:, :, :] = psi
    return 0


_SOURCE_HASH = hashlib.sha256(
    b"".join(
        Path(mod.__file__).read_bytes()
        for mod in (_tls, _kernels, _evaluation, _checks, _mdp, _components)
    )
    + Path(__file__).read_bytes()
).hexdigest()[:16]

#: Process-wide symbol under which :func:`_solve_c` is registered with LLVM (by
#: :func:`register_symbol`). Compiled model graphs call the planner through this symbol
#: (``types.ExternalFunction``), so the planner's machine code is linked once, not
#: re-optimised into every logp function, and the graphs stay disk-cacheable (the symbol,
#: unlike an address, is the same in every process). The name carries a hash of the
#: kernels' source, so a stale cached graph can never call a changed planner.
SOLVE_SYMBOL = f"pm_birl_optimal_q_{_SOURCE_HASH}"


@functools.cache
def _solve_cfunc():
    return numba.cfunc(SOLVE_SIGNATURE, cache=True)(_solve_c)


def register_symbol() -> str:
    """Build :func:`_solve_c` (on the first call) and register it as :data:`SOLVE_SYMBOL`.

    Called when an ``OptimalQ`` node is compiled to numba, before its graph is linked; the
    cfunc is compiled, or loaded from numba's disk cache, then and not at import.
    """
    with _lock:
        if llvm.address_of_symbol(SOLVE_SYMBOL) is None:
            llvm.add_symbol(SOLVE_SYMBOL, _solve_cfunc().address)
    return SOLVE_SYMBOL


def __getattr__(name: str):
    if name == "KEY":  # the key is made on first use, not at import
        return key()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def cache_stats() -> dict[str, int]:
    """Counters of the calling thread's policy cache.

    Returns
    -------
    dict
        ``hits`` (evaluations answered from a cached policy), ``misses`` (evaluations
        that ran policy iteration), ``policy_steps`` (improvement steps those runs took)
        and ``entries`` (worlds currently cached).
    """
    hits, misses, steps, used = _stats(key())
    return {
        "hits": int(hits),
        "misses": int(misses),
        "policy_steps": int(steps),
        "entries": int(used),
    }


def memo_stats() -> dict[str, int]:
    """Evaluations of policy iteration in the calling thread's cache, by how they were done.

    Returns
    -------
    dict
        ``solves`` (policies evaluated by a solve, in the cache's misses) and ``memo_hits``
        (policies answered by the memo of a dense world's entry instead,
        :func:`~pm_birl.planning.kernels.memo_warm_start`). Reset by :func:`clear_cache`.
    """
    found, solves = _memo_stats(key())
    return {"solves": int(solves), "memo_hits": int(found)}


def clear_cache() -> None:
    """Empty the calling thread's policy cache and reset its counters."""
    _clear(key())
