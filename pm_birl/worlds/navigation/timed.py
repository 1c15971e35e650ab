"""The time-expanded controller graph of a moving scene: :class:`TimedGraph`.

In a moving scene the cost of a controller depends on *when* the robot drives it: the
people it passes are elsewhere a few seconds later. :func:`build_timed_graph` puts time
in the state. From a :class:`~pm_birl.worlds.navigation.graph.NavigationGraph` with
``S_nav`` vertices it builds ``K`` copies of the graph, one per *time slice* of width
``slice`` seconds; state ``s = k * S_nav + v`` is vertex ``v`` at slice ``k``, time
``t_k = t_origin + k * slice`` (``t_origin`` the scene's clock).

* Controller ``a`` of vertex ``v`` from slice ``k`` (the same action slot as in the
  navigation graph) takes ``n[v, a] = max(1, round(duration[v, a] / slice))`` slices.
  It reaches ``(targets[v, a], min(K - 1, k + n))`` with the controller's success
  probability and, on failure, leaves the robot at ``(v, min(K - 1, k + n))``: a failed
  attempt takes the controller's time (the navigation graph's own failure outcomes, if it
  has any, are kept in the same way).
* Its features are ``scene.paths_features(trajectory, dt, t0=t_k)``: the controller's
  nominal trajectory scored against the people where the crowd model puts them while the
  robot drives it, starting at the slice's time.
* With ``wait=True`` (the default) every non-goal vertex has one more action slot,
  ``A_nav`` (the last), *wait*: stand still at the vertex pose for one slice, to
  ``(v, min(K - 1, k + 1))`` with probability 1, scored as the standing pose against the
  people of that slice. Without it a robot can only let a walker pass by a detour.
* The last slice ``K - 1`` is the scene frozen at its time (a static copy,
  ``scene.at_time(t_{K-1})`` without its crowd): its controllers stay in the last slice,
  so a robot that has not arrived by then keeps paying the costs of driving (there is no
  free time-out). It has no wait: nothing changes in a frozen scene, and a wait that
  loops on itself would let a policy that stands still forever pay a bounded
  ``r_wait / (1 - discount)`` (measured: with 0.5 s slices the polite and merge policies
  of the airport then never left the start). The goal vertex is terminal at every slice.
* The discount applies once per controller (and per wait), as in the navigation graph: on
  a static scene the value of ``(v, k)`` is the navigation graph's value of ``v`` at every
  slice (tested).

:attr:`TimedGraph.world` is a :class:`~pm_birl.worlds.graph.ControllerGraph`, so every
planner, Op, likelihood and :func:`~pm_birl.fitting.trajectory.fit_trajectory_birl` work on
it unchanged; :meth:`TimedGraph.state`, :meth:`TimedGraph.vertex_of` and
:meth:`TimedGraph.time_of` map ``(vertex, time)`` to states and back.

Choosing the slice width and the number of slices
-------------------------------------------------
Measured on ``presets.airport(rng=0)`` with its 150-vertex graph (1570 controllers of
0.8-8 s, fastest path 20.7 s; ``benchmarks/bench_closed_loop.py --fidelity``), along the
timed graph's optimal path of each behaviour (polite, sociable, rude, merge, no_merge):
"lag" is the largest difference between the slice time at which the graph scores a
controller and the time the robot really starts it, "error" the relative difference of
the path's people features (relation, social, density, flow heading) between the two.

=========  =======  ========  ================  ================  ===============
slice      states   build     round: error      ceil: error       round: lag
=========  =======  ========  ================  ================  ===============
0.5 s      12600    2.6 s     3-15 %            3-15 %            0.2-0.8 s
1.0 s      6450     1.2 s     0.6-4.5 %         6-25 %            0.3-1.1 s
2.0 s      3300     0.6 s     2-14 %            11-45 %           0.9-2.4 s
=========  =======  ========  ================  ================  ===============

Rounding durations to the *nearest* slice keeps the lag a random walk around 0; rounding
up drifts by half a slice per controller (3-3.6 s at 1 s slices). 0.5 s slices double the
states and do not score better: each wait is discounted like a whole controller, so the
polite, sociable and merge policies wait 80 slices (40 s) before leaving, an artefact of
the per-controller discount that shrinks with wider slices (at 1 s the polite policy
waits 4 s to let people pass, the others drive on). Hence ``slice = 1 s``. The default
``n_slices`` is ``max(20, ceil(2 * T_fast / slice) + 1)``, ``T_fast`` the nominal duration
of the fastest path from the start to the goal (43 slices on the airport): twice the
fastest time leaves room for waits and detours (the paths above take 21-28 s).
"""

from __future__ import annotations

import dataclasses
import heapq
import logging
import math

import numpy as np

from pm_birl._validation import as_finite_float_array, check_int, check_real
from pm_birl.errors import ParameterError, WorldError
from pm_birl.mdp import CompiledMDP
from pm_birl.worlds.graph import ControllerGraph
from pm_birl.worlds.navigation.graph import NavigationGraph

__all__ = ["TimedGraph", "build_timed_graph", "fastest_time"]

logger = logging.getLogger(__name__)

#: Slices of a time are ``floor((t - t_origin) / slice + _EPS)``.
_EPS = 1e-9


def fastest_time(nav: NavigationGraph) -> float:
    """Nominal duration (s) of the fastest chain of controllers from the start to the goal.

    Dijkstra on the controllers' nominal durations (every controller assumed to succeed).

    Parameters
    ----------
    nav : NavigationGraph

    Returns
    -------
    float
        Seconds; ``inf`` if the goal cannot be reached.
    """
    targets, durations = nav.targets, nav.durations
    best = np.full(nav.n_states, np.inf)
    best[nav.start_vertex] = 0.0
    heap = [(0.0, nav.start_vertex)]
    while heap:
        d, v = heapq.heappop(heap)
        if d > best[v]:
            continue
        if v == nav.goal_vertex:
            return float(d)
        for a in np.flatnonzero(targets[v] >= 0):
            u = int(targets[v, a])
            nd = d + float(durations[v, a])
            if nd < best[u]:
                best[u] = nd
                heapq.heappush(heap, (nd, u))
    return math.inf


def _check_nav(nav) -> NavigationGraph:
    if not isinstance(nav, NavigationGraph):
        raise WorldError(f"`nav` must be a NavigationGraph, got {type(nav).__name__}")
    scene = nav.scene
    names = tuple(nav.feature_names)
    scene_names = tuple(getattr(scene, "feature_names", ()))
    F = len(scene_names)
    if names[:F] != scene_names or len(names) > F + 1:
        raise WorldError(
            f"`nav`'s features {names} must be its scene's features {scene_names}, optionally "
            "followed by one duration feature (build_navigation_graph's `time_feature`)"
        )
    return nav


def build_timed_graph(
    nav: NavigationGraph,
    *,
    slice: float = 1.0,  # noqa: A002  (the design's name for the slice width)
    n_slices: int | None = None,
    wait: bool = True,
) -> TimedGraph:
    """The time-expanded controller graph of a navigation graph's (moving) scene.

    See :mod:`pm_birl.worlds.navigation.timed` for the states, transitions and features,
    and for how the defaults were chosen.

    Parameters
    ----------
    nav : NavigationGraph
        Built on a moving (or static) :class:`~pm_birl.worlds.navigation.Scene`.
    slice : float, default 1.0
        Width of a time slice (s), > 0 and at least the controllers' time step ``nav.dt``.
    n_slices : int, optional
        ``K``, the number of slices, >= 2; ``max(20, ceil(2 * fastest_time(nav) / slice) +
        1)`` by default (the horizon is ``(K - 1) * slice`` seconds).
    wait : bool, default True
        Give every non-goal vertex a *wait* action (the last slot).

    Returns
    -------
    TimedGraph

    Raises
    ------
    WorldError
        If ``nav`` is not a NavigationGraph, or its features are not its scene's (plus
        at most one duration feature).
    ParameterError
        For a ``slice`` that is not a finite number >= ``nav.dt``, an ``n_slices`` that is
        not an int >= 2, or a ``wait`` that is not a bool.
    """
    nav = _check_nav(nav)
    width = check_real("slice", slice, lower=0.0, strict=True)
    if width < nav.dt - 1e-12:
        raise ParameterError(
            f"`slice` = {slice!r} s must be at least the controllers' time step nav.dt = "
            f"{nav.dt} s"
        )
    if n_slices is None:
        fast = fastest_time(nav)
        n_slices = max(20, math.ceil(2.0 * fast / width - 1e-9) + 1)
    K = check_int("n_slices", n_slices, lower=2)
    if not isinstance(wait, bool | np.bool_):
        raise ParameterError(f"`wait` must be a bool, got {wait!r}")
    return TimedGraph(nav, slice=width, n_slices=K, wait=bool(wait))


class TimedGraph:
    """A navigation graph with time in the state (see :mod:`pm_birl.worlds.navigation.timed`).

    Build it with :func:`build_timed_graph`.

    Parameters
    ----------
    nav : NavigationGraph
    slice : float
        Slice width (s).
    n_slices : int
        ``K``.
    wait : bool
        Whether every non-goal vertex has a wait action (slot ``A_nav``).

    Attributes
    ----------
    nav : NavigationGraph
    scene : Scene
        ``nav.scene``.
    slice : float
    n_slices : int
    wait : bool
    t_origin : float
        Time (s) of slice 0, the scene's clock.
    steps : ndarray of int64, shape (S_nav, A)
        Slices each action takes (0 where unavailable).
    """

    def __init__(self, nav: NavigationGraph, *, slice: float, n_slices: int, wait: bool) -> None:  # noqa: A002
        self.nav = nav
        self.scene = nav.scene
        self.slice = float(slice)
        self.n_slices = int(n_slices)
        self.wait = bool(wait)
        self.t_origin = float(getattr(self.scene, "time", 0.0))
        Sn, An = nav.n_states, nav.n_actions
        A = An + int(self.wait)
        self._Sn, self._An, self._A = Sn, An, A
        nm = nav.mdp
        goal = nav.goal_vertex
        mask = np.zeros((Sn, A), dtype=bool)
        mask[:, :An] = nm.action_mask
        if self.wait:
            mask[:, An] = True
        mask[goal] = False
        mask[nm.terminal] = False
        self._mask_nav = mask
        # per slice: no wait in the last, frozen slice (nothing changes there)
        self._mask = np.broadcast_to(mask[None], (self.n_slices, Sn, A)).copy()
        if self.wait:
            self._mask[-1, :, An] = False
        # slices per action
        dur = np.where(mask[:, :An], nav.durations, 0.0)
        steps = np.zeros((Sn, A), dtype=np.int64)
        steps[:, :An] = np.where(
            mask[:, :An], np.maximum(1, np.rint(dur / self.slice)).astype(np.int64), 0
        )
        if self.wait:
            steps[:, An] = np.where(mask[:, An], 1, 0)
        self.steps = steps
        steps.setflags(write=False)
        # successors of each pair, padded: (Sn, A, M) vertices and probabilities
        counts = np.diff(nm.indptr).reshape(Sn, An)
        M = max(1, int(counts.max(initial=1)))
        succ_u = np.zeros((Sn, A, M), dtype=np.int64)
        succ_p = np.zeros((Sn, A, M))
        rows = np.repeat(np.arange(Sn * An), np.diff(nm.indptr))
        pos = np.arange(nm.indices.size) - np.repeat(nm.indptr[:-1], np.diff(nm.indptr))
        succ_u[rows // An, rows % An, pos] = nm.indices
        succ_p[rows // An, rows % An, pos] = nm.probs
        if self.wait:
            succ_u[:, An, 0] = np.arange(Sn)
            succ_p[:, An, 0] = np.where(mask[:, An], 1.0, 0.0)
        succ_p[~mask] = 0.0
        self._succ_u, self._succ_p = succ_u, succ_p
        # padded nominal trajectories (final pose repeated) and their lengths (poses)
        self._dt = nav.dt
        n_wait = max(1, int(round(self.slice / self._dt)))
        lengths = np.zeros((Sn, A), dtype=np.int64)
        trajs: dict[tuple[int, int], np.ndarray] = {}
        poses = nav.poses
        for v, a in zip(*np.nonzero(mask[:, :An]), strict=True):
            tr = nav.trajectory(int(v), int(a))
            trajs[(int(v), int(a))] = tr
            lengths[v, a] = tr.shape[0]
        if self.wait:
            lengths[:, An] = np.where(mask[:, An], n_wait + 1, 0)
        T_max = int(lengths.max(initial=1))
        pad = np.zeros((Sn, A, T_max, 3))
        for (v, a), tr in trajs.items():
            pad[v, a, : tr.shape[0]] = tr
            pad[v, a, tr.shape[0] :] = tr[-1]
        if self.wait:
            pad[:, An] = poses[:, None, :]
        self._pad, self._lengths = pad, lengths
        # duration feature appended by the builder (time-invariant), if any
        F = len(self.scene.feature_names)
        self._F = F
        self._n_extra = len(nav.feature_names) - F
        self._extra = np.zeros((Sn, A, self._n_extra))
        if self._n_extra:
            self._extra[:, :An] = nm.features[:, :, F:]
            if self.wait:
                self._extra[:, An, :] = self.slice
        # build-time features, slice by slice
        feats = np.zeros((self.n_slices, Sn, A, len(nav.feature_names)))
        for k in range(self.n_slices):
            feats[k] = self._slice_features_exact(k)
        self._features = feats.reshape(self.n_slices * Sn, A, -1)
        self._world = self._compile(self._features)
        logger.info("timed graph: %r", self)

    # --- construction ---------------------------------------------------------------
    def _slice_features_exact(self, k: int) -> np.ndarray:
        """Build-time features of slice ``k``, shape (S_nav, A, K): the scene's own
        ``paths_features``, grouped by trajectory length."""
        scene = self.scene
        t_k = self.time_of_slice(k)
        last = k == self.n_slices - 1
        if last and scene.moving:
            frozen = dataclasses.replace(scene.at_time(t_k), crowd=None)
            score = lambda paths: frozen.paths_features(paths, self._dt)  # noqa: E731
        else:
            score = lambda paths: scene.paths_features(paths, self._dt, t0=t_k)  # noqa: E731
        out = np.zeros((self._Sn, self._A, self._F + self._n_extra))
        mask, L = self._mask[k], self._lengths
        for T in np.unique(L[mask]):
            v, a = np.nonzero(mask & (L == T))
            out[v, a, : self._F] = score(self._pad[v, a, :T])
        out[:, :, self._F :] = self._extra
        out[~mask] = 0.0
        return out

    def _compile(self, features: np.ndarray) -> ControllerGraph:
        K, Sn, A, M = self.n_slices, self._Sn, self._A, self._succ_u.shape[2]
        S = K * Sn
        kk = np.minimum(K - 1, np.arange(K)[:, None, None] + self.steps[None])  # (K, Sn, A)
        cols = kk[..., None] * Sn + self._succ_u[None]  # (K, Sn, A, M)
        probs = np.broadcast_to(self._succ_p[None], cols.shape)
        terminal = np.zeros(S, dtype=bool)
        terminal[np.arange(K) * Sn + self.nav.goal_vertex] = True
        mask = self._mask.reshape(S, A)
        keep = (probs > 0).reshape(S * A, M) & mask.reshape(S * A, 1)
        # merge duplicate successors (a failure outcome equal to the target) by summing
        import scipy.sparse as sp

        rows = np.broadcast_to(np.arange(S * A)[:, None], (S * A, M))[keep]
        P = sp.csr_array(
            (probs.reshape(S * A, M)[keep], (rows, cols.reshape(S * A, M)[keep])),
            shape=(S * A, S),
        )
        P.sum_duplicates()
        P.sort_indices()
        names = tuple(self.nav.feature_names)
        action_names = None
        start = self.state(self.nav.start_vertex, self.t_origin)
        self._mdp_args = (P.indptr, P.indices, P.data, mask)
        return ControllerGraph.from_arrays(
            P,
            features,
            self.nav.discount,
            action_mask=mask,
            terminal=terminal,
            feature_names=names,
            start_states=np.array([start]),
            action_names=action_names,
        )

    # --- the world ------------------------------------------------------------------
    @property
    def world(self) -> ControllerGraph:
        """The :class:`ControllerGraph` of the timed states."""
        return self._world

    @property
    def mdp(self) -> CompiledMDP:
        """Its planner arrays, so that ``pm_birl.planning.as_mdp(timed)`` works."""
        return self._world.mdp

    @property
    def n_states(self) -> int:
        """``S = n_slices * S_nav``."""
        return self.n_slices * self._Sn

    @property
    def n_actions(self) -> int:
        """``A = A_nav + wait``."""
        return self._A

    @property
    def n_vertices(self) -> int:
        """``S_nav``, the navigation graph's vertices."""
        return self._Sn

    @property
    def wait_action(self) -> int | None:
        """The slot of the wait action (``A_nav``), or None without waits."""
        return self._An if self.wait else None

    @property
    def feature_names(self) -> tuple[str, ...]:
        """The ``K`` feature names (the navigation graph's)."""
        return tuple(self.nav.feature_names)

    @property
    def discount(self) -> float:
        """The discount factor (per controller)."""
        return self.nav.discount

    @property
    def horizon(self) -> float:
        """Time (s) from slice 0 to the last, frozen slice: ``(K - 1) * slice``."""
        return (self.n_slices - 1) * self.slice

    @property
    def start_state(self) -> int:
        """The start vertex at slice 0."""
        return self.state(self.nav.start_vertex, self.t_origin)

    @property
    def features(self) -> np.ndarray:
        """Build-time features, shape ``(S, A, K)`` (a copy)."""
        return self._features.copy()

    def time_of_slice(self, k: int) -> float:
        """Absolute time (s) of slice ``k``: ``t_origin + k * slice``."""
        return self.t_origin + k * self.slice

    def slice_of(self, time: float) -> int:
        """The slice holding absolute time ``time``: ``min(K - 1, floor((time - t_origin) /
        slice))``; ``time`` must be ``>= t_origin``."""
        t = check_real("time", time, error=WorldError)
        if t < self.t_origin - 1e-9:
            raise WorldError(
                f"`time` = {time!r} is before the timed graph's first slice t_origin = "
                f"{self.t_origin}"
            )
        return int(min(self.n_slices - 1, math.floor((t - self.t_origin) / self.slice + _EPS)))

    def state(self, vertex: int, time: float) -> int:
        """Timed state of ``vertex`` at absolute time ``time``: ``slice_of(time) * S_nav +
        vertex``.

        Raises
        ------
        WorldError
            For a vertex outside ``0 .. S_nav - 1`` or a time before ``t_origin``.
        """
        v = check_int("vertex", vertex, lower=0, error=WorldError)
        if v >= self._Sn:
            raise WorldError(f"`vertex` must be 0 <= vertex < {self._Sn}, got {vertex!r}")
        return self.slice_of(time) * self._Sn + v

    def _check_state(self, s) -> int:
        s = check_int("state", s, lower=0, error=WorldError)
        if s >= self.n_states:
            raise WorldError(f"`state` must be 0 <= state < {self.n_states}, got {s!r}")
        return s

    def vertex_of(self, state: int) -> int:
        """Navigation vertex of a timed state."""
        return self._check_state(state) % self._Sn

    def slice_index(self, state: int) -> int:
        """Slice ``k`` of a timed state."""
        return self._check_state(state) // self._Sn

    def time_of(self, state: int) -> float:
        """Time (s) of a timed state's slice."""
        return self.time_of_slice(self.slice_index(state))

    def successor(self, state: int, action: int, *, arrived: bool = True) -> int:
        """The timed state after ``action`` in ``state``: its target (``arrived``) or its
        own vertex (a failure), ``steps`` slices later (clamped to the last slice)."""
        s = self._check_state(state)
        k, v = divmod(s, self._Sn)
        a = check_int("action", action, lower=0, error=WorldError)
        if a >= self._A or not self._mask[k, v, a]:
            raise WorldError(f"`action` = {action!r} is not available in timed state {s}")
        kk = min(self.n_slices - 1, k + int(self.steps[v, a]))
        u = int(self._succ_u[v, a, 0]) if arrived else v
        return kk * self._Sn + u

    def trajectory(self, vertex: int, action: int) -> np.ndarray:
        """Nominal trajectory (``T, 3``) of an action at a vertex (the wait stands still)."""
        v = check_int("vertex", vertex, lower=0, error=WorldError)
        a = check_int("action", action, lower=0, error=WorldError)
        if v >= self._Sn or a >= self._A or not self._mask_nav[v, a]:
            raise WorldError(f"`action` = {action!r} is not available at vertex {vertex!r}")
        return self._pad[v, a, : self._lengths[v, a]].copy()

    def with_features(self, features) -> CompiledMDP:
        """The timed world's planner arrays with other features (e.g. :meth:`rescored`'s).

        Parameters
        ----------
        features : array_like, shape (S, A, K)

        Returns
        -------
        CompiledMDP
        """
        f = as_finite_float_array("features", features, ndim=3, error=WorldError)
        m = self.mdp
        if f.shape != m.features.shape:
            raise WorldError(f"`features` must have shape {m.features.shape}, got {f.shape}")
        return CompiledMDP(
            m.indptr, m.indices, m.probs, f, m.discount,
            action_mask=m.action_mask, terminal=m.terminal,
            feature_names=m.feature_names, start_states=m.start_states,
        )  # fmt: skip

    def __repr__(self) -> str:
        return (
            f"TimedGraph(S={self.n_states} = {self.n_slices} slices x {self._Sn} vertices, "
            f"A={self._A}, slice={self.slice} s, horizon={self.horizon} s, wait={self.wait})"
        )
