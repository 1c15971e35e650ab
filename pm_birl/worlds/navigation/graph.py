"""The controller graph of a navigation scene: :class:`NavigationGraph`.

:func:`~pm_birl.worlds.navigation.builder.build_navigation_graph` builds it; this module
holds the result: a :class:`~pm_birl.worlds.graph.ControllerGraph` whose vertices are
robot poses ``(x, y, theta)`` and whose edges are POSQ controllers between them, with the
vertex poses, the nominal trajectory and duration of each controller, the nominal paths
of policies, episodes drawn with the package's one rollout loop
(:func:`pm_birl.planning.rollout.simulate`) and a drawing.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import networkx as nx
import numpy as np

from pm_birl._validation import check_int, is_int
from pm_birl.errors import ParameterError, WorldError
from pm_birl.mdp import CompiledMDP
from pm_birl.planning.rollout import simulate
from pm_birl.worlds.graph import ControllerGraph

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["NavigationGraph"]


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
        if not is_int(s) or not 0 <= s < self.n_states:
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

        Notes
        -----
        The episode is drawn by :func:`pm_birl.planning.rollout.simulate`, the package's
        one rollout loop, with ``policy`` as a one-hot stochastic policy: one seed gives
        the same episode here as through the other entry points.
        """
        pi = self._check_policy(policy)
        if rng is None:
            raise ParameterError("`rng` must be a Generator or an int seed, got None")
        max_steps = check_int("max_steps", max_steps, lower=1)
        s = self.start_vertex if start is None else self._check_vertex("start", start)
        mdp = self.mdp
        live = np.flatnonzero(~mdp.terminal)
        onehot = np.zeros((1, self.n_states, self.n_actions))
        onehot[0, live, pi[live]] = 1.0
        run = simulate(
            mdp.arrays,
            onehot,
            np.array([s], dtype=np.int64),
            n_trajectories=1,
            horizon=max_steps,
            rng=np.random.default_rng(rng),
        )
        return np.append(run.states, run.last_states[0]), run.actions

    # --- drawing --------------------------------------------------------------------
    def plot(self, ax: Axes | None = None, policy=None) -> Axes:
        """Draw the vertices (with headings), every edge's trajectory, start, goal and a policy.

        :func:`pm_birl.worlds.navigation.plotting.plot_graph`, with its legend (one entry
        per kind drawn).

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
        from pm_birl.worlds.navigation.plotting import plot_graph

        return plot_graph(self, ax, policy=policy)

    def __repr__(self) -> str:
        return (
            f"NavigationGraph(S={self.n_states}, A={self.n_actions}, edges={self.n_edges}, "
            f"features={list(self.feature_names)}, start={self.start_vertex}, "
            f"goal={self.goal_vertex})"
        )
