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
  ``A_nav`` (the last), *wait*: stand still at the vertex pose for ``wait_slices``
  slices, to ``(v, min(K - 1, k + wait_slices))`` with probability 1, scored as the
  standing pose against the people of those seconds. Without it a robot can only let a
  walker pass by a detour. A wait lasts the median controller's duration (4 s on the
  airport) by default, because the discount applies once per action: a wait of one 1 s
  slice is discounted like a whole controller, so waiting (which postpones, and so
  discounts, every later cost) came out 3-4 times cheaper per second than driving.
  Measured on ``presets.airport(rng=0)``'s 150-vertex graph in closed loop: with 1 s
  waits the polite robot waited 14 times and arrived after 38.6 s, on a 110-vertex graph
  it waited 28 times and timed out at 47 s, merge waited 47 times and timed out; with
  waits of the median duration (4 s) polite arrived after 28.7-29.3 s and merge after
  23 s on the 150-vertex graph, merge after 30 s on the 110-vertex one, where polite
  still timed out on one seed of two (three waits for a gap in the flow at the goal).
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

Re-scoring in a receding window
-------------------------------
The features of the build are the crowd model's prediction from the scene's initial
people. While a robot drives, the people do something else (they react to it, and the
world is not the model), so :meth:`TimedGraph.rescored` re-scores the slices of a window
``[t_now, t_now + window]`` against a new prediction, :func:`predict_crowd`: the scene's
social-force model run forward from the people's *observed* positions and velocities at
``t_now`` (the robot is not in the prediction: its future is what is being planned).
Slices after the window keep their build-time features. The current slice's controllers
are scored from ``t_now`` itself (the robot starts them now), later slices from their
slice time, against the prediction interpolated linearly in time (its step is 0.2 s by
default; see :func:`predict_crowd`). With
``from_state`` only the controllers the robot can reach within the window from that
state are re-scored: the others do not change that state's ``Q``.
:class:`Replanner` does this at every decision of a closed-loop run: it keeps the values
of the slices after the window for one reward (solved once), re-scores the reachable
controllers of the window and solves the window by backward induction (exact: every
transition but those of the last slice goes to a later slice; the last slice is solved by
policy iteration when the window reaches it). ``benchmarks/bench_closed_loop.py``
measures it: on 150-vertex graphs of airports with 30 moving people (``presets.airport``
with 30 people and ``presets.busy_airport(n_people=30)``), at a load of 4-5 on 2 cores,
a replan takes 23-25 ms (median) with a 4 s window, 36 ms (28 Hz) with 6 s and 50-53 ms
(19 Hz) with 8 s; about 15 ms of it is the prediction, the rest mostly the re-scoring of
150-900 controllers, the solve under 1 ms. The default window is 6 s: the next one or two
controllers (median 4 s) and the people who will be near them, at three times the 10 Hz
target.

Choosing the slice width and the number of slices
-------------------------------------------------
Measured with ``benchmarks/bench_closed_loop.py --fidelity``, along the timed graph's
optimal path of each behaviour (polite, sociable, rude, merge, no_merge): "lag" is the
largest difference between the slice time at which the graph scores a controller and the
time the robot really starts it, "error" the relative difference of the path's people
features (relation, social, density, flow heading) between the two. Two scenes: the
default ``presets.airport(rng=0)`` (14 people, 150 vertices, 1570 controllers of 0.8-8 s,
fastest path 20.7 s; 1 s waits at the time) and the benchmark's airport of 30 people
(150 vertices, 1553 controllers; median-duration waits):

=========  =======  ========  ===========================  ===========================
slice      states   build     round: error (14 / 30 ppl)   ceil: error (14 / 30 ppl)
=========  =======  ========  ===========================  ===========================
0.5 s      12750    2.6-3.9s  3-15 % / 0.3-2.5 %           3-15 % / 1-10 %
1.0 s      6450     1.2-2.6s  0.6-4.5 % / 1-10 %           6-25 % / 1.5-17 %
2.0 s      3300     0.6-1.5s  2-14 % / 2-9 %               11-45 % / 2-25 %
=========  =======  ========  ===========================  ===========================

The lags of rounding to the nearest slice were 0.3-1.8 s at 1 s slices, of rounding up
3-5 s (a drift of half a slice per controller), hence the rounding. 0.5 s slices score
better on the busier scene but double the states, the build, the fit's world and the
controllers a replan re-scores (the largest part of its time); 2 s slices lag by up to
4.4 s, about a person's passing. Hence ``slice = 1 s``. The default ``n_slices`` is
``max(20, ceil(2 * T_fast / slice) + 1)``, ``T_fast`` the nominal duration of the fastest
path from the start to the goal (43 slices on the airport): twice the fastest time leaves
room for waits and detours (the paths above take 21-30 s).
"""

from __future__ import annotations

import dataclasses
import heapq
import logging
import math
import weakref

import numpy as np

from pm_birl._validation import as_finite_float_array, check_int, check_real, check_weights
from pm_birl.errors import ParameterError, WorldError
from pm_birl.mdp import CompiledMDP
from pm_birl.worlds.graph import ControllerGraph
from pm_birl.worlds.navigation.crowd import exempt_pairs
from pm_birl.worlds.navigation.features import compute_rates
from pm_birl.worlds.navigation.geometry import Circle, Rectangle
from pm_birl.worlds.navigation.graph import NavigationGraph

__all__ = [
    "CrowdPrediction",
    "Replanner",
    "TimedGraph",
    "build_timed_graph",
    "fastest_time",
    "predict_crowd",
    "standing_people",
]

logger = logging.getLogger(__name__)

#: Slices of a time are ``floor((t - t_origin) / slice + _EPS)``.
_EPS = 1e-9
#: A person who moves more than this (m) between two prediction instants re-entered a flow
#: upstream (as in the scene's own interpolation).
_JUMP = 1.0
#: Default re-scoring window (s).
DEFAULT_WINDOW = 6.0
#: Default step (s) of the crowd prediction of a re-scoring.
DEFAULT_STEP = 0.2
#: Reward subtracted from a controller that passes closer than ``keep_clear`` to a standing
#: person (:class:`Replanner`): a lethal cost, far beyond any learned cost, so that the plan
#: goes around standing people whenever it can.
LETHAL_PENALTY = 1.0e3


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
    wait_time: float | None = None,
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
    wait_time : float, optional
        Seconds a wait lasts, rounded to whole slices (at least one); by default the
        median nominal controller duration (see the module notes for why).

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
        not an int >= 2, a ``wait`` that is not a bool, or a ``wait_time`` that is not a
        positive number.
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
    if wait_time is None:
        d = nav.durations
        wait_time = float(np.median(d[np.isfinite(d)])) if np.isfinite(d).any() else width
    wait_time = check_real("wait_time", wait_time, lower=0.0, strict=True)
    wait_slices = max(1, round(wait_time / width))
    return TimedGraph(nav, slice=width, n_slices=K, wait=bool(wait), wait_slices=wait_slices)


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

    def __init__(  # noqa: A002
        self, nav: NavigationGraph, *, slice: float, n_slices: int, wait: bool, wait_slices: int
    ) -> None:
        self.nav = nav
        self.scene = nav.scene
        self.slice = float(slice)
        self.n_slices = int(n_slices)
        self.wait = bool(wait)
        self.wait_slices = int(wait_slices)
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
            steps[:, An] = np.where(mask[:, An], self.wait_slices, 0)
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
        n_wait = max(1, int(round(self.wait_slices * self.slice / self._dt)))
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
                self._extra[:, An, :] = self.wait_slices * self.slice
        # build-time features, slice by slice
        feats = np.zeros((self.n_slices, Sn, A, len(nav.feature_names)))
        for k in range(self.n_slices):
            feats[k] = self._slice_features_exact(k)
        self._features = feats.reshape(self.n_slices * Sn, A, -1)
        self._world = self._compile(self._features)
        self._scorer = _Scorer(self)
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

    def rescored(
        self,
        positions,
        velocities,
        *,
        time: float,
        window: float = DEFAULT_WINDOW,
        headings=None,
        from_state: int | None = None,
        step: float | None = None,
    ) -> np.ndarray:
        """Features with the slices of ``[time, time + window]`` re-scored from an observed crowd.

        See :mod:`pm_birl.worlds.navigation.timed` (re-scoring in a receding window).

        Parameters
        ----------
        positions, velocities : array_like, shape (P, 2)
            The people's observed positions (m) and velocities (m/s) at ``time``.
        time : float
            Absolute time (s) of the observation, ``>= t_origin``.
        window : float, default 6.0
            Seconds re-scored, >= 0 (the slices that hold ``time`` .. ``time + window``).
        headings : array_like, shape (P,), optional
            Observed headings (see :func:`predict_crowd`).
        from_state : int, optional
            Re-score only the controllers reachable within the window from this timed state
            (whose slice must be ``time``'s); all of the window by default.
        step : float, optional
            The prediction's step (s); 0.2 by default.

        Returns
        -------
        ndarray, shape (S, A, K)
            The build-time features with the window's (reachable) pairs replaced; plan on them
            with :meth:`with_features`.

        Raises
        ------
        WorldError
            For crowd arrays of the wrong shape, a time before ``t_origin``, or a
            ``from_state`` that is not a state of ``time``'s slice.
        ParameterError
            For a negative ``window``.
        """
        k0, k1 = _window(self, time, window)
        vertex = None
        if from_state is not None:
            s = self._check_state(from_state)
            if s // self._Sn != k0:
                raise WorldError(
                    f"`from_state` = {from_state!r} is at slice {s // self._Sn}, but `time` = "
                    f"{time!r} is in slice {k0}"
                )
            vertex = s % self._Sn
        h = DEFAULT_STEP if step is None else check_real("step", step, lower=0.0, strict=True)
        pred = _prediction_for(self, positions, velocities, time, k1, headings, h)
        out = self._features.copy().reshape(self.n_slices, self._Sn, self._A, -1)
        for k, v, a, f in _rescore_pairs(self, pred, k0, k1, _reachable(self, k0, k1, vertex)):
            out[k, v, a] = f
        return out.reshape(self.n_states, self._A, -1)

    def q_values(self, w, *, features=None) -> np.ndarray:
        """Optimal ``Q*[s, a]`` of the reward ``features @ w`` by backward induction over slices.

        Exact (every transition goes to a later slice but those of the last, frozen slice,
        which is solved by policy iteration) and much faster than a generic solver on the
        timed world; equal to :func:`pm_birl.planning.optimal_q` (tested).

        Parameters
        ----------
        w : array_like, shape (K,)
            Reward weights.
        features : array_like, shape (S, A, K), optional
            E.g. :meth:`rescored`'s; the build-time features by default.

        Returns
        -------
        ndarray, shape (S, A)
            ``-inf`` for unavailable pairs, 0 in the goal states (the planner's convention).
        """
        w = check_weights("w", w, self.feature_names)
        f = self._features if features is None else np.asarray(features, dtype=np.float64)
        if f.shape != self._features.shape:
            raise WorldError(f"`features` must have shape {self._features.shape}, got {f.shape}")
        R = (f @ w).reshape(self.n_slices, self._Sn, self._A)
        return _values(self, R)[0]

    def __repr__(self) -> str:
        return (
            f"TimedGraph(S={self.n_states} = {self.n_slices} slices x {self._Sn} vertices, "
            f"A={self._A}, slice={self.slice} s, horizon={self.horizon} s, wait={self.wait})"
        )


# --------------------------------------------------------------------------------------
# crowd prediction from an observed state
# --------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class CrowdPrediction:
    """The people predicted forward from an observed state, on a regular time grid.

    Attributes
    ----------
    time : float
        Absolute time (s) of row 0, the observation.
    step : float
        Seconds between rows.
    positions : ndarray, shape (M + 1, P, 2)
    velocities : ndarray, shape (M + 1, P, 2)
    headings : ndarray, shape (M + 1, P)
        Direction of walking, kept while a person stands still.
    speeds : ndarray, shape (M + 1, P)
    """

    time: float
    step: float
    positions: np.ndarray
    velocities: np.ndarray
    headings: np.ndarray
    speeds: np.ndarray

    @property
    def duration(self) -> float:
        """Seconds covered, ``M * step``."""
        return (self.positions.shape[0] - 1) * self.step


def _people_state(scene, positions, velocities, headings):
    P = len(scene.people)
    pos = as_finite_float_array("positions", positions, ndim=2, error=WorldError)
    vel = as_finite_float_array("velocities", velocities, ndim=2, error=WorldError)
    for name, arr in (("positions", pos), ("velocities", vel)):
        if arr.shape != (P, 2):
            raise WorldError(
                f"`{name}` must have shape (P, 2) = ({P}, 2), one row per person of the "
                f"scene, got {arr.shape}"
            )
    if headings is None:
        moving = np.hypot(vel[:, 0], vel[:, 1]) > 1e-6
        head = np.where(moving, np.arctan2(vel[:, 1], vel[:, 0]), scene.people.headings)
    else:
        head = as_finite_float_array("headings", headings, ndim=1, error=WorldError)
        if head.shape != (P,):
            raise WorldError(f"`headings` must have shape (P,) = ({P},), got {head.shape}")
    return pos, vel, head


def predict_crowd(
    scene,
    positions,
    velocities,
    *,
    time: float,
    duration: float,
    step: float = 0.2,
    headings=None,
) -> CrowdPrediction:
    """Predict the people of a scene from an observed state with the scene's crowd model.

    The same social-force model as the scene's own
    (:func:`~pm_birl.worlds.navigation.crowd.crowd_trajectory`: desired velocities of
    :attr:`People.desired_velocities` or the flow's, related people exempt, obstacles,
    lanes and flow recycling), in one loop whose people-people and pillar terms are
    vectorised over all pairs at once (tested against ``crowd_trajectory`` to 1e-9 m).
    A static scene (no crowd model) predicts that everyone stays where observed.

    Parameters
    ----------
    scene : Scene
    positions, velocities : array_like, shape (P, 2)
        The people's observed positions (m) and velocities (m/s), in the scene's order.
    time : float
        Absolute time (s) of the observation.
    duration : float
        Seconds to predict, >= 0.
    step : float, default 0.2
        Integration step and spacing of the result (s), > 0. Measured against the
        scene's own 0.05 s on airports of 30 people and the corridor: 0.2 s is within
        3 cm (median) and 10 cm (largest) of it over 16 s, at a quarter of the cost.
    headings : array_like, shape (P,), optional
        Observed headings; by default the direction of each velocity, or the scene's
        initial heading of a person who stands still.

    Returns
    -------
    CrowdPrediction
        ``ceil(duration / step) + 1`` rows.

    Raises
    ------
    WorldError
        For arrays of the wrong shape or non-finite values, a negative duration or a
        non-positive step.
    """
    t = check_real("time", time, error=WorldError)
    dur = check_real("duration", duration, lower=0.0, error=WorldError)
    h = check_real("step", step, lower=0.0, strict=True, error=WorldError)
    pos, vel, head = _people_state(scene, positions, velocities, headings)
    n = max(0, math.ceil(dur / h - 1e-9))
    P = pos.shape[0]
    out_p = np.empty((n + 1, P, 2))
    out_v = np.empty((n + 1, P, 2))
    out_h = np.empty((n + 1, P))
    out_p[0], out_v[0], out_h[0] = pos, vel, head
    model = getattr(scene, "crowd", None)
    if model is None or P == 0:
        out_p[1:], out_v[1:], out_h[1:] = pos, vel, head
    else:
        _integrate(scene, model, pos, vel, head, h, out_p, out_v, out_h)
    speeds = np.hypot(out_v[..., 0], out_v[..., 1])
    return CrowdPrediction(t, h, out_p, out_v, out_h, speeds)


def _integrate(scene, model, pos, vel, head, h, out_p, out_v, out_h) -> None:
    """Semi-implicit Euler steps of the social-force model, written into ``out_*[1:]``."""
    P = pos.shape[0]
    desired = np.array(scene.people.desired_velocities, dtype=np.float64)
    flows = [fl for fl in scene.flows if fl.members.size]
    for fl in flows:
        desired[fl.members] = fl.speed * fl.direction
    valid = ~exempt_pairs(P, scene.relations)
    circles = [ob for ob in scene.obstacles if isinstance(ob, Circle)]
    rects = [ob for ob in scene.obstacles if isinstance(ob, Rectangle)]
    others = [ob for ob in scene.obstacles if not isinstance(ob, Circle | Rectangle)]
    rb = np.array([r.bounds for r in rects]).reshape(-1, 4)
    r_c = np.column_stack([(rb[:, 0] + rb[:, 2]) / 2, (rb[:, 1] + rb[:, 3]) / 2])
    r_h = np.column_stack([(rb[:, 2] - rb[:, 0]) / 2, (rb[:, 3] - rb[:, 1]) / 2])
    cc = np.array([c.center for c in circles]).reshape(-1, 2)
    cr = np.array([c.radius for c in circles])
    extents = []
    for fl in flows:
        r = fl.region.bounds
        corners = np.array([[r[0], r[1]], [r[0], r[3]], [r[2], r[1]], [r[2], r[3]]])
        proj = corners @ fl.direction
        extents.append((float(proj.min()), float(proj.max()), np.array(r)))
    tau, A, B, lam = model.tau, model.strength, model.range_, model.anisotropy
    two_r, r_p = 2.0 * model.person_radius, model.person_radius
    Ao, Bo = model.obstacle_strength, model.obstacle_range
    pos, vel = pos.copy(), vel.copy()
    prev = head.copy()
    for m in range(1, out_p.shape[0]):
        want = desired
        if flows:
            want = desired.copy()
            for fl, (_, _, r) in zip(flows, extents, strict=True):
                x = pos[fl.members]
                want[fl.members] += model.lane_gain * (np.clip(x, r[:2], r[2:]) - x)
        ax = (want[:, 0] - vel[:, 0]) / tau
        ay = (want[:, 1] - vel[:, 1]) / tau
        x, y = pos[:, 0], pos[:, 1]
        if P > 1:
            dx = x[:, None] - x[None, :]
            dy = y[:, None] - y[None, :]
            dist = np.sqrt(dx * dx + dy * dy)
            ok = valid & (dist >= 1e-12)
            inv = np.divide(1.0, dist, out=np.zeros_like(dist), where=ok)
            sp_ = np.sqrt(vel[:, 0] ** 2 + vel[:, 1] ** 2)
            inv_s = np.where(sp_ > 1e-9, 1.0 / np.where(sp_ > 1e-9, sp_, 1.0), 1.0)
            ex, ey = vel[:, 0] * inv_s, vel[:, 1] * inv_s
            cos_phi = -(ex[:, None] * dx + ey[:, None] * dy) * inv
            coef = A * np.exp((two_r - dist) / B) * (lam + (1.0 - lam) * 0.5 * (1.0 + cos_phi))
            coef *= inv
            ax = ax + np.sum(coef * dx, axis=1)
            ay = ay + np.sum(coef * dy, axis=1)
        if cr.size:
            ox = x[:, None] - cc[:, 0]
            oy = y[:, None] - cc[:, 1]
            rr = np.sqrt(ox * ox + oy * oy)
            far = rr > 1e-12
            safe = np.where(far, rr, 1.0)
            nx = np.where(far, ox / safe, 1.0)
            ny = np.where(far, oy / safe, 0.0)
            mag = Ao * np.exp((r_p - (rr - cr)) / Bo)
            ax = ax + np.sum(mag * nx, axis=1)
            ay = ay + np.sum(mag * ny, axis=1)
        if rb.shape[0]:
            # Rectangle.distance_and_normal of every wall at once, shapes (P, R)
            rx = x[:, None] - r_c[:, 0]
            ry = y[:, None] - r_c[:, 1]
            qx = np.abs(rx) - r_h[:, 0]
            qy = np.abs(ry) - r_h[:, 1]
            ox, oy = np.maximum(qx, 0.0), np.maximum(qy, 0.0)
            out_len = np.sqrt(ox * ox + oy * oy)
            d = out_len + np.minimum(np.maximum(qx, qy), 0.0)
            sx, sy = np.where(rx >= 0, 1.0, -1.0), np.where(ry >= 0, 1.0, -1.0)
            outside = out_len > 1e-12
            inv_o = np.where(outside, 1.0 / np.where(outside, out_len, 1.0), 0.0)
            x_axis = qx >= qy  # argmax picks the first (x) on a tie
            nx = np.where(outside, sx * ox * inv_o, np.where(x_axis, sx, 0.0))
            ny = np.where(outside, sy * oy * inv_o, np.where(x_axis, 0.0, sy))
            mag = Ao * np.exp((r_p - d) / Bo)
            ax = ax + np.sum(mag * nx, axis=1)
            ay = ay + np.sum(mag * ny, axis=1)
        for ob in others:
            d, n = ob.distance_and_normal(pos)
            mag = Ao * np.exp((r_p - d) / Bo)
            ax = ax + mag * n[:, 0]
            ay = ay + mag * n[:, 1]
        vx = vel[:, 0] + h * ax
        vy = vel[:, 1] + h * ay
        cap = np.maximum(
            model.max_speed_factor * np.sqrt(want[:, 0] ** 2 + want[:, 1] ** 2),
            model.min_speed_cap,
        )
        sp_ = np.sqrt(vx * vx + vy * vy)
        scale = np.where(sp_ > cap, cap / np.where(sp_ > 0, sp_, 1.0), 1.0)
        vel = np.column_stack([vx * scale, vy * scale])
        pos = pos + h * vel
        for fl, (lo, hi, _) in zip(flows, extents, strict=True):
            past = pos[fl.members] @ fl.direction > hi
            if past.any():
                pos[fl.members[past]] -= (hi - lo) * fl.direction
        moving = sp_ * scale > 1e-6
        prev = np.where(moving, np.arctan2(vel[:, 1], vel[:, 0]), prev)
        out_p[m], out_v[m], out_h[m] = pos, vel, prev


# --------------------------------------------------------------------------------------
# re-scoring and replanning
# --------------------------------------------------------------------------------------
def _window(timed: TimedGraph, time: float, window) -> tuple[int, int]:
    """First and last slice of the window ``[time, time + window]``."""
    w = check_real("window", window, lower=0.0, error=ParameterError)
    k0 = timed.slice_of(time)
    k1 = timed.slice_of(time + w)
    return k0, k1


def _reachable(timed: TimedGraph, k0: int, k1: int, vertex: int | None) -> np.ndarray:
    """``reach[i, v]``: vertex ``v`` at slice ``k0 + i`` can be reached from ``(vertex,
    k0)`` within slices ``k0 .. k1`` (every vertex of every slice if ``vertex`` is None)."""
    n = k1 - k0 + 1
    Sn = timed.n_vertices
    if vertex is None:
        return np.ones((n, Sn), dtype=bool)
    reach = np.zeros((n, Sn), dtype=bool)
    reach[0, vertex] = True
    K = timed.n_slices
    for i in range(n):
        k = k0 + i
        vs = np.flatnonzero(reach[i])
        if vs.size == 0:
            continue
        v, a = np.nonzero(timed._mask[k][vs])
        v = vs[v]
        kk = np.minimum(K - 1, k + timed.steps[v, a])
        inside = kk <= k1
        if k == K - 1:
            inside &= kk == k  # the last slice loops on itself
        v, a, kk = v[inside], a[inside], kk[inside]
        u = timed._succ_u[v, a]  # (n, M)
        live = timed._succ_p[v, a] > 0
        rows = np.broadcast_to((kk - k0)[:, None], u.shape)[live]
        reach[rows, u[live]] = True
        reach[kk - k0, v] = True  # a failed controller stays at its vertex
    return reach


def _people_rows(pred: CrowdPrediction, t0: float, dt: float, n_rows: int, frozen: bool):
    """People at ``t0 + j * dt`` for ``j < n_rows`` (one row if ``frozen``), from ``pred``."""
    x = (t0 - pred.time) / pred.step
    if frozen:
        i = min(int(round(x)), pred.positions.shape[0] - 1)
        return pred.positions[i : i + 1], pred.headings[i : i + 1], pred.speeds[i : i + 1]
    ratio = dt / pred.step
    idx = x + ratio * np.arange(n_rows)
    last = pred.positions.shape[0] - 1
    if idx[-1] > last + 1e-6:
        raise WorldError(
            f"the crowd prediction covers {pred.duration:.3g} s from t = {pred.time}, but "
            f"{t0 + (n_rows - 1) * dt - pred.time:.3g} s are needed; predict further"
        )
    near = np.rint(idx)
    if np.all(np.abs(idx - near) < 1e-6):  # on the grid: no interpolation
        i = np.clip(near.astype(np.int64), 0, last)
        return pred.positions[i], pred.headings[i], pred.speeds[i]
    lo = np.clip(np.floor(idx).astype(np.int64), 0, last - 1)
    frac = (idx - lo)[:, None, None]
    a, b = pred.positions[lo], pred.positions[lo + 1]
    jump = np.sum((b - a) ** 2, axis=-1, keepdims=True) > _JUMP**2
    pos = np.where(jump, np.where(frac < 0.5, a, b), (1 - frac) * a + frac * b)
    f2 = frac[..., 0]
    speed = (1 - f2) * pred.speeds[lo] + f2 * pred.speeds[lo + 1]
    return pos, pred.headings[np.where(f2 < 0.5, lo, lo + 1)[:, 0]], speed


class _Scorer:
    """Feature rates of padded trajectories against predicted people (one slice at a time)."""

    #: trajectories are scored in groups padded to these fractions of the longest one
    BUCKETS = (0.25, 0.5, 0.75, 1.0)

    def __init__(self, timed: TimedGraph) -> None:
        scene = timed.scene
        self.timed = timed
        self.names = tuple(scene.feature_names)
        self.goal = np.asarray(scene.goal, dtype=np.float64)
        self.relations = np.asarray(scene.relations, dtype=np.int64)
        self.regions = np.array([fl.region.bounds for fl in scene.flows]).reshape(-1, 4)
        self.dirs = np.array([fl.direction for fl in scene.flows]).reshape(-1, 2)
        self.params = scene.feature_params
        T_max = timed._pad.shape[2]
        self.edges = sorted({max(1, math.ceil(f * T_max)) for f in self.BUCKETS})

    def score(self, v, a, people, dt: float) -> np.ndarray:
        """Features (n, F) of pairs ``(v, a)`` whose pose ``j`` meets people row ``j``."""
        timed = self.timed
        L = timed._lengths[v, a]
        out = np.zeros((v.size, len(self.names)))
        pos, head, speed = people
        lo = 0
        for T in self.edges:
            sel = np.flatnonzero((L > lo) & (L <= T))
            lo = T
            if sel.size == 0:
                continue
            Tb = int(L[sel].max())
            rows = slice(0, Tb) if pos.shape[0] > 1 else slice(0, 1)
            rates = compute_rates(
                timed._pad[v[sel], a[sel], :Tb],
                names=self.names,
                goal=self.goal,
                positions=pos[rows],
                headings=head[rows],
                speeds=speed[rows],
                relations=self.relations,
                flow_regions=self.regions,
                flow_directions=self.dirs,
                params=self.params,
            )
            Ls = L[sel]
            j = np.arange(Tb)[None, :]
            wts = np.where(j < Ls[:, None], dt, 0.0)
            wts[:, 0] *= 0.5
            wts[np.arange(sel.size), Ls - 1] *= np.where(Ls > 1, 0.5, 0.0)
            out[sel] = np.einsum("btf,bt->bf", rates, wts)
        return out


def _too_close(timed: TimedGraph, v, a, people, keep_clear: float) -> np.ndarray:
    """Whether each pair's nominal poses after the first come within ``keep_clear`` (m,
    centre to centre) of a person of ``people`` rows (one row: people who stand)."""
    L = timed._lengths[v, a]
    pos = people[0]  # (T or 1, P, 2)
    T = int(L.max())
    if pos.shape[1] == 0 or T < 2:
        return np.zeros(v.size, dtype=bool)
    xy = timed._pad[v, a, 1:T, :2]  # (n, T - 1, 2)
    rows = pos[1:T] if pos.shape[0] > 1 else pos
    d2 = np.min(np.sum((xy[:, :, None, :] - rows[None]) ** 2, axis=-1), axis=-1)
    live = np.arange(1, T)[None, :] < L[:, None]
    return np.any(live & (d2 < keep_clear**2), axis=1)


#: Lethal masks (S_nav, A) of the standing people, per timed graph and keep_clear.
_LETHAL: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def standing_people(scene) -> np.ndarray:
    """Indices of the people who stand: no desired velocity and not in a flow."""
    people = scene.people
    if len(people) == 0:
        return np.zeros(0, dtype=np.int64)
    want = np.asarray(people.desired_velocities, dtype=np.float64)
    still = np.hypot(want[:, 0], want[:, 1]) < 1e-9
    for fl in scene.flows:
        still[fl.members] = False
    return np.flatnonzero(still)


def _lethal(timed: TimedGraph, keep_clear: float) -> np.ndarray:
    """``(S_nav, A)`` bool: available controllers (and waits) whose nominal poses after
    the first come within ``keep_clear`` of a standing person (at the scene's positions)."""
    cache = _LETHAL.setdefault(timed, {})
    key = float(keep_clear)
    if key in cache:
        return cache[key]
    idx = standing_people(timed.scene)
    out = np.zeros((timed.n_vertices, timed.n_actions), dtype=bool)
    if idx.size:
        v, a = np.nonzero(timed._mask_nav)
        rows = (timed.scene.people.positions[idx][None],)
        out[v, a] = _too_close(timed, v, a, rows, keep_clear)
    cache[key] = out
    return out


def _rescore_pairs(timed: TimedGraph, pred: CrowdPrediction, k0: int, k1: int, reach):
    """Yield ``(k, v, a, features)`` for the reachable available pairs of slices k0..k1."""
    scorer = timed._scorer
    dt = timed._dt
    K = timed.n_slices
    F = timed._F
    for i in range(k1 - k0 + 1):
        k = k0 + i
        v, a = np.nonzero(reach[i][:, None] & timed._mask[k])
        if v.size == 0:
            continue
        t0 = pred.time if i == 0 else max(pred.time, timed.time_of_slice(k))
        frozen = k == K - 1 and timed.scene.moving
        T = int(timed._lengths[v, a].max())
        people = _people_rows(pred, t0, dt, T, frozen)
        f = np.empty((v.size, F + timed._n_extra))
        f[:, :F] = scorer.score(v, a, people, dt)
        f[:, F:] = timed._extra[v, a]
        yield k, v, a, f


def _prediction_for(timed: TimedGraph, positions, velocities, time, k1, headings, step):
    """The prediction the window up to slice ``k1`` needs, from the observed state."""
    T_max = timed._pad.shape[2]
    end = max(time, timed.time_of_slice(k1)) + (T_max - 1) * timed._dt
    return predict_crowd(
        timed.scene,
        positions,
        velocities,
        time=time,
        duration=end - time + step,
        step=step,
        headings=headings,
    )


def _q_slice(timed: TimedGraph, R_k: np.ndarray, V: np.ndarray, k: int) -> np.ndarray:
    """``Q`` of slice ``k < K - 1`` from its rewards ``R_k`` (S_nav, A) and the values ``V``
    (K, S_nav) of the later slices."""
    kk = np.minimum(timed.n_slices - 1, k + timed.steps)  # (Sn, A)
    nxt = V[kk[..., None], timed._succ_u]  # (Sn, A, M)
    Q = R_k + timed.discount * np.sum(timed._succ_p * nxt, axis=-1)
    return np.where(timed._mask[k], Q, -np.inf)


def _evaluate(timed: TimedGraph, pi: np.ndarray, r: np.ndarray, live: np.ndarray) -> np.ndarray:
    """Value of a deterministic policy of the last slice (a static MDP on the vertices).

    A controller reaches its target or stays (the navigation graph's outcomes), so where
    the policy's targets form chains into the goal the values follow exactly vertex by
    vertex from the goal, ``V(v) = (r + g sum_{u != v} p_u V(u)) / (1 - g p_v)``; only a
    policy whose targets loop needs the (sparse) solve of ``(I - g P_pi) V = r``.
    """
    Sn = timed.n_vertices
    g = timed.discount
    rows = np.arange(Sn)
    u = timed._succ_u[rows, pi]  # (Sn, M)
    p = np.where(live[:, None], timed._succ_p[rows, pi], 0.0)
    self_p = np.sum(np.where(u == rows[:, None], p, 0.0), axis=1)
    other = (u != rows[:, None]) & (p > 0)
    V = np.zeros(Sn)
    done = ~live
    pending = int(live.sum())
    while pending:
        ready = ~done & np.all(~other | done[u], axis=1)
        if not ready.any():
            break
        idx = np.flatnonzero(ready)
        oth = np.sum(np.where(other[idx], p[idx] * V[u[idx]], 0.0), axis=1)
        V[idx] = (r[idx] + g * oth) / (1.0 - g * self_p[idx])
        done[idx] = True
        pending -= idx.size
    if pending:  # the policy loops: a sparse direct solve (SuperLU, no BLAS threads)
        import scipy.sparse as sp
        import scipy.sparse.linalg as spla

        keep = p > 0
        r_idx = np.broadcast_to(rows[:, None], u.shape)[keep]
        M = sp.csc_array(
            (np.concatenate([np.ones(Sn), -g * p[keep]]),
             (np.concatenate([rows, r_idx]), np.concatenate([rows, u[keep]]))),
            shape=(Sn, Sn),
        )  # fmt: skip
        V = np.asarray(spla.spsolve(M, np.where(live, r, 0.0)), dtype=np.float64)
    return V


def _solve_last(timed: TimedGraph, R_last: np.ndarray, V0: np.ndarray | None) -> np.ndarray:
    """Values of the frozen last slice (a static MDP on the vertices): policy iteration,
    warm-started from the greedy policy of ``V0``."""
    Sn = timed.n_vertices
    mask = timed._mask[-1]
    live = mask.any(axis=1)
    g = timed.discount
    u, p = timed._succ_u, timed._succ_p
    V = np.zeros(Sn) if V0 is None else V0.copy()
    rows = np.arange(Sn)
    pi = None
    for _ in range(500):
        Q = np.where(mask, R_last + g * np.sum(p * V[u], axis=-1), -np.inf)
        new = np.argmax(Q, axis=1)
        if pi is not None:  # keep the old action where it ties (no cycling on round-off)
            keep = Q[rows, pi] >= Q[rows, new] - 1e-12 * (1 + np.abs(Q[rows, new]))
            new = np.where(keep, pi, new)
            if np.array_equal(new, pi):
                break
        pi = new
        V = _evaluate(timed, pi, np.where(live, R_last[rows, pi], 0.0), live)
    return np.where(live, V, 0.0)


def _values(timed: TimedGraph, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(Q, V)`` of all slices by backward induction, rewards ``R`` (K, S_nav, A)."""
    K, Sn, A = timed.n_slices, timed.n_vertices, timed.n_actions
    V = np.zeros((K, Sn))
    Q = np.zeros((K, Sn, A))
    V[-1] = _solve_last(timed, R[-1], None)
    Q[-1] = np.where(
        timed._mask[-1],
        R[-1] + timed.discount * np.sum(timed._succ_p * V[-1][timed._succ_u], axis=-1),
        -np.inf,
    )
    for k in range(K - 2, -1, -1):
        Q[k] = _q_slice(timed, R[k], V, k)
        V[k] = np.where(timed._mask[k].any(axis=1), Q[k].max(axis=1), 0.0)
    goal = timed.nav.goal_vertex
    Q[:, goal] = 0.0
    V[:, goal] = 0.0
    return Q.reshape(K * Sn, A), V


class Replanner:
    """Replan from an observed crowd at each decision of a closed-loop run, fast.

    For one reward ``w`` it solves the timed graph once on its build-time features
    (the values of the slices after any window); :meth:`q` then re-scores the window's
    controllers reachable from the robot's state against a prediction from the observed
    crowd and solves the window by backward induction.

    Parameters
    ----------
    timed : TimedGraph
    w : array_like, shape (K,)
        Reward weights.
    window : float, default 6.0
        Seconds re-scored ahead of the decision.
    step : float, optional
        The crowd prediction's step (s); 0.2 by default.
    keep_clear : float, optional
        A lethal layer for the people who stand (:func:`standing_people`: no desired
        velocity, not in a flow), in metres centre to centre: a controller (or wait) whose
        nominal poses after its first come closer than this to a standing person (at the
        scene's positions) costs :data:`LETHAL_PENALTY` more, in every slice, so that the
        plan goes around them as around obstacles (the closed loop's safety layer; the
        mask is cached per graph and distance). People who walk are left to the closed
        loop's decision mask and protective stop. None (default): no such cost.

    Attributes
    ----------
    timings : dict
        Seconds spent in the last :meth:`q`: ``"predict"``, ``"score"``, ``"solve"`` and
        ``"total"``; ``"n_pairs"``, the controllers re-scored.
    prediction : CrowdPrediction or None
        The crowd predicted by the last :meth:`q` (from its observation, covering every
        controller of the window), for a caller that checks the decision's controllers
        against it (the closed loop's safety layer) without predicting twice; None before
        the first call and after a call at the goal.
    """

    def __init__(
        self,
        timed: TimedGraph,
        w,
        *,
        window: float = DEFAULT_WINDOW,
        step=None,
        keep_clear: float | None = None,
    ):
        if not isinstance(timed, TimedGraph):
            raise ParameterError(f"`timed` must be a TimedGraph, got {type(timed).__name__}")
        self.timed = timed
        self.w = check_weights("w", w, timed.feature_names)
        self.window = check_real("window", window, lower=0.0)
        self.step = (
            DEFAULT_STEP if step is None else check_real("step", step, lower=0.0, strict=True)
        )
        self.keep_clear = (
            None if keep_clear is None else check_real("keep_clear", keep_clear, lower=0.0)
        )
        K, Sn, A = timed.n_slices, timed.n_vertices, timed.n_actions
        self._R = (timed._features @ self.w).reshape(K, Sn, A)
        self._lethal = None
        if self.keep_clear is not None:
            self._lethal = _lethal(timed, self.keep_clear)
            self._R = self._R - LETHAL_PENALTY * self._lethal[None]
        self._Q, self._V = _values(timed, self._R)
        self.timings: dict[str, float] = {}
        self.prediction: CrowdPrediction | None = None

    @property
    def base_q(self) -> np.ndarray:
        """``Q*`` on the build-time features, shape ``(S, A)`` (a copy)."""
        return self._Q.copy()

    def q(
        self,
        vertex: int,
        time: float,
        positions,
        velocities,
        *,
        headings=None,
        at_slice: int | None = None,
    ) -> np.ndarray:
        """``Q*`` of the robot's timed state ``(vertex, time)`` after re-scoring the window.

        Parameters
        ----------
        vertex : int
            The robot's vertex.
        time : float
            Absolute time (s) of the decision and of the observation.
        positions, velocities : array_like, shape (P, 2)
            The people now.
        headings : array_like, shape (P,), optional
        at_slice : int, optional
            Decide at the timed state of ``vertex`` in this slice instead of ``time``'s (a
            robot that keeps the graph's clock); the window then runs from this slice to
            the slice of ``time + window``, its first slice scored from ``time``.

        Returns
        -------
        ndarray, shape (A,)
            ``-inf`` for unavailable actions (all 0 at the goal).
        """
        import time as _time

        tic = _time.perf_counter()
        timed = self.timed
        s = timed.state(vertex, time)
        k0, k1 = _window(timed, time, self.window)
        if at_slice is not None:
            k0 = check_int("at_slice", at_slice, lower=0, error=WorldError)
            if k0 >= timed.n_slices:
                raise WorldError(
                    f"`at_slice` must be 0 <= at_slice < {timed.n_slices}, got {at_slice!r}"
                )
            k1 = max(k0, k1)
        v0 = s % timed.n_vertices
        if v0 == timed.nav.goal_vertex:
            self.prediction = None
            self.timings = dict.fromkeys(("predict", "score", "solve"), 0.0)
            self.timings.update(total=_time.perf_counter() - tic, n_pairs=0.0)
            return np.zeros(timed.n_actions)
        pred = _prediction_for(timed, positions, velocities, time, k1, headings, self.step)
        self.prediction = pred
        t1 = _time.perf_counter()
        reach = _reachable(timed, k0, k1, v0)
        R = self._R[k0 : k1 + 1].copy()
        n_pairs = 0
        for k, v, a, f in _rescore_pairs(timed, pred, k0, k1, reach):
            R[k - k0, v, a] = f @ self.w
            if self._lethal is not None:
                R[k - k0, v, a] -= LETHAL_PENALTY * self._lethal[v, a]
            n_pairs += v.size
        t2 = _time.perf_counter()
        K = timed.n_slices
        V = self._V.copy()
        if k1 == K - 1:
            V[-1] = _solve_last(timed, R[-1], self._V[-1])
            V[-1, timed.nav.goal_vertex] = 0.0
        top = min(k1, K - 2)
        Qk = None
        for k in range(top, k0 - 1, -1):
            Qk = _q_slice(timed, R[k - k0], V, k)
            V[k] = np.where(timed._mask[k].any(axis=1), Qk.max(axis=1), 0.0)
            V[k, timed.nav.goal_vertex] = 0.0
        if k0 == K - 1:
            Qk = np.where(
                timed._mask[-1],
                R[-1] + timed.discount * np.sum(timed._succ_p * V[-1][timed._succ_u], axis=-1),
                -np.inf,
            )
        t3 = _time.perf_counter()
        self.timings = {
            "predict": t1 - tic,
            "score": t2 - t1,
            "solve": t3 - t2,
            "total": t3 - tic,
            "n_pairs": float(n_pairs),
        }
        return Qk[v0].copy()
