"""Reusable fixtures and reference solvers for testing code built on pm_birl.

* :func:`random_mdp` draws a random sparse tabular MDP as a :class:`~pm_birl.mdp.CompiledMDP`;
* :func:`dense_optimal_q` is an independent reference: policy iteration with NumPy dense
  linear algebra on the full ``P[s, a, s']`` tensor, sharing no code with the planner;
* :func:`dense_transitions` expands the CSR transitions to that tensor;
* :func:`away_from_ties` and :func:`tie_free_weights` pick weights where ``Q*`` is
  differentiable;
* :func:`branching_graph` is a small controller graph with two routes to its goal;
* :class:`DiskScene` is a minimal navigation scene (one disc obstacle, two features) with
  the interface the controllers and the controller-graph builder need.
"""

from __future__ import annotations

import numpy as np

from pm_birl.mdp import CompiledMDP

__all__ = [
    "random_mdp",
    "dense_transitions",
    "dense_optimal_q",
    "away_from_ties",
    "tie_free_weights",
    "branching_graph",
    "DiskScene",
]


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


def tie_free_weights(
    mdp: CompiledMDP, n: int = 1, *, rng, scale: float = 1.0, margin: float = 1e-4
) -> list[np.ndarray]:
    """``n`` random weight vectors ``scale * N(0, I)`` that are :func:`away_from_ties`.

    Candidates are drawn from ``numpy.random.default_rng(rng)`` and kept in order until
    ``n`` pass, so a seed gives the same points every time.
    """
    gen = np.random.default_rng(rng)
    out: list[np.ndarray] = []
    while len(out) < n:
        w = scale * gen.normal(size=mdp.n_features)
        if away_from_ties(mdp, w, margin=margin):
            out.append(w)
    return out


def branching_graph():
    """A 6-vertex controller graph with two routes to the goal, for trajectory tests.

    ``0 -> {1, 2}``; ``1 -> {3, 0}``; ``2 -> 3`` (slips to ``5`` with probability 0.2);
    ``3 -> {5, 4}``; ``4 -> 5``; ``5`` is terminal. Two features per vertex, discount 0.9.

    Returns
    -------
    ControllerGraph
    """
    from pm_birl.worlds.graph import ControllerGraph

    S, A = 6, 2
    P = np.zeros((S, A, S))
    P[0, 0, 1] = P[0, 1, 2] = 1.0
    P[1, 0, 3] = P[1, 1, 0] = 1.0
    P[2, 0, [3, 5]] = [0.8, 0.2]
    P[3, 0, 5] = P[3, 1, 4] = 1.0
    P[4, 0, 5] = 1.0
    feats = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]])
    terminal = np.zeros(S, dtype=bool)
    terminal[5] = True
    return ControllerGraph.from_arrays(P, feats, 0.9, terminal=terminal)


class DiskScene:
    """A 10 m x 10 m navigation scene with one disc obstacle, for testing controllers and
    graph builders without the full :class:`~pm_birl.worlds.navigation.Scene`.

    It has the duck-typed interface of
    :func:`~pm_birl.worlds.navigation.builder.build_navigation_graph`: ``area``, ``start``
    ``(1, 1, 0)``, ``goal`` ``(9, 9)``, ``goal_radius``, ``robot_radius``,
    ``feature_names`` ``("proximity", "time")``, ``is_free``, ``sample_free``,
    ``feature_rates`` and ``path_features``.

    Parameters
    ----------
    centre : (float, float), default (5, 5)
        Centre of the disc obstacle (m).
    radius : float, default 1.5
        Its radius (m).
    robot_radius : float, default 0.2
    wall : bool, default False
        Also block the band ``|x - 5| < 0.5`` over the whole height, so that the goal is
        unreachable from the start.

    Notes
    -----
    The features are ``proximity = exp(-d)``, ``d`` the distance to the disc's edge, and
    ``time = 1`` per second, integrated by the trapezoid rule.
    """

    def __init__(self, *, centre=(5.0, 5.0), radius=1.5, robot_radius=0.2, wall=False):
        self.area = (10.0, 10.0)
        self.start = np.array([1.0, 1.0, 0.0])
        self.goal = np.array([9.0, 9.0])
        self.goal_radius = 0.3
        self.robot_radius = robot_radius
        self.feature_names = ("proximity", "time")
        self.centre = np.asarray(centre, dtype=float)
        self.radius = radius
        self.wall = wall

    def is_free(self, xy, *, margin=0.0):
        """``(N, 2)`` points -> ``(N,)`` bool: in the area and clear of the obstacles by
        ``robot_radius + margin``."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        c = self.robot_radius + margin
        w, h = self.area
        inside = (xy[:, 0] >= 0) & (xy[:, 0] <= w) & (xy[:, 1] >= 0) & (xy[:, 1] <= h)
        free = inside & (np.hypot(*(xy - self.centre).T) >= self.radius + c)
        if self.wall:
            free &= np.abs(xy[:, 0] - 5.0) >= 0.5 + c
        return free

    def sample_free(self, n, *, rng):
        """``n`` uniform free points, shape ``(n, 2)``."""
        gen = np.random.default_rng(rng)
        out = np.empty((0, 2))
        while out.shape[0] < n:
            xy = gen.uniform((0, 0), self.area, size=(2 * n + 8, 2))
            out = np.concatenate([out, xy[self.is_free(xy)]])
        return out[:n]

    def feature_rates(self, poses):
        """``(T, 3)`` poses -> ``(T, 2)`` rates of proximity and time."""
        poses = np.asarray(poses, dtype=float)
        d = np.hypot(*(poses[:, :2] - self.centre).T) - self.radius
        return np.column_stack([np.exp(-d), np.ones(len(poses))])

    def path_features(self, path, dt):
        """The rates integrated along ``path`` (trapezoid rule, step ``dt``), shape ``(2,)``."""
        r = self.feature_rates(path)
        return dt * (r.sum(axis=0) - 0.5 * (r[0] + r[-1]))
