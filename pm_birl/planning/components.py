"""The planner in the order of the world's strongly connected components (numba kernels).

The *graph* of a world joins ``s`` to ``s'`` when some available action of ``s`` reaches
``s'`` with a positive probability (the union of the transition supports). Its
condensation (:func:`condensation`: Tarjan's algorithm, iterative) orders the strongly
connected components so that every edge leaves a component for one listed *before* it
(sinks first, a reverse topological order). Solved in that order, each component sees
its successors outside itself as constants:

* a component that is one state without a self-loop (every state of a DAG, and all but
  the last slice of a time-expanded graph, ``pm_birl.worlds.navigation.timed``) is solved
  by one backup, ``Q[s, a] = r[s, a] + discount * sum_s' P(s' | s, a) V[s']``, its action
  the first maximiser, and its successor features ``X[s] = phi[s, pi(s)] + discount *
  sum P X[s']``; no evaluation, no improvement step;
* a cyclic component is solved by the existing policy iteration
  (:func:`~pm_birl.planning.kernels.policy_iteration`) restricted to it
  (:func:`_block`: its own transitions, sub-stochastic, and the features
  ``phi[s, a] + discount * sum_{s' outside} P X[s']``, whose reward ``@ w`` holds the
  outside values), each of its evaluations the dense, envelope or Gauss-Seidel solve
  of :mod:`pm_birl.planning.evaluation` on the component alone.

The policy found is then made canonical exactly as
:func:`~pm_birl.planning.kernels.canonical` makes policy iteration's (the lowest action
within :func:`~pm_birl.planning.kernels.tie_tolerance` of the best, the tolerance of the
*whole* world), and re-evaluated in the same order where that changed it
(:func:`evaluate_components`), so ``pi``, ``Q*`` and ``psi`` equal policy iteration's on
the whole world (to rounding; tests/planning/test_components.py).

:func:`use_components` says when this pays (the rule and its measurement are in its
docstring): worlds of more than ``dense_max_states`` states whose largest component
holds at most :data:`COMPONENT_MAX_FRACTION` of the states. A world that is one big
component (a grid) keeps the whole-world path unchanged.
"""

from __future__ import annotations

import numba
import numpy as np

import pm_birl._numba_cache  # noqa: F401  (numba's cache folder for these kernels)
from pm_birl.mdp import MDPArrays
from pm_birl.planning.evaluation import evaluate, lift
from pm_birl.planning.kernels import (
    NEG_INF,
    canonical_policy,
    greedy,
    greedy_action,
    is_greedy,
    mask_unavailable,
    policy_iteration,
    q_from_psi,
    tie_tolerance,
)

__all__ = [
    "COMPONENT_MAX_FRACTION",
    "condensation",
    "use_components",
    "evaluate_components",
    "solve_components",
    "still_optimal",
    "warm_start_components",
]

_jit = numba.njit(cache=True, nogil=True)

#: The SCC path is taken when the largest strongly connected component holds at most this
#: share of the states (and the world has more than ``dense_max_states`` states); measured
#: by ``benchmarks/bench_timed_planner.py --only crossover`` (see :func:`use_components`).
COMPONENT_MAX_FRACTION = 0.5


@_jit
def condensation(m):
    """The strongly connected components of the world's graph, sinks first.

    Tarjan's algorithm with an explicit stack (no recursion), ``O(S + nnz)``. The edges of
    ``s`` are its available rows' successors of positive probability (the rows of ``s``
    are contiguous in the CSR arrays: ``indptr[s * A] : indptr[s * A + A]``).

    Returns
    -------
    comp : ndarray of int64, shape (S,)
        The component of each state; component ``c`` is listed before every component
        with an edge into it (a reverse topological order of the condensation).
    order : ndarray of int64, shape (S,)
        The states grouped by component, in component order; within a cyclic component
        by increasing state index (the order the envelope solve of the block keeps).
    comp_ptr : ndarray of int64, shape (n_comp + 1,)
        Component ``c`` is ``order[comp_ptr[c]:comp_ptr[c + 1]]``.
    cyclic : ndarray of bool, shape (n_comp,)
        True for a component of more than one state or of one state with a self-loop.
    """
    S = m.terminal.shape[0]
    A = m.action_mask.shape[1]
    index = np.full(S, -1, dtype=np.int64)
    low = np.zeros(S, dtype=np.int64)
    on_stack = np.zeros(S, dtype=np.bool_)
    stack = np.empty(S, dtype=np.int64)
    call_v = np.empty(S, dtype=np.int64)
    call_e = np.empty(S, dtype=np.int64)
    comp = np.full(S, -1, dtype=np.int64)
    order = np.empty(S, dtype=np.int64)
    comp_ptr = np.zeros(S + 1, dtype=np.int64)
    cyclic = np.zeros(S, dtype=np.bool_)
    counter = 0
    sp = 0
    pos = 0
    n_comp = 0
    for root in range(S):
        if index[root] >= 0:
            continue
        index[root] = counter
        low[root] = counter
        counter += 1
        stack[sp] = root
        sp += 1
        on_stack[root] = True
        call_v[0] = root
        call_e[0] = m.indptr[root * A]
        depth = 1
        while depth > 0:
            v = call_v[depth - 1]
            e = call_e[depth - 1]
            if e < m.indptr[v * A + A]:
                call_e[depth - 1] = e + 1
                if m.probs[e] <= 0.0:
                    continue
                u = m.indices[e]
                if index[u] < 0:
                    index[u] = counter
                    low[u] = counter
                    counter += 1
                    stack[sp] = u
                    sp += 1
                    on_stack[u] = True
                    call_v[depth] = u
                    call_e[depth] = m.indptr[u * A]
                    depth += 1
                elif on_stack[u] and index[u] < low[v]:
                    low[v] = index[u]
                continue
            if low[v] == index[v]:
                start = pos
                while True:
                    sp -= 1
                    x = stack[sp]
                    on_stack[x] = False
                    comp[x] = n_comp
                    order[pos] = x
                    pos += 1
                    if x == v:
                        break
                size = pos - start
                cyc = size > 1
                if not cyc:
                    for j in range(m.indptr[v * A], m.indptr[v * A + A]):
                        if m.indices[j] == v and m.probs[j] > 0.0:
                            cyc = True
                            break
                if size > 1:
                    order[start:pos] = np.sort(order[start:pos])
                cyclic[n_comp] = cyc
                n_comp += 1
                comp_ptr[n_comp] = pos
            depth -= 1
            if depth > 0:
                p = call_v[depth - 1]
                if low[v] < low[p]:
                    low[p] = low[v]
    return comp, order, comp_ptr[: n_comp + 1].copy(), cyclic[:n_comp].copy()


@_jit
def use_components(comp_ptr, S, dense_max_states):
    """Whether the SCC path pays: ``S > dense_max_states`` and the largest component holds
    at most :data:`COMPONENT_MAX_FRACTION` of the states.

    Worlds of at most ``dense_max_states`` states keep the dense path. Above it, the SCC
    path replaces every evaluation of the whole world by one backup per acyclic state and
    an evaluation per cyclic component; its overhead (the condensation, copying each
    cyclic component's arrays) is ``O(S A K + nnz)``. Measured
    (``benchmarks/bench_timed_planner.py --only crossover``: layered random controller
    graphs of 2000 states, A = 6, K = 4, with one cyclic block of a growing share of the
    states; both paths from the myopic policy, as the Op's solve of a new world; 2 shared
    cores at load 11-12), the SCC path's gain over whole-world policy iteration was 86x
    at a 2% block, 3.4x at 10%, 2.3-2.6x at 25-40%, 2.1x at 50%, 1.5x at 60%, and
    0.98-1.3x from 75% to 99% (within the noise of 1): :data:`COMPONENT_MAX_FRACTION` =
    0.5 keeps the path where it gains at least 2x and leaves worlds that are mostly one
    component (a grid and its goal: 99.6%) on the whole-world path, unchanged
    (benchmarks/README.md, "Timed planner").
    """
    if S <= dense_max_states:
        return False
    n = comp_ptr.shape[0] - 1
    if n <= 1:
        return False
    largest = 0
    for c in range(n):
        size = comp_ptr[c + 1] - comp_ptr[c]
        if size > largest:
            largest = size
    return largest <= COMPONENT_MAX_FRACTION * S


@_jit
def _block(m, states, loc, X):
    """The world restricted to the cyclic component ``states`` (sorted), as ``MDPArrays``.

    ``loc[s]`` is ``s``'s position in ``states`` for the component's states and ``-1``
    elsewhere (set by the caller). Its rows keep the transitions inside the component
    (sub-stochastic); its features are ``phi[s, a] + discount * sum_{s' outside} P(s' |
    s, a) X[s']``, the successor features of the outside states ``X`` (solved before)
    folded in as constants, so that ``Q`` of the block at ``w`` is the world's.
    """
    S, A, K = m.features.shape
    n = states.shape[0]
    indptr = np.zeros(n * A + 1, dtype=np.int64)
    nnz = 0
    for i in range(n):
        s = states[i]
        for a in range(A):
            r = s * A + a
            for j in range(m.indptr[r], m.indptr[r + 1]):
                if loc[m.indices[j]] >= 0:
                    nnz += 1
            indptr[i * A + a + 1] = nnz
    indices = np.empty(nnz, dtype=np.int64)
    probs = np.empty(nnz)
    features = np.zeros((n, A, K))
    mask = np.zeros((n, A), dtype=np.bool_)
    q = 0
    for i in range(n):
        s = states[i]
        for a in range(A):
            mask[i, a] = m.action_mask[s, a]
            if not mask[i, a]:
                continue
            for k in range(K):
                features[i, a, k] = m.features[s, a, k]
            r = s * A + a
            for j in range(m.indptr[r], m.indptr[r + 1]):
                sp = m.indices[j]
                if loc[sp] >= 0:
                    indices[q] = loc[sp]
                    probs[q] = m.probs[j]
                    q += 1
                elif not m.terminal[sp]:
                    p = m.discount * m.probs[j]
                    for k in range(K):
                        features[i, a, k] += p * X[sp, k]
    terminal = np.zeros(n, dtype=np.bool_)
    return MDPArrays(indptr, indices, probs, features, mask, terminal, m.discount)


@_jit
def _backup_state(m, s, a, X):
    """``X[s] = phi[s, a] + discount * sum P(s' | s, a) X[s']`` in place."""
    A = m.action_mask.shape[1]
    K = m.features.shape[2]
    for k in range(K):
        X[s, k] = m.features[s, a, k]
    r = s * A + a
    for j in range(m.indptr[r], m.indptr[r + 1]):
        sp = m.indices[j]
        if m.terminal[sp]:
            continue
        p = m.discount * m.probs[j]
        for k in range(K):
            X[s, k] += p * X[sp, k]


@_jit
def evaluate_components(m, pi, cond, settings, X0):
    """Successor features ``X[s, k]`` of the states under ``pi``, component by component.

    ``cond`` is :func:`condensation`'s ``(comp, order, comp_ptr, cyclic)``. An acyclic
    state costs one backup; a cyclic component is evaluated by
    :func:`~pm_birl.planning.evaluation.evaluate` on :func:`_block` (``X0`` restricted to
    it starts a Gauss-Seidel evaluation). Returns ``X`` (shape ``(S, K)``, 0 at terminal
    states), as :func:`~pm_birl.planning.evaluation.evaluate` of the whole world does.
    """
    comp, order, comp_ptr, cyclic = cond
    S, A, K = m.features.shape
    X = np.zeros((S, K))
    loc = np.full(S, -1, dtype=np.int64)
    for c in range(comp_ptr.shape[0] - 1):
        lo, hi = comp_ptr[c], comp_ptr[c + 1]
        if not cyclic[c]:
            s = order[lo]
            if not m.terminal[s]:
                _backup_state(m, s, pi[s], X)
            continue
        states = order[lo:hi]
        n = hi - lo
        for i in range(n):
            loc[states[i]] = i
        sub = _block(m, states, loc, X)
        pis = np.empty(n, dtype=np.int64)
        X0s = np.empty((n, K))
        for i in range(n):
            pis[i] = pi[states[i]]
            for k in range(K):
                X0s[i, k] = X0[states[i], k]
        Xs = evaluate(sub, pis, sub.features, settings, X0s)
        for i in range(n):
            loc[states[i]] = -1
            for k in range(K):
                X[states[i], k] = Xs[i, k]
    return X


@_jit
def _lift_state(m, s, X, w, psi, Q):
    """``psi[s, a] = phi[s, a] + discount * sum P(s' | s, a) X[s']`` and ``Q[s, a] = psi[s,
    a] @ w`` for the available actions of ``s``: :func:`~pm_birl.planning.evaluation.lift`
    and :func:`~pm_birl.planning.kernels.q_from_psi` of one state, in their order of
    operations (so the same numbers)."""
    A = m.action_mask.shape[1]
    K = m.features.shape[2]
    for a in range(A):
        if not m.action_mask[s, a]:
            continue
        r = s * A + a
        for k in range(K):
            psi[s, a, k] = m.features[s, a, k]
        for j in range(m.indptr[r], m.indptr[r + 1]):
            p = m.discount * m.probs[j]
            sp = m.indices[j]
            for k in range(K):
                psi[s, a, k] += p * X[sp, k]
        acc = 0.0
        for k in range(K):
            acc += psi[s, a, k] * w[k]
        Q[s, a] = acc


@_jit
def _optimal_components(m, w, cond, settings):
    """An optimal policy, component by component, with its successor features.

    Returns ``(pi, X, psi, Q, steps)``: ``X[s] = psi[s, pi[s]]``, ``psi`` and ``Q = psi @
    w`` as :func:`~pm_birl.planning.evaluation.lift` and
    :func:`~pm_birl.planning.kernels.q_from_psi` give them (``-inf`` off the available
    pairs, 0 at terminal states), ``steps`` the improvement steps of the cyclic
    components in all. An acyclic state's row of ``psi`` is computed once, and its
    action is the first maximiser of that row's ``Q``.
    """
    comp, order, comp_ptr, cyclic = cond
    S, A, K = m.features.shape
    X = np.zeros((S, K))
    psi = np.zeros((S, A, K))
    Q = np.zeros((S, A))
    pi = np.zeros(S, dtype=np.int64)
    loc = np.full(S, -1, dtype=np.int64)
    steps = 0
    for c in range(comp_ptr.shape[0] - 1):
        lo, hi = comp_ptr[c], comp_ptr[c + 1]
        if not cyclic[c]:
            s = order[lo]
            if m.terminal[s]:
                continue
            _lift_state(m, s, X, w, psi, Q)
            arg = greedy_action(m, Q, s)
            pi[s] = arg
            for k in range(K):
                X[s, k] = psi[s, arg, k]
            continue
        states = order[lo:hi]
        n = hi - lo
        for i in range(n):
            loc[states[i]] = i
        sub = _block(m, states, loc, X)
        R = np.zeros((n, A))
        for i in range(n):
            for a in range(A):
                for k in range(K):
                    R[i, a] += sub.features[i, a, k] * w[k]
        pis, psis, _, n_steps = policy_iteration(sub, w, greedy(sub, R), settings)
        steps += n_steps
        for i in range(n):
            s = states[i]
            loc[s] = -1
            pi[s] = pis[i]
            for k in range(K):
                X[s, k] = psis[i, pis[i], k]
        for i in range(n):  # the block's rows of psi from the world's arrays, as lift
            _lift_state(m, states[i], X, w, psi, Q)
    return pi, X, psi, mask_unavailable(m, Q, NEG_INF), steps


@_jit
def solve_components(m, w, cond, settings):
    """``(pi*, psi*, Q*, n_steps)`` of ``R = features @ w`` in one pass over the components.

    As :func:`~pm_birl.planning.kernels.policy_iteration` returns them (the canonical
    optimal policy, its successor features ``psi`` (shape ``(S, A, K)``) and ``Q = psi @
    w``, ``-inf`` for unavailable pairs), from the components of ``cond``
    (:func:`condensation`) in reverse topological order; no start policy is needed.
    ``n_steps`` counts the improvement steps of the cyclic components (0 for a DAG).
    """
    pi, X, psi, Q, steps = _optimal_components(m, w, cond, settings)
    pi, psi, Q = _canonical_components(m, w, pi, psi, Q, X, cond, settings)
    return pi, psi, Q, steps


@_jit
def _canonical_policy(m, Q, pi, settings):
    """``(pic, changed)``: the canonical policy of ``Q`` as
    :func:`~pm_birl.planning.kernels.canonical` picks it (the lowest available action
    within the whole world's :func:`~pm_birl.planning.kernels.tie_tolerance` of the
    best), and whether it differs from ``pi``."""
    atol = tie_tolerance(Q, settings.tol, Q.shape[0] > settings.dense_max_states)
    return canonical_policy(m, Q, pi, atol)


@_jit
def still_optimal(m, w, pi, psi, settings):
    """``(ok, Q)``: whether a known optimal policy ``pi`` (successor features ``psi``) is
    the canonical optimal policy at ``w``, and ``Q = psi @ w``.

    True when ``pi`` is greedy for ``Q^pi = psi @ w`` within the tie tolerance (so optimal
    at ``w``, by the policy improvement theorem) and is its canonical tie choice: then
    ``(pi, psi, Q)`` is what :func:`solve_components` would return, at the cost of one
    product. The check of :func:`~pm_birl.planning.kernels.warm_start`, without its solve.
    """
    Q = q_from_psi(m, psi, w)
    atol = tie_tolerance(Q, settings.tol, Q.shape[0] > settings.dense_max_states)
    if not is_greedy(m, Q, pi, atol):
        return False, Q
    _, changed = _canonical_policy(m, Q, pi, settings)
    return not changed, Q


@_jit
def warm_start_components(m, w, pi, psi, cond, settings):
    """:func:`~pm_birl.planning.kernels.warm_start` for the SCC path.

    ``(pi, psi, Q, 0)`` when :func:`still_optimal` (the returned arrays may be the inputs:
    callers must not write to them); otherwise :func:`solve_components` (no improvement
    iterations to warm-start), ``n_steps`` at least 1.
    """
    ok, Q = still_optimal(m, w, pi, psi, settings)
    if ok:
        return pi, psi, Q, 0
    pi, psi, Q, steps = solve_components(m, w, cond, settings)
    return pi, psi, Q, steps + 1


@_jit
def _canonical_components(m, w, pi, psi, Q, X, cond, settings):
    """:func:`~pm_birl.planning.kernels.canonical` of ``(pi, psi, Q)`` (``X`` the states'
    successor features under ``pi``), re-evaluated by :func:`evaluate_components` where
    the canonical policy differs."""
    pic, changed = _canonical_policy(m, Q, pi, settings)
    if not changed:
        return pi, psi, Q
    X = evaluate_components(m, pic, cond, settings, X)
    psi = lift(m, X, m.features)
    return pic, psi, q_from_psi(m, psi, w)
