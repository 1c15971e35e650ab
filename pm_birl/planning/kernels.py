"""numba kernels of the controller-graph planner, over the CSR arrays of a CompiledMDP.

All kernels are ``nopython``, ``nogil`` and disk-cached. Every kernel that reads the
world takes it as one :class:`~pm_birl.mdp.MDPArrays` tuple ``m`` (first argument; see
:mod:`pm_birl.mdp` for the index conventions), and every kernel that evaluates a policy
takes its solver settings as one :class:`SolverSettings` tuple, so no kernel has its own
positional order of world arrays. The policy-evaluation kernels live in
:mod:`pm_birl.planning.evaluation` and are re-exported here. No kernel allocates an
``S x S`` matrix except :func:`evaluate_dense`, which the callers use only for small ``S``.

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

import pm_birl._numba_cache  # noqa: F401  (numba's cache folder for these kernels)
from pm_birl.planning.evaluation import (
    AUTO,
    DIRECT,
    GAUSS_SEIDEL,
    SolverSettings,
    choose_solver,
    converged,
    evaluate,
    evaluate_dense,
    evaluate_envelope,
    evaluate_iterative,
    lift,
    policy_residual,
    profile_solve,
    successor_features,
)

__all__ = [
    "SolverSettings",
    "AUTO",
    "DIRECT",
    "GAUSS_SEIDEL",
    "choose_solver",
    "evaluate_envelope",
    "policy_residual",
    "state_values",
    "backup",
    "greedy",
    "greedy_action",
    "available_start",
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
    "canonical",
    "canonical_policy",
    "q_from_psi",
    "mask_unavailable",
    "tie_tolerance",
    "policy_hash",
    "memo_evaluate",
    "memo_warm_start",
]

_jit = numba.njit(cache=True, nogil=True)
NEG_INF = -np.inf


@_jit
def mask_unavailable(m, Q, fill):
    """``Q`` (shape ``(S, A)``), in place, with 0 in terminal states and ``fill`` elsewhere off
    the available pairs (``-inf`` for the planner, 0 for the Ops)."""
    S, A = Q.shape
    for s in range(S):
        for a in range(A):
            if m.terminal[s]:
                Q[s, a] = 0.0
            elif not m.action_mask[s, a]:
                Q[s, a] = fill
    return Q


@_jit
def backup(m, R, V):
    """One Bellman backup ``Q = R + discount * P V``, shape ``(S, A)``."""
    S, A = R.shape
    Q = np.empty((S, A))
    for s in range(S):
        for a in range(A):
            r = s * A + a
            acc = 0.0
            for j in range(m.indptr[r], m.indptr[r + 1]):
                acc += m.probs[j] * V[m.indices[j]]
            Q[s, a] = R[s, a] + m.discount * acc
    return mask_unavailable(m, Q, NEG_INF)


@_jit
def greedy_action(m, Q, s):
    """``argmax_a Q[s, a]`` over the available actions of ``s`` (the first maximiser; -1
    where none is available)."""
    best = NEG_INF
    arg = -1
    for a in range(Q.shape[1]):
        if m.action_mask[s, a] and (arg < 0 or Q[s, a] > best):
            best = Q[s, a]
            arg = a
    return arg


@_jit
def greedy(m, Q):
    """Greedy deterministic policy ``pi[s] = argmax_a Q[s, a]`` (first maximiser)."""
    S = Q.shape[0]
    pi = np.zeros(S, dtype=np.int64)
    for s in range(S):
        if not m.terminal[s]:
            pi[s] = greedy_action(m, Q, s)
    return pi


@_jit
def available_start(m, pi0):
    """A copy of ``pi0`` whose entries that are not an available action of their
    (non-terminal) state are the state's first available action: policy iteration's start."""
    S, A = m.action_mask.shape
    pi = pi0.copy()
    for s in range(S):
        if not m.terminal[s] and (pi[s] < 0 or pi[s] >= A or not m.action_mask[s, pi[s]]):
            for a in range(A):
                if m.action_mask[s, a]:
                    pi[s] = a
                    break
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
        if converged(discount, delta, tol):
            break
    Q = backup(m, R, V)
    return V, Q, n_iter


@_jit
def q_from_psi(m, psi, w):
    """``Q[s, a] = psi[s, a] @ w`` with ``-inf`` for unavailable pairs and 0 in terminal states."""
    S, A, K = psi.shape
    Q = np.empty((S, A))
    for s in range(S):
        for a in range(A):
            acc = 0.0
            for k in range(K):
                acc += psi[s, a, k] * w[k]
            Q[s, a] = acc
    return mask_unavailable(m, Q, NEG_INF)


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

    ``1e-12 * (1 + max |Q|)`` over the finite entries, plus ``tol`` when ``iterative``: the
    world is above ``dense_max_states`` and its policy values may come from Gauss-Seidel,
    whose error is bounded by ``tol`` (added for the exact envelope solve too, so that the
    tolerance, and with it the policy found, does not depend on which solver ran).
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

    Each step evaluates the successor features of the current policy exactly (dense or
    envelope solve) or to ``settings.tol`` (Gauss-Seidel, each step warm-started from the
    previous step's solution), and improves greedily with the tie tolerance of
    :func:`tie_tolerance`, so it terminates at an optimal policy. A ``pi0`` entry that is
    not an available action starts from the first available one.

    Returns ``(pi, psi, Q, n_steps)`` with ``Q = psi @ w = Q*``.
    """
    S, K = m.features.shape[0], m.features.shape[2]
    return _policy_iteration(m, w, pi0, np.zeros((S, K)), settings)


@_jit
def state_values(m, pi, psi):
    """``X[s, k] = psi[s, pi[s], k]``, the successor features of the states under ``pi`` (0 at
    terminal states): the solution of ``pi``'s evaluation, to warm-start a nearby one."""
    S, _, K = psi.shape
    X = np.zeros((S, K))
    for s in range(S):
        if not m.terminal[s]:
            for k in range(K):
                X[s, k] = psi[s, pi[s], k]
    return X


@_jit
def _policy_iteration(m, w, pi0, X0, settings):
    S, A, K = m.features.shape
    pi = available_start(m, pi0)
    X = X0
    psi = np.zeros((S, A, K))
    Q = np.zeros((S, A))
    steps = 0
    iterative = S > settings.dense_max_states
    for it in range(settings.max_policy_iter):
        steps = it + 1
        X = evaluate(m, pi, m.features, settings, X)
        psi = lift(m, X, m.features)
        Q = q_from_psi(m, psi, w)
        atol = tie_tolerance(Q, settings.tol, iterative)
        if improve(m, Q, pi, atol) == 0:
            break
    pi, psi, Q = _canonical(m, w, pi, psi, Q, X, settings)
    return pi, psi, Q, steps


@_jit
def canonical(m, w, pi, psi, Q, settings):
    """The canonical optimal policy: in each state the lowest available action whose value is
    within :func:`tie_tolerance` of the best; ``(pi, psi, Q)`` unchanged when ``pi`` is it.

    Which of several tied actions an optimal policy takes changes ``Q*`` only by rounding,
    but it depends on where policy iteration started (the per-thread cache's last policy,
    or PolicyWalk's current one), and NUTS amplifies a last-bit difference into different
    draws. Choosing among ties by index makes ``Q*``, and so every draw, a function of
    ``w`` alone: the same seed gives the same draws whatever ran before on the thread
    (chains on 1 or 4 threads, a study task on a reused worker). The canonical policy's
    successor features are solved again (one solve, only when ``pi`` was not canonical):
    exactly by the dense and envelope solves, whose result depends on the policy alone, and
    by Gauss-Seidel warm-started from ``pi``'s own (so only worlds too large for the
    envelope solve depend, within ``tol``, on where the solve started).
    """
    S = m.features.shape[0]
    atol = tie_tolerance(Q, settings.tol, S > settings.dense_max_states)
    pic, changed = canonical_policy(m, Q, pi, atol)
    if not changed:  # the usual case: no start for a solve is made
        return pi, psi, Q
    return _solved(m, w, pic, state_values(m, pi, psi), settings)


@_jit
def canonical_policy(m, Q, pi, atol):
    """``(pic, changed)``: in each non-terminal state the lowest available action within
    ``atol`` of the best of ``Q[s, :]`` (the canonical choice among ties), and whether that
    differs from ``pi`` anywhere."""
    S, A = Q.shape
    pic = pi.copy()
    changed = False
    for s in range(S):
        if m.terminal[s]:
            continue
        best = NEG_INF
        for a in range(A):
            if m.action_mask[s, a] and Q[s, a] > best:
                best = Q[s, a]
        for a in range(A):
            if m.action_mask[s, a] and Q[s, a] >= best - atol:
                if a != pi[s]:
                    pic[s] = a
                    changed = True
                break
    return pic, changed


@_jit
def _canonical(m, w, pi, psi, Q, X0, settings):
    S, A, K = m.features.shape
    atol = tie_tolerance(Q, settings.tol, S > settings.dense_max_states)
    pic, changed = canonical_policy(m, Q, pi, atol)
    if not changed:
        return pi, psi, Q
    return _solved(m, w, pic, X0, settings)


@_jit
def _solved(m, w, pi, X0, settings):
    """``(pi, psi^pi, Q^pi)``, the evaluation of ``pi`` started from ``X0``."""
    psi = lift(m, evaluate(m, pi, m.features, settings, X0), m.features)
    return pi, psi, q_from_psi(m, psi, w)


@_jit
def warm_start(m, w, pi, psi, settings):
    """``(pi*, psi*, Q*, n_steps)`` at the reward ``features @ w``, from a known policy ``pi``.

    ``pi`` (shape ``(S,)``) is optimal for some earlier ``w`` and ``psi`` (shape
    ``(S, A, K)``) are its successor features, so ``Q^pi = psi @ w`` at the *new* ``w``
    costs one product. If ``pi`` is greedy for it within :func:`tie_tolerance`, ``pi`` is
    optimal at ``w`` (policy improvement theorem) and ``(pi, psi, Q^pi, 0)`` is returned
    with no solve. Otherwise ``pi`` is improved on that ``Q^pi`` (with the same tolerance),
    so that policy iteration starts by evaluating the improved policy, and ``n_steps >= 1``
    are the improvement steps policy iteration took from there. Its evaluations start from
    ``pi``'s own solution (:func:`state_values` of ``psi``): a Gauss-Seidel evaluation of a
    policy that differs in a few states needs few sweeps; the direct solves need no start.

    The returned ``pi``/``psi`` may be the input arrays themselves: callers must not write
    to them. Both the policy cache of :class:`~pm_birl.ops.OptimalQ` and PolicyWalk move
    between rewards through this kernel.
    """
    Q = q_from_psi(m, psi, w)
    atol = tie_tolerance(Q, settings.tol, m.features.shape[0] > settings.dense_max_states)
    if is_greedy(m, Q, pi, atol):
        pi, psi, Q = canonical(m, w, pi, psi, Q, settings)
        return pi, psi, Q, 0
    pi1 = pi.copy()
    improve(m, Q, pi1, atol)
    return _policy_iteration(m, w, pi1, state_values(m, pi, psi), settings)


#: Modulus of :func:`policy_hash` (a prime below 2**52: the hash is exact as a float64).
_HASH_MOD = 4503599627370449


@_jit
def policy_hash(pi):
    """A hash of the policy ``pi`` (shape ``(S,)``), an integer in ``[0, 2**52)``.

    Exact as a float64, so that it can be stored beside the policy in a float64 memo.
    """
    h = 0
    for s in range(pi.shape[0]):
        h = (h * 131 + pi[s] + 1) % _HASH_MOD
    return h


@_jit
def memo_evaluate(m, pi, settings, meta, mpsi):
    """Successor features of ``pi`` from a memo of evaluated policies, or solved and memoised.

    The memo holds ``M = meta.shape[0]`` policies (``M >= 2``) of one world: ``meta[j] =
    [stamp, hash, pi[0], ..., pi[S-1]]`` (``stamp`` 0: an empty slot; larger: used more
    recently) and ``mpsi[j]`` (shape ``(S, A, K)``) their successor features. A policy
    found in it (same :func:`policy_hash`, then the same action in every state) returns
    its stored ``psi``; any other is evaluated by :func:`evaluate` and :func:`lift`, as
    :func:`_policy_iteration` does, and replaces the least recently used slot. For worlds
    of at most ``settings.dense_max_states`` states the evaluation is the direct dense
    solve, whose result depends on the policy alone, so a memoised ``psi`` is bitwise the
    one a new solve would give: the memo changes the cost, never the result.

    Returns ``(psi, found)``; a found ``psi`` is a view of ``mpsi``, valid until the next
    call stores into the memo (the slot just used is the most recent and is not replaced by
    the next store).
    """
    S, A, K = m.features.shape
    h = float(policy_hash(pi))
    top = 0.0
    oldest = np.inf
    victim = 0
    found = -1
    for j in range(meta.shape[0]):
        stamp = meta[j, 0]
        if stamp > top:
            top = stamp
        if stamp < oldest:
            oldest = stamp
            victim = j
        if found < 0 and stamp != 0.0 and meta[j, 1] == h:
            same = True
            for s in range(S):
                if meta[j, 2 + s] != pi[s]:
                    same = False
                    break
            if same:
                found = j
    if found >= 0:
        meta[found, 0] = top + 1.0
        return mpsi[found], True
    X = evaluate(m, pi, m.features, settings, np.zeros((S, K)))
    psi = lift(m, X, m.features)
    meta[victim, 0] = top + 1.0
    meta[victim, 1] = h
    for s in range(S):
        meta[victim, 2 + s] = pi[s]
    mpsi[victim] = psi
    return psi, False


@_jit
def _memo_policy_iteration(m, w, pi0, settings, meta, mpsi):
    # _policy_iteration and _canonical of a dense world, each evaluation through the memo
    S, A, K = m.features.shape
    pi = available_start(m, pi0)
    psi = np.zeros((S, A, K))
    Q = np.zeros((S, A))
    steps = 0
    found = 0
    for it in range(settings.max_policy_iter):
        steps = it + 1
        psi, hit = memo_evaluate(m, pi, settings, meta, mpsi)
        found += hit
        Q = q_from_psi(m, psi, w)
        atol = tie_tolerance(Q, settings.tol, False)
        if improve(m, Q, pi, atol) == 0:
            break
    evaluations = steps
    atol = tie_tolerance(Q, settings.tol, False)  # _canonical's choice among ties
    pic, changed = canonical_policy(m, Q, pi, atol)
    if changed:
        psi, hit = memo_evaluate(m, pic, settings, meta, mpsi)
        found += hit
        evaluations += 1
        Q = q_from_psi(m, psi, w)
        pi = pic
    return pi, psi, Q, steps, evaluations - found, found


@_jit
def memo_warm_start(m, w, pi, psi, settings, meta, mpsi):
    """:func:`warm_start` of a world of at most ``settings.dense_max_states`` states, with
    every evaluation of policy iteration (and of the canonical policy) through the memo of
    :func:`memo_evaluate`.

    Along a sampler's path the optimal policy moves back and forth between a few policies:
    a policy met before costs a look-up instead of a dense solve. The result is bitwise
    that of :func:`warm_start` (the same policies are visited, and a memoised ``psi`` is
    the one a solve gives), so whether the memo hit cannot show in any draw.

    Returns ``(pi, psi, Q, n_steps, n_solved, n_found)``: ``n_steps`` as in
    :func:`warm_start`, the evaluations solved and those answered by the memo. ``psi`` may
    be ``psi`` itself or a view of ``mpsi``: copy it before the memo changes.
    """
    Q = q_from_psi(m, psi, w)
    atol = tie_tolerance(Q, settings.tol, m.features.shape[0] > settings.dense_max_states)
    if is_greedy(m, Q, pi, atol):
        pi, psi, Q = canonical(m, w, pi, psi, Q, settings)
        return pi, psi, Q, 0, 0, 0
    pi1 = pi.copy()
    improve(m, Q, pi1, atol)
    return _memo_policy_iteration(m, w, pi1, settings, meta, mpsi)
