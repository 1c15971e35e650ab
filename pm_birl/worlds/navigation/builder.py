"""Build a controller graph of a navigation scene by sampling and iterative refinement.

:func:`build_navigation_graph` turns a scene (see :mod:`pm_birl.worlds.navigation`) into a
:class:`NavigationGraph`: a :class:`~pm_birl.worlds.graph.ControllerGraph` whose vertices
are robot poses ``(x, y, theta)`` and whose edges are POSQ controllers between them
(:class:`~pm_birl.worlds.navigation.controllers.POSQController`), with the goal region as
one terminal vertex. The construction follows the controller-graph papers (Okal & Arras
2016); see ``docs/controller_graphs.md`` for the algorithm, its parameters and measured
sizes and times.

1. **Initial vertices**: the scene's start pose; the poses along the given expert paths,
   one every ``demo_spacing`` metres; ``n_initial`` uniform samples of the free space
   (``scene.sample_free``); the goal (terminal).
2. **Connection**: every ordered pair of vertices closer than ``connection_radius`` is a
   candidate controller, simulated once without noise and ``n_rollouts`` times under noise.
   It becomes an edge if the nominal run arrives collision-free with a duration in
   ``duration_range`` and at least ``min_success`` of the noisy runs succeed. An edge into
   the goal aims at the goal centre, heading along the line of sight, and succeeds on
   entering the goal disc (``scene.goal_radius``), whatever the heading.
3. **Refinement rounds**: solve the current graph (policy iteration, reward ``-duration``
   or ``features @ weights``), pick ``vertices_per_round`` vertices to expand, sample
   ``samples_per_round`` positions uniformly in the disc of radius ``connection_radius``
   around each, keep the free ones at least ``min_separation`` from every vertex, and
   connect them. A vertex to expand is, with probability ``best_policy_probability``, one
   on the current best policy's path from the start (exploitation); otherwise one whose
   local value variance (over the vertices within ``connection_radius``) exceeds
   ``exploration_threshold``, or any vertex if none does (exploration). While no chain of
   controllers joins the start to the goal, the vertex to expand is drawn, with
   probability 1/3 each, uniformly from the start's tree (the vertices it reaches),
   uniformly from the goal's tree (the vertices that reach it, the goal included), or as
   one of the two closest vertices of the two trees: a bidirectional RRT's growth.
4. **Result**: vertices that cannot reach the goal are removed; if the start is one of
   them, :class:`~pm_birl.errors.WorldError` ("goal unreachable").
"""

from __future__ import annotations

import logging
import math
import numbers
from collections.abc import Sequence
from typing import TYPE_CHECKING

import networkx as nx
import numpy as np
import scipy.sparse as sp

from pm_birl._validation import as_finite_float_array, check_discount, check_int
from pm_birl.errors import DemonstrationError, ParameterError, WorldError
from pm_birl.mdp import CompiledMDP
from pm_birl.planning import policy_iteration
from pm_birl.worlds.graph import ControllerGraph
from pm_birl.worlds.navigation.controllers import POSQController, _positive

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["NavigationGraph", "build_navigation_graph", "HEADING_MODES"]

logger = logging.getLogger(__name__)

#: How the headings of sampled vertices are chosen.
HEADING_MODES = ("goal", "sample")


# ---------------------------------------------------------------------------------------
# the result
# ---------------------------------------------------------------------------------------
class NavigationGraph:
    """A controller graph of a navigation scene, with the poses and trajectories to draw it.

    Parameters
    ----------
    world : ControllerGraph
        Vertices ``0 .. S-1``; vertex ``s`` carries ``pose`` (shape ``(3,)``); edge
        ``u -> v`` carries ``action``, ``probability``, ``features``, ``duration`` (s) and
        ``trajectory`` (shape ``(T, 3)``, the nominal run from the pose of ``u`` to within
        the arrival tolerance of ``v``). The goal is the only terminal vertex.
    scene : Scene
        The scene the graph was built on.
    start_vertex, goal_vertex : int
        The vertex of the scene's start pose and the goal vertex.
    dt : float
        Time step of the trajectories (s).

    Notes
    -----
    State ``s`` of :attr:`mdp` is vertex ``s``. Action slot ``a`` of state ``s`` is the
    edge with ``action == a``; slots are ``0 .. deg(s) - 1``, into the goal first, then by
    increasing duration. ``targets[s, a]`` is that edge's target vertex (-1 where the slot
    is unavailable). A failed controller leaves the robot at ``s`` (the
    :class:`ControllerGraph` default), so ``P[s, a, targets[s, a]] = probability`` and
    ``P[s, a, s] = 1 - probability``.
    """

    def __init__(
        self,
        world: ControllerGraph,
        *,
        scene,
        start_vertex: int,
        goal_vertex: int,
        dt: float,
    ) -> None:
        if not isinstance(world, ControllerGraph):
            raise TypeError(f"`world` must be a ControllerGraph, got {type(world).__name__}")
        self._world = world
        self.scene = scene
        self.start_vertex = int(start_vertex)
        self.goal_vertex = int(goal_vertex)
        self.dt = float(dt)
        g = world.graph
        S, A = world.n_states, world.n_actions
        self._poses = np.array([g.nodes[s]["pose"] for s in range(S)], dtype=np.float64)
        self._targets = np.full((S, A), -1, dtype=np.int64)
        self._durations = np.full((S, A), np.nan)
        self._trajectories: dict[tuple[int, int], np.ndarray] = {}
        for u, v, d in g.edges(data=True):
            a = int(d["action"])
            self._targets[u, a] = v
            self._durations[u, a] = d["duration"]
            self._trajectories[(u, a)] = d["trajectory"]

    # --- the world ------------------------------------------------------------------
    @property
    def world(self) -> ControllerGraph:
        """The :class:`ControllerGraph`."""
        return self._world

    @property
    def mdp(self) -> CompiledMDP:
        """The compiled planner arrays, so that ``pm_birl.planning.as_mdp(nav)`` works."""
        return self._world.mdp

    @property
    def graph(self) -> nx.DiGraph:
        """The networkx graph (see the class docstring for its attributes)."""
        return self._world.graph

    @property
    def n_states(self) -> int:
        """Number of vertices ``S``."""
        return self._world.n_states

    @property
    def n_actions(self) -> int:
        """Number of action slots ``A`` (the largest out-degree)."""
        return self._world.n_actions

    @property
    def n_edges(self) -> int:
        """Number of controllers (edges)."""
        return self._world.graph.number_of_edges()

    @property
    def feature_names(self) -> tuple[str, ...]:
        """The ``K`` feature names."""
        return self._world.feature_names

    @property
    def discount(self) -> float:
        """The discount factor."""
        return self._world.discount

    @property
    def poses(self) -> np.ndarray:
        """Vertex poses ``(x, y, theta)``, shape ``(S, 3)`` (a copy)."""
        return self._poses.copy()

    @property
    def targets(self) -> np.ndarray:
        """Nominal target vertex of each pair, shape ``(S, A)``, -1 where unavailable (a copy)."""
        return self._targets.copy()

    @property
    def durations(self) -> np.ndarray:
        """Nominal duration (s) of each controller, shape ``(S, A)``, NaN where unavailable."""
        return self._durations.copy()

    def trajectory(self, s: int, a: int) -> np.ndarray:
        """Nominal trajectory of action ``a`` at vertex ``s``, shape ``(T, 3)`` (a copy).

        Raises
        ------
        WorldError
            If slot ``a`` is not an available action of vertex ``s``.
        """
        key = (int(s), int(a))
        if key not in self._trajectories:
            raise WorldError(
                f"action {a!r} is not available at vertex {s!r}: expected 0 <= s < "
                f"{self.n_states} and a slot with action_mask[s, a] True"
            )
        return self._trajectories[key].copy()

    # --- paths ----------------------------------------------------------------------
    def _check_policy(self, policy) -> np.ndarray:
        pi = np.asarray(policy)
        S = self.n_states
        if pi.shape != (S,) or not np.issubdtype(pi.dtype, np.integer):
            raise WorldError(
                f"`policy` must be an int array of shape ({S},) (one action slot per vertex), "
                f"got {pi.dtype} array of shape {pi.shape}"
            )
        mask = self.mdp.action_mask
        live = ~self.mdp.terminal
        bad = live & ((pi < 0) | (pi >= self.n_actions))
        if not bad.any():
            bad = live & ~mask[np.arange(S), np.clip(pi, 0, self.n_actions - 1)]
        if bad.any():
            s = int(np.flatnonzero(bad)[0])
            raise WorldError(f"`policy`[{s}] = {int(pi[s])} is not an available action at {s}")
        return pi.astype(np.int64)

    def _check_vertex(self, name: str, s) -> int:
        if (
            isinstance(s, bool)
            or not isinstance(s, numbers.Integral)
            or not 0 <= s < self.n_states
        ):
            raise WorldError(f"`{name}` must be a vertex 0 <= s < {self.n_states}, got {s!r}")
        return int(s)

    def vertex_path(self, policy, *, start: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Vertices and actions of ``policy`` from ``start`` when every controller succeeds.

        Parameters
        ----------
        policy : array_like of int, shape (S,)
            Deterministic policy (action slot per vertex).
        start : int, optional
            First vertex; :attr:`start_vertex` by default.

        Returns
        -------
        vertices : ndarray of int64, shape (n + 1,)
            From ``start`` to the goal.
        actions : ndarray of int64, shape (n,)
            ``actions[i]`` is taken at ``vertices[i]``.

        Raises
        ------
        WorldError
            For an invalid policy or start, or a policy whose nominal path revisits a
            vertex (it never reaches the goal).
        """
        pi = self._check_policy(policy)
        s = self.start_vertex if start is None else self._check_vertex("start", start)
        verts, acts, seen = [s], [], {s}
        while not self.mdp.terminal[s]:
            a = int(pi[s])
            s = int(self._targets[s, a])
            if s in seen:
                raise WorldError(
                    f"`policy` loops: its nominal path from vertex {verts[0]} returns to vertex "
                    f"{s} after {len(acts) + 1} controllers without reaching the goal"
                )
            acts.append(a)
            verts.append(s)
            seen.add(s)
        return np.array(verts, dtype=np.int64), np.array(acts, dtype=np.int64)

    def path(self, policy=None, *, vertices=None, start: int | None = None) -> np.ndarray:
        """The concatenated nominal trajectory of a policy or a vertex sequence.

        Parameters
        ----------
        policy : array_like of int, shape (S,), optional
            Follow this policy from ``start`` (see :meth:`vertex_path`).
        vertices : array_like of int, shape (n + 1,), optional
            Instead of a policy, a sequence of vertices, each pair joined by an edge.
        start : int, optional
            First vertex of a policy's path; :attr:`start_vertex` by default.

        Returns
        -------
        ndarray, shape (T, 3)
            Poses every ``dt`` seconds; each edge's trajectory starts at its source
            vertex's pose, so a jump of at most the arrival tolerance separates two edges.

        Raises
        ------
        WorldError
            If neither or both of ``policy`` and ``vertices`` are given, or two consecutive
            vertices are not joined by an edge.
        """
        if (policy is None) == (vertices is None):
            raise WorldError("give exactly one of `policy` and `vertices`")
        if policy is not None:
            verts, acts = self.vertex_path(policy, start=start)
        else:
            verts = np.asarray(vertices)
            if verts.ndim != 1 or verts.size < 1 or not np.issubdtype(verts.dtype, np.integer):
                raise WorldError(
                    f"`vertices` must be a 1-D int array of vertices, got {verts.dtype} array "
                    f"of shape {verts.shape}"
                )
            acts = []
            for i, (u, v) in enumerate(zip(verts[:-1], verts[1:], strict=True)):
                u = self._check_vertex(f"vertices[{i}]", u)
                hit = np.flatnonzero(self._targets[u] == v)
                if hit.size == 0:
                    raise WorldError(
                        f"`vertices`[{i}] = {u} and `vertices`[{i + 1}] = {int(v)} are not "
                        "joined by an edge (controller)"
                    )
                acts.append(int(hit[0]))
        pieces = [self._poses[int(verts[0])][None, :]]
        for u, a in zip(verts[:-1], acts, strict=True):
            pieces.append(self._trajectories[(int(u), int(a))][1:])
        return np.concatenate(pieces, axis=0)

    def rollout(
        self,
        policy,
        *,
        rng: np.random.Generator | int | None,
        start: int | None = None,
        max_steps: int = 1000,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Sample one episode of ``policy`` from the graph's transition probabilities.

        Parameters
        ----------
        policy : array_like of int, shape (S,)
        rng : Generator or int
        start : int, optional
            :attr:`start_vertex` by default.
        max_steps : int, default 1000
            Most controllers executed (an episode that has not arrived stops there).

        Returns
        -------
        states : ndarray of int64, shape (n + 1,)
            Visited vertices (a failed controller repeats its source vertex).
        actions : ndarray of int64, shape (n,)
        """
        pi = self._check_policy(policy)
        if rng is None:
            raise ParameterError("`rng` must be a Generator or an int seed, got None")
        if isinstance(max_steps, bool) or not isinstance(max_steps, numbers.Integral):
            raise ParameterError(f"`max_steps` must be an int >= 1, got {max_steps!r}")
        if max_steps < 1:
            raise ParameterError(f"`max_steps` must be an int >= 1, got {max_steps!r}")
        gen = np.random.default_rng(rng)
        mdp = self.mdp
        A = mdp.n_actions
        s = self.start_vertex if start is None else self._check_vertex("start", start)
        states, actions = [s], []
        for _ in range(int(max_steps)):
            if mdp.terminal[s]:
                break
            a = int(pi[s])
            lo, hi = mdp.indptr[s * A + a], mdp.indptr[s * A + a + 1]
            s = int(gen.choice(mdp.indices[lo:hi], p=mdp.probs[lo:hi]))
            actions.append(a)
            states.append(s)
        return np.array(states, dtype=np.int64), np.array(actions, dtype=np.int64)

    # --- drawing --------------------------------------------------------------------
    def plot(self, ax: Axes | None = None, policy=None) -> Axes:
        """Draw the vertices (with headings), every edge's trajectory, start, goal and a policy.

        Parameters
        ----------
        ax : matplotlib Axes, optional
            New figure by default.
        policy : array_like of int, shape (S,), optional
            Its nominal path from the start is drawn in bold.

        Returns
        -------
        Axes
        """
        if ax is None:
            import matplotlib.pyplot as plt

            _, ax = plt.subplots(figsize=(6, 6))
        from matplotlib.collections import LineCollection
        from matplotlib.patches import Circle, Rectangle

        from pm_birl.worlds.navigation.plotting import plot_scene
        from pm_birl.worlds.navigation.scene import Scene

        width, height = (float(v) for v in self.scene.area)
        if isinstance(self.scene, Scene):
            plot_scene(self.scene, ax=ax, personal_space=False)
        else:
            ax.add_patch(Rectangle((0, 0), width, height, fill=False, color="k", lw=1))
            goal = self._poses[self.goal_vertex]
            ax.add_patch(
                Circle(goal[:2], float(self.scene.goal_radius), color="C2", alpha=0.4, zorder=2)
            )
        segs = [traj[:, :2] for traj in self._trajectories.values()]
        ax.add_collection(LineCollection(segs, colors="0.6", linewidths=0.4, zorder=1))
        P = self._poses
        live = np.arange(self.n_states) != self.goal_vertex
        ax.quiver(
            P[live, 0], P[live, 1], np.cos(P[live, 2]), np.sin(P[live, 2]),
            angles="xy", scale_units="xy", scale=4.0, width=0.004, color="C0", zorder=2,
        )  # fmt: skip
        ax.plot(P[live, 0], P[live, 1], ".", color="C0", ms=3, zorder=2)
        st = P[self.start_vertex]
        ax.plot(st[0], st[1], "s", color="C3", ms=7, zorder=3, label="start")
        if policy is not None:
            path = self.path(policy)
            ax.plot(path[:, 0], path[:, 1], "-", color="C3", lw=2, zorder=3, label="policy")
        ax.set_xlim(0, width)
        ax.set_ylim(0, height)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        return ax

    def __repr__(self) -> str:
        return (
            f"NavigationGraph(S={self.n_states}, A={self.n_actions}, edges={self.n_edges}, "
            f"features={list(self.feature_names)}, start={self.start_vertex}, "
            f"goal={self.goal_vertex})"
        )


# ---------------------------------------------------------------------------------------
# parameter checks
# ---------------------------------------------------------------------------------------
def _probability(name: str, value, *, open_low: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParameterError(f"`{name}` must be a number in [0, 1], got {value!r}")
    v = float(value)
    if not (0.0 <= v <= 1.0) or (open_low and v == 0.0):
        form = "(0, 1]" if open_low else "[0, 1]"
        raise ParameterError(f"`{name}` must lie in {form}, got {value!r}")
    return v


def _duration_range(value, controller: POSQController) -> tuple[float, float]:
    try:
        lo, hi = value
    except (TypeError, ValueError):
        raise ParameterError(
            f"`duration_range` must be a pair (min, max) of seconds, got {value!r}"
        ) from None
    lo = float(lo) if isinstance(lo, numbers.Real) and not isinstance(lo, bool) else math.nan
    hi = float(hi) if isinstance(hi, numbers.Real) and not isinstance(hi, bool) else math.nan
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
        raise ParameterError(
            f"`duration_range` must be (min, max) seconds with 0 <= min < max, got {value!r}"
        )
    if hi > controller.max_duration:
        raise ParameterError(
            f"`duration_range` max = {hi!r} s exceeds the controller's `max_duration` = "
            f"{controller.max_duration!r} s; no run lasts longer than that"
        )
    return lo, hi


def _demonstration_poses(demonstrations, spacing: float) -> list[np.ndarray]:
    if isinstance(demonstrations, np.ndarray) and demonstrations.ndim == 2:
        demonstrations = [demonstrations]
    out = []
    for i, path in enumerate(demonstrations):
        p = as_finite_float_array(f"demonstrations[{i}]", path, ndim=2, error=DemonstrationError)
        if p.shape[1] != 3 or p.shape[0] < 1:
            raise DemonstrationError(
                f"`demonstrations`[{i}] must be a path of poses (x, y, theta), shape (T, 3) "
                f"with T >= 1, got shape {p.shape}"
            )
        keep = [0]
        for t in range(1, p.shape[0]):
            if np.hypot(*(p[t, :2] - p[keep[-1], :2])) >= spacing:
                keep.append(t)
        out.append(p[keep])
    if not out:
        raise DemonstrationError("`demonstrations` must hold at least one path, got none")
    return out


# ---------------------------------------------------------------------------------------
# the builder
# ---------------------------------------------------------------------------------------
class _Builder:
    """Growing vertex and edge sets; vertex 0 is the start, vertex 1 the goal."""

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
        ControllerGraph on them (vertex ``i`` is ``kept[i]``), their optimal values, and the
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
        world = ControllerGraph.from_arrays(P, feats, self.p["discount"], terminal=term)
        res = policy_iteration(world, np.ones(1))
        best: list[int] = []
        if 0 in index:
            targets = np.full((S, A), -1, dtype=np.int64)
            targets[src, slot] = dst
            s, seen = index[0], set()
            while s != g and s not in seen:
                seen.add(s)
                best.append(kept[s])
                s = int(targets[s, int(res.policy[s])])
        return kept, world, res.V, best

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
        kept, _world, V, best = state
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


def build_navigation_graph(
    scene,
    *,
    rng: np.random.Generator | int | None,
    controller: POSQController | None = None,
    demonstrations: Sequence | None = None,
    demo_spacing: float = 0.8,
    n_initial: int | None = None,
    max_vertices: int = 150,
    vertices_per_round: int = 1,
    samples_per_round: int = 20,
    max_rounds: int = 200,
    connection_radius: float = 1.8,
    min_separation: float = 0.5,
    exploration_threshold: float = 1.2,
    best_policy_probability: float = 0.4,
    max_edges: int = 3000,
    max_out_degree: int = 12,
    duration_range: tuple[float, float] = (0.3, 8.0),
    min_success: float = 0.5,
    heading: str = "goal",
    weights=None,
    time_feature: str | None = None,
    discount: float = 0.99,
) -> NavigationGraph:
    """Build the controller graph of ``scene`` by sampling and refinement.

    Parameters
    ----------
    scene : Scene
        A :class:`pm_birl.worlds.navigation.Scene`, or anything with ``area``, ``start``
        (3,), ``goal`` (2,), ``goal_radius``, ``feature_names``, ``is_free(xy)`` (which
        keeps the robot's radius clear of obstacles), ``sample_free(n, *, rng)`` and
        ``path_features(path, dt)``.
    rng : Generator or int
        The only source of randomness (sampling, headings, noisy rollouts, choices); the
        same seed gives the same graph.
    controller : POSQController, optional
        The local controller; ``POSQController()`` by default.
    demonstrations : sequence of array_like, each of shape (T, 3), optional
        Expert paths ``(x, y, theta)``; a pose every ``demo_spacing`` metres along each
        becomes an initial vertex (keeping its heading).
    demo_spacing : float, default 0.8
        Distance (m) between the demonstration poses taken as vertices.
    n_initial : int, optional
        Uniform samples of the free space among the initial vertices; 30 without
        demonstrations, 0 with.
    max_vertices : int, default 150
        Most vertices sampled, the goal included (the reference's "maximum samples").
    vertices_per_round : int, default 1
        Vertices expanded (sampled around) per refinement round.
    samples_per_round : int, default 20
        Positions sampled around each expanded vertex.
    max_rounds : int, default 200
        Most refinement rounds.
    connection_radius : float, default 1.8
        Vertices closer than this (m) are joined by candidate controllers both ways; also
        the radius of the sampling disc and of the value-variance region.
    min_separation : float, default 0.5
        No two vertices are closer than this (m).
    exploration_threshold : float, default 1.2
        Local variance of vertex values (s^2 under the default time cost) above which a
        region counts as unresolved and is explored.
    best_policy_probability : float, default 0.4
        Probability of expanding a vertex of the current best policy's path.
    max_edges : int, default 3000
        Refinement stops once the graph holds this many controllers (checked after each
        round). The early reference implementation used 360 for graphs of 100 samples;
        with 150 vertices of about ten controllers each, 3000 is the matching budget.
    max_out_degree : int, default 12
        Most controllers per vertex (the shortest are kept, an edge into the goal first);
        this bounds the number of action slots ``A``.
    duration_range : (float, float), default (0.3, 8.0)
        Nominal controller durations (s) accepted as edges; max <= the controller's
        ``max_duration``.
    min_success : float, default 0.5
        Smallest success probability (fraction of noisy rollouts) of a kept controller.
    heading : {"goal", "sample"}, default "goal"
        Headings of sampled vertices: toward the goal centre, or uniform in ``[-pi, pi)``.
    weights : array_like, shape (K,), optional
        Reward weights on the edge features used to solve the graph during refinement;
        by default the reward is ``-duration`` (a stochastic shortest-time path).
    time_feature : str, optional
        If given, the edge duration (s) is appended as a last feature with this name.
    discount : float, default 0.99
        Discount of the resulting world, in ``[0, 1)``.

    Returns
    -------
    NavigationGraph

    Raises
    ------
    ParameterError
        For any parameter out of range (named with its value and expected form).
    DemonstrationError
        For a demonstration that is not a finite ``(T, 3)`` array, or a demonstration pose
        that is not free in the scene.
    WorldError
        "goal unreachable" if no chain of controllers leads from the start to the goal.
    """
    if rng is None:
        raise ParameterError("`rng` must be a Generator or an int seed, got None")
    gen = np.random.default_rng(rng)
    if controller is None:
        controller = POSQController()
    if not isinstance(controller, POSQController):
        raise ParameterError(
            f"`controller` must be a POSQController, got {type(controller).__name__}"
        )
    if heading not in HEADING_MODES:
        raise ParameterError(f"`heading` must be one of {HEADING_MODES}, got {heading!r}")
    F = len(scene.feature_names)
    K = F + int(time_feature is not None)
    if time_feature is not None and (
        not isinstance(time_feature, str) or time_feature in scene.feature_names
    ):
        raise ParameterError(
            f"`time_feature` must be a str not among the scene's feature names "
            f"{tuple(scene.feature_names)}, got {time_feature!r}"
        )
    if weights is not None:
        weights = as_finite_float_array("weights", weights, ndim=1, error=ParameterError)
        if weights.shape != (K,):
            raise ParameterError(
                f"`weights` must have shape ({K},), one weight per edge feature, got shape "
                f"{weights.shape}"
            )
    params = {
        "connection_radius": _positive("connection_radius", connection_radius),
        "min_separation": _positive("min_separation", min_separation),
        "exploration_threshold": _positive("exploration_threshold", exploration_threshold),
        "best_policy_probability": _probability(
            "best_policy_probability", best_policy_probability
        ),
        "max_out_degree": check_int("max_out_degree", max_out_degree, lower=1),
        "duration_range": _duration_range(duration_range, controller),
        "min_success": _probability("min_success", min_success, open_low=True),
        "heading": heading,
        "weights": weights,
        "time_feature": time_feature,
        "discount": check_discount(discount, error=ParameterError),
    }
    max_vertices = check_int("max_vertices", max_vertices, lower=3)
    vertices_per_round = check_int("vertices_per_round", vertices_per_round, lower=1)
    samples_per_round = check_int("samples_per_round", samples_per_round, lower=1)
    max_rounds = check_int("max_rounds", max_rounds, lower=0)
    max_edges = check_int("max_edges", max_edges, lower=1)
    demo_spacing = _positive("demo_spacing", demo_spacing)
    if n_initial is None:
        n_initial = 0 if demonstrations is not None else 30
    n_initial = check_int("n_initial", n_initial, lower=0)

    b = _Builder(scene, controller, params=params, rng=gen)
    # 1. initial vertices
    if demonstrations is not None:
        for i, poses in enumerate(_demonstration_poses(demonstrations, demo_spacing)):
            free = b._free(poses[:, :2])
            if not free.all():
                t = int(np.flatnonzero(~free)[0])
                raise DemonstrationError(
                    f"`demonstrations`[{i}] passes through {poses[t, :2].tolist()}, which is "
                    "not free in the scene (`scene.is_free` is False there); expected a "
                    "collision-free path"
                )
            room = max_vertices - len(b.poses)
            xy = poses[:, :2]
            keep = []
            for j in range(xy.shape[0]):
                if len(keep) >= room:
                    break
                dmin = np.min(np.hypot(*(b.poses[:, :2] - xy[j]).T))
                if dmin >= params["min_separation"]:
                    keep.append(j)
                    b.add(poses[j])
    room = max_vertices - len(b.poses)
    want = min(n_initial, room)
    for _ in range(20):
        if want <= 0:
            break
        xy = np.asarray(scene.sample_free(2 * want, rng=gen), dtype=np.float64).reshape(-1, 2)
        acc = b.accept(xy, want)
        b.add(np.column_stack([acc, b.headings(acc)]))
        want -= len(acc)
    b.connect(np.arange(len(b.poses)))

    # 2. refinement
    state = b.solve()
    rounds = 0
    while rounds < max_rounds and len(b.poses) < max_vertices and b.n_edges() < max_edges:
        rounds += 1
        new = []
        for _ in range(vertices_per_round):
            c = b.expand_choice(state)
            r = params["connection_radius"] * np.sqrt(gen.random(samples_per_round))
            ang = gen.uniform(-np.pi, np.pi, samples_per_round)
            xy = b.poses[c, :2] + np.column_stack([r * np.cos(ang), r * np.sin(ang)])
            acc = b.accept(xy, max_vertices - len(b.poses))
            new.append(b.add(np.column_stack([acc, b.headings(acc)])))
        b.connect(np.concatenate(new))
        state = b.solve()
    logger.info(
        "navigation graph: %d vertices sampled, %d controllers kept of %d simulated, %d rounds",
        len(b.poses), len(b.edges), b.n_candidates, rounds,
    )  # fmt: skip

    # 3. result
    if state is None or 0 not in state[0]:
        raise WorldError(
            f"goal unreachable: no chain of controllers leads from the start "
            f"{np.asarray(scene.start).tolist()} to the goal {np.asarray(scene.goal).tolist()} "
            f"after {rounds} rounds ({len(b.poses)} vertices, {len(b.edges)} controllers); "
            "raise `max_vertices`, `max_rounds`, `connection_radius` or the controller's "
            "`max_duration`, or lower `min_success` or `min_separation`"
        )
    kept = state[0]
    dropped = len(b.poses) - len(kept)
    if dropped:
        logger.info("navigation graph: %d vertices cannot reach the goal, removed", dropped)
    return _result(b, kept, scene=scene, controller=controller, time_feature=time_feature)


def _result(b: _Builder, kept: list[int], *, scene, controller, time_feature) -> NavigationGraph:
    index = {v: i for i, v in enumerate(kept)}
    out = b.selected()
    G = nx.DiGraph()
    for v in kept:
        G.add_node(index[v], pose=b.poses[v].copy(), x=b.poses[v].copy())
    for u in kept:
        if u == b.goal:
            continue
        a = 0
        for v, (prob, dur, traj, f) in out[u]:
            if v not in index:
                continue
            G.add_edge(
                index[u], index[v], action=a, probability=prob, features=np.array(f),
                duration=dur, trajectory=traj,
            )  # fmt: skip
            a += 1
    names = tuple(scene.feature_names) + ((time_feature,) if time_feature is not None else ())
    world = ControllerGraph(
        G,
        discount=b.p["discount"],
        goals=[index[b.goal]],
        feature_names=names,
        start_states=[index[0]],
    )
    return NavigationGraph(
        world, scene=scene, start_vertex=index[0], goal_vertex=index[b.goal], dt=controller.dt
    )
