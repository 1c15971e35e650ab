"""Reusable fixtures and reference solvers for testing code built on pm_birl.

* :func:`random_mdp` draws a random sparse tabular MDP as a :class:`~pm_birl.mdp.CompiledMDP`;
* :func:`dense_optimal_q` is an independent reference: policy iteration with NumPy dense
  linear algebra on the full ``P[s, a, s']`` tensor, sharing no code with the planner;
* :func:`dense_transitions` expands the CSR transitions to that tensor.
"""

from __future__ import annotations

import numpy as np

from pm_birl.mdp import CompiledMDP

__all__ = ["random_mdp", "dense_transitions", "dense_optimal_q", "away_from_ties"]


def random_mdp(
    n_states: int = 12,
    n_actions: int = 3,
    n_features: int = 4,
    *,
    successors: int = 3,
    discount: float = 0.9,
    n_terminal: int = 0,
    drop_actions: bool = False,
    rng: np.random.Generator | int | None = None,
) -> CompiledMDP:
    """A random MDP with ``successors`` random next states per state-action pair.

    Parameters
    ----------
    n_states, n_actions, n_features : int
        ``S``, ``A`` and ``K``.
    successors : int
        Number of distinct successor states of each available pair (at most ``S``).
    discount : float
    n_terminal : int
        The last ``n_terminal`` states are terminal (absorbing goals).
    drop_actions : bool
        If True, each non-terminal state keeps a random non-empty subset of its actions.
    rng : Generator or int, optional
        Random generator or seed.
    """
    rng = np.random.default_rng(rng)
    S, A, K = n_states, n_actions, n_features
    terminal = np.zeros(S, dtype=bool)
    if n_terminal:
        terminal[S - n_terminal :] = True
    mask = np.ones((S, A), dtype=bool)
    if drop_actions:
        for s in range(S):
            keep = rng.random(A) < 0.6
            keep[rng.integers(A)] = True
            mask[s] = keep
    indptr = [0]
    indices: list[int] = []
    probs: list[float] = []
    m = min(successors, S)
    for s in range(S):
        for a in range(A):
            if mask[s, a] and not terminal[s]:
                nxt = np.sort(rng.choice(S, size=m, replace=False))
                p = rng.dirichlet(np.ones(m))
                indices.extend(int(x) for x in nxt)
                probs.extend(float(x) for x in p)
            indptr.append(len(indices))
    features = rng.normal(size=(S, A, K))
    return CompiledMDP(
        indptr=np.array(indptr, dtype=np.int64),
        indices=np.array(indices, dtype=np.int64),
        probs=np.array(probs, dtype=np.float64),
        features=features,
        discount=discount,
        action_mask=mask,
        terminal=terminal,
    )


def dense_transitions(mdp: CompiledMDP) -> np.ndarray:
    """The transitions as a dense array ``P[s, a, s']`` of shape ``(S, A, S)``."""
    S, A = mdp.n_states, mdp.n_actions
    P = np.zeros((S * A, S))
    for r in range(S * A):
        lo, hi = mdp.indptr[r], mdp.indptr[r + 1]
        np.add.at(P[r], mdp.indices[lo:hi], mdp.probs[lo:hi])
    return P.reshape(S, A, S)


def dense_optimal_q(mdp: CompiledMDP, w, *, max_iter: int = 1000) -> np.ndarray:
    """Reference ``Q*[s, a]`` by dense policy iteration with :func:`numpy.linalg.solve`.

    Terminal states have value 0 and unavailable actions ``-inf``, as in the planner.
    """
    w = np.asarray(w, dtype=np.float64)
    S = mdp.n_states
    P = dense_transitions(mdp)
    P[mdp.terminal] = 0.0
    P[:, :, mdp.terminal] = 0.0  # arriving in a terminal state ends the episode
    R = mdp.features @ w
    R[mdp.terminal] = 0.0
    mask = mdp.action_mask | mdp.terminal[:, None]
    pi = np.argmax(mask, axis=1)
    for _ in range(max_iter):
        P_pi = P[np.arange(S), pi]
        r_pi = R[np.arange(S), pi]
        V = np.linalg.solve(np.eye(S) - mdp.discount * P_pi, r_pi)
        Q = R + mdp.discount * P @ V
        Q = np.where(mask, Q, -np.inf)
        new = np.argmax(Q, axis=1)
        keep = Q[np.arange(S), pi] >= Q[np.arange(S), new] - 1e-13 * (1 + np.abs(Q[mask]).max())
        new = np.where(keep, pi, new)
        if np.array_equal(new, pi):
            break
        pi = new
    Q = np.where(mdp.action_mask, Q, -np.inf)
    Q[mdp.terminal] = 0.0
    return Q


def away_from_ties(mdp: CompiledMDP, w, *, margin: float = 1e-4) -> bool:
    """True when every state's best action beats its runner-up by more than ``margin``.

    Gradients of ``Q*`` exist only away from such ties; use it to pick test points.
    """
    Q = dense_optimal_q(mdp, w)
    live = ~mdp.terminal & (mdp.action_mask.sum(axis=1) > 1)
    if not live.any():
        return True
    q = np.sort(np.where(mdp.action_mask, Q, -np.inf)[live], axis=1)
    return bool(np.all(q[:, -1] - q[:, -2] > margin))
