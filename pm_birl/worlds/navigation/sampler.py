"""Growing the controller graph of a scene: vertex sampling, connection and refinement.

:class:`GraphSampler` holds the vertex and edge sets while
:func:`~pm_birl.worlds.navigation.builder.build_navigation_graph` grows them (see that
module's docstring for the algorithm): it samples free positions, simulates the candidate
controllers between nearby vertices, solves the current graph and picks the vertices to
expand next.
"""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import scipy.sparse as sp

from pm_birl.planning import policy_iteration
from pm_birl.worlds.compile import compile_arrays

__all__ = ["GraphSampler"]


class GraphSampler:
    """Growing vertex and edge sets of a scene's graph; vertex 0 is the start, 1 the goal.

    Parameters
    ----------
    scene : Scene
        See :func:`~pm_birl.worlds.navigation.builder.build_navigation_graph`.
    controller : POSQController
    params : dict
        The checked parameters of ``build_navigation_graph`` that the growth uses:
        ``connection_radius``, ``min_separation``, ``exploration_threshold``,
        ``best_policy_probability``, ``max_out_degree``, ``duration_range``,
        ``min_success``, ``heading``, ``weights``, ``time_feature``, ``discount``.
    rng : numpy.random.Generator
        The builder's only source of randomness.

    Attributes
    ----------
    poses : ndarray, shape (n, 3)
        Vertex poses ``(x, y, theta)``; vertex ids are row indices.
    edges : dict
        ``(u, v) -> (probability, duration, trajectory (T, 3), features (K,))`` of every
        kept controller.
    """

    def __init__(self, scene, controller, *, params: dict, rng: np.random.Generator):
        self.scene = scene
        self.ctl = controller
        self.p = params
        self.rng = rng
        self.goal = 1
        goal_xy = np.asarray(scene.goal, dtype=np.float64)
        start = np.asarray(scene.start, dtype=np.float64)
        approach = math.atan2(goal_xy[1] - start[1], goal_xy[0] - start[0])
        self.poses = np.array([start, [goal_xy[0], goal_xy[1], approach]], dtype=np.float64)
        self.edges: dict[tuple[int, int], tuple] = {}  # (u, v) -> (prob, dur, traj, feats)
        self.n_candidates = 0
        F = len(scene.feature_names)
        self.time = params["time_feature"] is not None
        self.K = F + int(self.time)

    # --- vertices ---------------------------------------------------------------------
    def headings(self, xy: np.ndarray) -> np.ndarray:
        if self.p["heading"] == "goal":
            d = np.asarray(self.scene.goal, dtype=np.float64)[None, :] - xy
            return np.arctan2(d[:, 1], d[:, 0])
        return self.rng.uniform(-np.pi, np.pi, size=xy.shape[0])

    def _free(self, xy: np.ndarray) -> np.ndarray:
        return np.asarray(self.scene.is_free(xy), dtype=bool)

    def accept(self, xy: np.ndarray, limit: int) -> np.ndarray:
        """Free positions of ``xy`` at least ``min_separation`` from all vertices, in order."""
        if xy.shape[0] == 0 or limit <= 0:
            return np.empty((0, 2))
        xy = xy[self._free(xy)]
        taken = list(self.poses[:, :2])
        out = []
        sep = self.p["min_separation"]
        for q in xy:
            if len(out) >= limit:
                break
            if np.min(np.hypot(*(np.asarray(taken) - q).T)) >= sep:
                out.append(q)
                taken.append(q)
        return np.asarray(out).reshape(-1, 2)

    def add(self, poses: np.ndarray) -> np.ndarray:
        ids = np.arange(len(self.poses), len(self.poses) + len(poses))
        self.poses = np.concatenate([self.poses, poses.reshape(-1, 3)], axis=0)
        return ids

    # --- edges ------------------------------------------------------------------------
    def connect(self, new: np.ndarray) -> None:
        """Simulate every candidate controller between ``new`` and the vertices near them."""
        if new.size == 0:
            return
        xy = self.poses[:, :2]
        d = np.hypot(*(xy[new][:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
        near = d <= self.p["connection_radius"]
        pairs = set()
        for i, u in enumerate(new):
            for v in np.flatnonzero(near[i]):
                v = int(v)
                if v == u:
                    continue
                if u != self.goal:
                    pairs.add((int(u), v))
                if v != self.goal:
                    pairs.add((v, int(u)))
        pairs = sorted(p for p in pairs if p not in self.edges)
        if not pairs:
            return
        self.n_candidates += len(pairs)
        src = np.array([p[0] for p in pairs])
        dst = np.array([p[1] for p in pairs])
        starts = self.poses[src]
        targets = self.poses[dst].copy()
        to_goal = dst == self.goal
        gxy = self.poses[self.goal, :2]
        targets[to_goal, 2] = np.arctan2(gxy[1] - starts[to_goal, 1], gxy[0] - starts[to_goal, 0])
        pos_tol = np.where(to_goal, float(self.scene.goal_radius), self.ctl.position_tolerance)
        head_tol = np.where(to_goal, math.pi, self.ctl.heading_tolerance)
        ev = self.ctl.evaluate_edges(
            self.scene, starts, targets, rng=self.rng,
            position_tolerance=pos_tol, heading_tolerance=head_tol,
        )  # fmt: skip
        lo, hi = self.p["duration_range"]
        keep = (
            ev.success
            & (ev.duration >= lo)
            & (ev.duration <= hi)
            & (ev.probability >= self.p["min_success"])
            & (ev.probability > 0)
        )
        for j in np.flatnonzero(keep):
            f = ev.features[j]
            if self.time:
                f = np.append(f, ev.duration[j])
            self.edges[pairs[j]] = (
                float(ev.probability[j]),
                float(ev.duration[j]),
                ev.trajectories[j],
                f,
            )

    def selected(self) -> dict[int, list[tuple[int, tuple]]]:
        """Out-edges of each vertex, into the goal first then by duration, capped in number."""
        out: dict[int, list] = {}
        for (u, v), rec in self.edges.items():
            out.setdefault(u, []).append((v, rec))
        cap = self.p["max_out_degree"]
        for u in out:
            out[u].sort(key=lambda e: (e[0] != self.goal, e[1][1], e[0]))
            out[u] = out[u][:cap]
        return out

    def solve(self):
        """Reachable part of the current graph and its values, or None without any edge.

        Returns ``(kept, world, V, best)``: the vertices that reach the goal (sorted), the
        CompiledMDP on them (vertex ``i`` is ``kept[i]``), their optimal values, and the
        vertices of the best policy's path from the start (empty if the start is not kept).
        """
        out = self.selected()
        G = self.reach_graph(out)
        if self.goal not in G:
            return None
        kept = sorted(nx.ancestors(G, self.goal) | {self.goal})
        if len(kept) == 1:  # nothing reaches the goal yet
            return None
        index = {v: i for i, v in enumerate(kept)}
        S, g = len(kept), index[self.goal]
        w = self.p["weights"]
        src, slot, dst, prob, rew = [], [], [], [], []
        for u in kept:
            if u == self.goal:
                continue
            a = 0
            for v, (p, dur, _traj, f) in out[u]:
                if v in index:
                    src.append(index[u])
                    slot.append(a)
                    dst.append(index[v])
                    prob.append(p)
                    rew.append(-dur if w is None else float(f @ w))
                    a += 1
        src, slot, dst = np.array(src), np.array(slot), np.array(dst)
        prob, rew = np.array(prob), np.array(rew)
        A = int(slot.max()) + 1
        rows = src * A + slot
        fail = prob < 1.0  # a failed controller stays at its source
        P = sp.coo_array(
            (
                np.concatenate([prob, 1.0 - prob[fail]]),
                (np.concatenate([rows, rows[fail]]), np.concatenate([dst, src[fail]])),
            ),
            shape=(S * A, S),
        ).tocsr()
        feats = np.zeros((S, A, 1))
        feats[src, slot, 0] = rew
        term = np.zeros(S, dtype=bool)
        term[g] = True
        mdp, _ = compile_arrays(P, feats, self.p["discount"], terminal=term)
        res = policy_iteration(mdp, np.ones(1))
        best: list[int] = []
        if 0 in index:
            targets = np.full((S, A), -1, dtype=np.int64)
            targets[src, slot] = dst
            s, seen = index[0], set()
            while s != g and s not in seen:
                seen.add(s)
                best.append(kept[s])
                s = int(targets[s, int(res.policy[s])])
        return kept, mdp, res.V, best

    def reach_graph(self, out=None) -> nx.DiGraph:
        """Vertices joined by the selected controllers (networkx, vertices are ids)."""
        G = nx.DiGraph()
        G.add_nodes_from(range(len(self.poses)))
        for u, lst in (self.selected() if out is None else out).items():
            for v, _ in lst:
                G.add_edge(u, v)
        return G

    def expand_choice(self, state) -> int:
        """One vertex to sample around (see the module docstring)."""
        live = [v for v in range(len(self.poses)) if v != self.goal]
        if state is None or 0 not in state[0]:
            # not connected yet: grow the start's and the goal's trees (as a bidirectional
            # RRT does), never isolated vertices
            G = self.reach_graph()
            fwd = sorted(nx.descendants(G, 0) | {0})
            back = sorted(nx.ancestors(G, self.goal) | {self.goal})
            u = self.rng.random()
            if u < 1 / 3:
                return int(self.rng.choice(fwd))
            if u < 2 / 3:
                return int(self.rng.choice(back))
            a, b = self.poses[fwd, :2], self.poses[back, :2]
            gap = np.hypot(*(a[:, None, :] - b[None, :, :]).transpose(2, 0, 1))
            i, j = np.unravel_index(int(np.argmin(gap)), gap.shape)
            return int(fwd[i] if self.rng.random() < 0.5 else back[j])
        kept, _mdp, V, best = state
        if best and self.rng.random() < self.p["best_policy_probability"]:
            return int(self.rng.choice(best))
        xy = self.poses[kept, :2]
        d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
        region = d <= self.p["connection_radius"]
        counts = region.sum(axis=1)
        mean = (region * V[None, :]).sum(axis=1) / counts
        var = (region * (V[None, :] - mean[:, None]) ** 2).sum(axis=1) / counts
        hot = [kept[i] for i in np.flatnonzero(var > self.p["exploration_threshold"])]
        hot = [v for v in hot if v != self.goal]
        return int(self.rng.choice(hot if hot else live))

    def n_edges(self) -> int:
        return sum(len(v) for v in self.selected().values())
