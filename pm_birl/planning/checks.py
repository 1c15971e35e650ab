"""Checks of a world's planner arrays inside compiled code, where no Python check runs.

Data swapped into a compiled model (``pm.set_data``, nutpie's ``with_data``) never passes
through :class:`~pm_birl.mdp.CompiledMDP`'s validation, yet the planner indexes memory with
it. :func:`check_world` repeats, in one pass, the checks the planner relies on for memory
safety and a meaningful ``Q*``, and returns a code; :func:`raise_world_error` turns a
nonzero code into the :class:`~pm_birl.errors.WorldError` naming the array, the index and
the bound. The Op runs them when a world is not already in its policy cache.
"""

from __future__ import annotations

import numba
import numpy as np

import pm_birl._numba_cache  # noqa: F401  (numba's cache folder for these kernels)
from pm_birl._validation import MAX_MAGNITUDE
from pm_birl.errors import WorldError
from pm_birl.mdp import ROW_SUM_TOL

__all__ = ["check_world", "raise_world_error"]

_jit = numba.njit(cache=True, nogil=True)
_MAX_TEXT = f"{MAX_MAGNITUDE:g}"  # a global string: numba freezes it as a constant

#: Kinds of :func:`check_world` codes (``code = kind + 16 * index``; 0: valid).
_BAD_INDPTR_ENDS = 1
_BAD_INDPTR_ORDER = 2
_BAD_INDEX = 3
_BAD_PROB = 4
_BAD_ROW_SUM = 5
_STRAY_ROW = 6
_BAD_FEATURE = 7
_DEAD_STATE = 8
_ALL_TERMINAL = 9


@_jit
def check_world(m):
    """0 if the world arrays ``m`` are a valid MDP, else ``kind + 16 * index`` of the first fault.

    The checks of :class:`~pm_birl.mdp.CompiledMDP` that the planner relies on for memory
    safety and a meaningful ``Q*``: ``indptr`` starts at 0, ends at ``nnz`` and never
    decreases; ``0 <= indices < S``; ``probs`` finite and ``>= 0``; each row of an
    available action of a non-terminal state sums to 1 within ``ROW_SUM_TOL``, other rows
    are empty; every non-terminal state has an available action, and some state is not
    terminal; ``features`` finite and of magnitude at most
    :data:`~pm_birl._validation.MAX_MAGNITUDE` (larger ones overflow ``Q*`` to ``inf`` and
    the logp to NaN). The shapes are checked by the caller. One pass over the arrays:
    ``O(S A K + nnz)``, run only when the world is not already in the cache.
    """
    S, A, K = m.features.shape
    nnz = m.indices.shape[0]
    n_rows = S * A
    if m.indptr[0] != 0:
        return _BAD_INDPTR_ENDS
    if m.indptr[n_rows] != nnz:
        return _BAD_INDPTR_ENDS + 16 * n_rows
    for r in range(n_rows):
        lo = m.indptr[r]
        hi = m.indptr[r + 1]
        if hi < lo or hi > nnz:
            return _BAD_INDPTR_ORDER + 16 * (r + 1)
        s = r // A
        live = m.action_mask[s, r - s * A] and not m.terminal[s]
        if not live and hi > lo:
            return _STRAY_ROW + 16 * r
        total = 0.0
        for j in range(lo, hi):
            if m.indices[j] < 0 or m.indices[j] >= S:
                return _BAD_INDEX + 16 * j
            p = m.probs[j]
            if not (p >= 0.0 and p < np.inf):
                return _BAD_PROB + 16 * j
            total += p
        if live and abs(total - 1.0) > ROW_SUM_TOL:
            return _BAD_ROW_SUM + 16 * r
    n_live = 0
    for s in range(S):
        if m.terminal[s]:
            continue
        n_live += 1
        available = False
        for a in range(A):
            available = available or m.action_mask[s, a]
        if not available:
            return _DEAD_STATE + 16 * s
    if n_live == 0:
        return _ALL_TERMINAL
    i = 0
    for s in range(S):
        for a in range(A):
            for k in range(K):
                if not abs(m.features[s, a, k]) <= MAX_MAGNITUDE:  # NaN fails too
                    return _BAD_FEATURE + 16 * i
                i += 1
    return 0


@_jit
def raise_world_error(code, S, A, K, nnz):
    """Raise the :class:`~pm_birl.errors.WorldError` of a nonzero :func:`check_world` code."""
    kind = code % 16
    i = code // 16
    if kind == _BAD_INDPTR_ENDS:
        raise WorldError(
            "transition_indptr["
            + str(i)
            + "] must be "
            + ("0" if i == 0 else str(nnz))
            + " (transition_indptr has length S * A + 1 = "
            + str(S * A + 1)
            + ", starts at 0 and ends at nnz = "
            + str(nnz)
            + ")"
        )
    if kind == _BAD_INDPTR_ORDER:
        raise WorldError(
            "transition_indptr["
            + str(i)
            + "] is below transition_indptr["
            + str(i - 1)
            + "] or above nnz = "
            + str(nnz)
            + "; transition_indptr must be non-decreasing"
        )
    if kind == _BAD_INDEX:
        raise WorldError(
            "transition_indices[" + str(i) + "] is outside [0, S) = [0, " + str(S) + ")"
        )
    if kind == _BAD_PROB:
        raise WorldError(
            "transition_probs[" + str(i) + "] is NaN, infinite or negative; probabilities "
            "must be finite and >= 0"
        )
    if kind == _BAD_ROW_SUM:
        raise WorldError(
            "transition row P[s=" + str(i // A) + ", a=" + str(i % A) + ", :] does not sum "
            "to 1 within 1e-9 (ROW_SUM_TOL); the row of every available action of a "
            "non-terminal state must sum to 1"
        )
    if kind == _STRAY_ROW:
        raise WorldError(
            "transition row P[s=" + str(i // A) + ", a=" + str(i % A) + ", :] has entries but "
            "its action is unavailable or its state terminal; such rows must be empty"
        )
    if kind == _BAD_FEATURE:
        raise WorldError(
            "features["
            + str(i // (A * K))
            + ", "
            + str((i // K) % A)
            + ", "
            + str(i % K)
            + "] is NaN, infinite or of magnitude above MAX_MAGNITUDE = "
            + _MAX_TEXT
            + "; features must be finite and at most that in magnitude (larger ones "
            "overflow Q*)"
        )
    if kind == _DEAD_STATE:
        raise WorldError(
            "state "
            + str(i)
            + " is not terminal but has no available action (action_mask["
            + str(i)
            + ", :] is all False); give it an action or mark it terminal"
        )
    if kind == _ALL_TERMINAL:
        raise WorldError(
            "terminal marks all " + str(S) + " states terminal; a world needs at least one "
            "non-terminal state to act in"
        )
    raise WorldError("invalid world arrays (check code " + str(code) + ")")
