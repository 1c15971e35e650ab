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
from collections.abc import Sequence

import networkx as nx
import numpy as np

from pm_birl._progress import progress_bar, resolve
from pm_birl._validation import (
    as_finite_float_array,
    check_discount,
    check_int,
    check_probability,
    check_real,
    is_real,
)
from pm_birl.errors import DemonstrationError, ParameterError, WorldError
from pm_birl.worlds.graph import ControllerGraph
from pm_birl.worlds.navigation.controllers import POSQController
from pm_birl.worlds.navigation.graph import NavigationGraph
from pm_birl.worlds.navigation.sampler import GraphSampler

__all__ = ["NavigationGraph", "build_navigation_graph", "HEADING_MODES"]

logger = logging.getLogger(__name__)

#: How the headings of sampled vertices are chosen.
HEADING_MODES = ("goal", "sample")


# ---------------------------------------------------------------------------------------
# parameter checks
# ---------------------------------------------------------------------------------------
def _duration_range(value, controller: POSQController) -> tuple[float, float]:
    try:
        lo, hi = value
    except (TypeError, ValueError):
        raise ParameterError(
            f"`duration_range` must be a pair (min, max) of seconds, got {value!r}"
        ) from None
    if not (is_real(lo) and is_real(hi) and 0 <= lo < hi):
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
    progressbar: bool | None = None,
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
    progressbar : bool or None, default None
        A progress bar of the vertices sampled out of ``max_vertices``, with the round and
        the controllers kept so far (:mod:`pm_birl._progress`): None shows it in a terminal
        or a notebook only, True wherever the output goes, False never. Refinement can
        stop short of ``max_vertices`` (``max_rounds``, ``max_edges``).

    Returns
    -------
    NavigationGraph

    Raises
    ------
    ParameterError
        For any parameter out of range (named with its value and expected form), or a
        ``progressbar`` that is not True, False or None.
    DemonstrationError
        For a demonstration that is not a finite ``(T, 3)`` array, or a demonstration pose
        that is not free in the scene.
    WorldError
        "goal unreachable" if no chain of controllers leads from the start to the goal, or
        a ``discount`` outside ``[0, 1)`` (a world's discount is a WorldError everywhere).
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
        "connection_radius": check_real(
            "connection_radius", connection_radius, lower=0, strict=True
        ),
        "min_separation": check_real("min_separation", min_separation, lower=0, strict=True),
        "exploration_threshold": check_real(
            "exploration_threshold", exploration_threshold, lower=0, strict=True
        ),
        "best_policy_probability": check_probability(
            "best_policy_probability", best_policy_probability
        ),
        "max_out_degree": check_int("max_out_degree", max_out_degree, lower=1),
        "duration_range": _duration_range(duration_range, controller),
        "min_success": check_probability("min_success", min_success, open_low=True),
        "heading": heading,
        "weights": weights,
        "time_feature": time_feature,
        "discount": check_discount(discount, error=WorldError),
    }
    max_vertices = check_int("max_vertices", max_vertices, lower=3)
    vertices_per_round = check_int("vertices_per_round", vertices_per_round, lower=1)
    samples_per_round = check_int("samples_per_round", samples_per_round, lower=1)
    max_rounds = check_int("max_rounds", max_rounds, lower=0)
    max_edges = check_int("max_edges", max_edges, lower=1)
    demo_spacing = check_real("demo_spacing", demo_spacing, lower=0, strict=True)
    if n_initial is None:
        n_initial = 0 if demonstrations is not None else 30
    n_initial = check_int("n_initial", n_initial, lower=0)
    shown = resolve(progressbar)
    with progress_bar("navigation graph", total=max_vertices, progressbar=shown) as bar:
        b, state, rounds = _grow(
            scene, controller, demonstrations, params, gen, bar,
            max_vertices=max_vertices, vertices_per_round=vertices_per_round,
            samples_per_round=samples_per_round, max_rounds=max_rounds,
            max_edges=max_edges, demo_spacing=demo_spacing, n_initial=n_initial,
        )  # fmt: skip
        bar.update(info=f"{rounds} rounds, {len(b.edges)} controllers")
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


def _grow(
    scene, controller, demonstrations, params, gen, bar, *, max_vertices, vertices_per_round,
    samples_per_round, max_rounds, max_edges, demo_spacing, n_initial,
) -> tuple[GraphSampler, tuple | None, int]:  # fmt: skip
    """Steps 1 and 2 of the module notes: the grown sampler, its last solve, the rounds."""
    b = GraphSampler(scene, controller, params=params, rng=gen)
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
    bar.update(completed=len(b.poses), info="connecting the initial vertices")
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
        bar.update(completed=len(b.poses), info=f"round {rounds}, {len(b.edges)} controllers")
    return b, state, rounds


def _result(
    b: GraphSampler, kept: list[int], *, scene, controller, time_feature
) -> NavigationGraph:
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
