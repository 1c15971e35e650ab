"""Navigation behaviours: generating weights, scenes, expert demonstrations and metrics.

A *behaviour* is a reward on a scene's features. The generating weights are the paper's
learned costs (:data:`~pm_birl.worlds.navigation.presets.REFERENCE_COSTS`, Okal & Arras
2016), negated (``R = w . phi``), plus a **time cost** on the ``time`` feature (the
duration of a controller, s): ``w_time = -time_cost`` with ``time_cost = 0.1`` per second by
default. The paper's weights leave time free; without a time cost the polite weights
(``goal_deviation`` 0.002) make a long detour almost free, and the weights would not say
how much a second is worth against a disturbance. With it every behaviour reaches the goal
(see ``docs/behaviours.md``).

Behaviours (:data:`BEHAVIOURS`):

``polite``, ``sociable``, ``rude``
    On scenes with the social features ``relation``, ``social``, ``goal_deviation``
    (:func:`~pm_birl.worlds.navigation.presets.lobby`, ``airport``).
``merge``, ``no_merge``
    On scenes with the flow features ``density``, ``flow_heading``, ``goal_distance``
    (:func:`~pm_birl.worlds.navigation.presets.corridor`, ``airport``).
``slipstream``, ``direct``
    Ours, not the paper's (:data:`STREET_COSTS`): on scenes with the features ``social``,
    ``slipstream``, ``goal_deviation`` (:func:`~pm_birl.worlds.navigation.presets.street`).
    ``slipstream`` follows in the wake of people walking toward the goal (a cost of 2 per
    second outside every wake, 0.5 on social disturbance, 0.05 on goal deviation);
    ``direct`` heads straight for the goal (0.5 on goal deviation only, like ``rude``).

Scenes (:func:`behaviour_scene`) are the presets, **static** (the people are a snapshot,
so that a controller graph, its features and the metrics below all see the same people).
The lobby gets one more related pair standing *across* the straight line from the start to
the goal (``crossing_pair=True``, at ``(5, 4.4)`` and ``(5, 5.6)``, facing each other), so
that going straight means cutting through a conversation: rude does, sociable goes around
the pair but close to people, polite keeps out of personal spaces.

Experts (:func:`expert_demonstrations`) are Boltzmann policies ``pi(a | s) ∝
exp(rationality Q*(s, a))`` (or the optimal policy) rolled out on the controller graph
from its start vertex, whose controllers fail with the graph's probabilities.

Behaviour metrics (:data:`METRIC_NAMES`, :func:`path_metrics`) of a path ``(T, 3)`` with
time step ``dt``:

``min_distance``
    Smallest distance (m) from the robot to any person.
``intrusion_time``
    Time (s) inside someone's personal space: where the social disturbance is at least
    ``exp(-1/2)``, i.e. inside the 1-sigma contour that
    :func:`~pm_birl.worlds.navigation.plotting.personal_space_outline` draws.
``group_time``
    Time (s) cutting between a related pair: where the relation disturbance is at least
    ``exp(-1/2)``.
``path_length``
    Metres driven.
``time_to_goal``
    Seconds from the first pose to the last.
``flow_alignment``
    Mean of ``cos(theta - phi_f)`` over the poses inside a flow region (``phi_f`` that
    flow's direction): 1 walking with the flow, -1 against it; NaN if the path never
    enters a flow.
``wake_time``
    Time (s) in someone's wake: where ``1 - slipstream`` (the best wake, see
    :func:`~pm_birl.worlds.navigation.features.slipstream_deficit`) is at least
    ``exp(-1/2)``. NaN on a scene that does not report the ``slipstream`` feature, so
    that it takes no part in the distances of the other scenes' behaviours.

Distance between behaviours (:func:`metric_distances`): each metric is divided by its
spread (max - min) over the experts compared, metrics that are NaN for some expert or do
not vary are left out, and the distance is the root mean square of the scaled
differences. A NaN metric of the policy being compared where the experts have one gives
an infinite distance.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence

import numpy as np

from pm_birl.data.demonstrations import Demonstrations
from pm_birl.errors import ParameterError, WorldError
from pm_birl.planning import as_mdp, boltzmann_policy, optimal_q
from pm_birl.worlds.navigation.features import (
    relation_disturbance,
    slipstream_deficit,
    social_disturbance,
)
from pm_birl.worlds.navigation.presets import (
    REFERENCE_COSTS,
    airport,
    corridor,
    lobby,
    street,
    weights_from_costs,
)
from pm_birl.worlds.navigation.scene import People, Scene

__all__ = [
    "BEHAVIOURS",
    "BEHAVIOUR_COSTS",
    "STREET_COSTS",
    "SCENES",
    "METRIC_NAMES",
    "DEFAULT_TIME_COST",
    "behaviour_weights",
    "behaviours_for",
    "behaviour_scene",
    "expert_policy",
    "expert_demonstrations",
    "demonstration_paths",
    "path_metrics",
    "policy_metrics",
    "metrics_table",
    "metric_distances",
]

#: Our street behaviours' costs by feature (positive = cost; not from the paper).
STREET_COSTS: dict[str, dict[str, float]] = {
    "slipstream": {"social": 0.5, "slipstream": 2.0, "goal_deviation": 0.05},
    "direct": {"social": 0.0, "slipstream": 0.0, "goal_deviation": 0.5},
}
#: The costs of every behaviour: the paper's ``REFERENCE_COSTS`` and ``STREET_COSTS``.
BEHAVIOUR_COSTS: dict[str, dict[str, float]] = {**REFERENCE_COSTS, **STREET_COSTS}
#: Behaviours with generating weights: the keys of ``BEHAVIOUR_COSTS``.
BEHAVIOURS: tuple[str, ...] = tuple(BEHAVIOUR_COSTS)
#: Scene presets for behaviour experiments.
SCENES: tuple[str, ...] = ("lobby", "corridor", "airport", "street")
#: Behaviour metrics, in table order.
METRIC_NAMES: tuple[str, ...] = (
    "min_distance",
    "intrusion_time",
    "group_time",
    "path_length",
    "time_to_goal",
    "flow_alignment",
    "wake_time",
)
#: Cost per second on the ``time`` feature added to the paper's weights.
DEFAULT_TIME_COST = 0.1
#: Threshold of "inside" a personal space or a group: the 1-sigma contour.
_INSIDE = math.exp(-0.5)


def _check_behaviour(behaviour) -> str:
    if not isinstance(behaviour, str) or behaviour not in BEHAVIOURS:
        raise ParameterError(f"`behaviour` must be one of {list(BEHAVIOURS)}, got {behaviour!r}")
    return behaviour


def _check_time_cost(time_cost) -> float:
    bad = ParameterError(f"`time_cost` must be a finite number >= 0 (per s), got {time_cost!r}")
    if isinstance(time_cost, bool) or not isinstance(time_cost, numbers.Real):
        raise bad
    v = float(time_cost)
    if not (math.isfinite(v) and v >= 0):
        raise bad
    return v


def behaviour_weights(
    behaviour: str, feature_names: Sequence[str], *, time_cost: float = DEFAULT_TIME_COST
) -> np.ndarray:
    """Generating reward weights of a behaviour on the given features.

    Parameters
    ----------
    behaviour : str
        One of :data:`BEHAVIOURS`.
    feature_names : sequence of str
        The scene's (or graph's) features, names from ``FEATURE_NAMES``.
    time_cost : float, default 0.1
        Cost per second put on ``time`` (``w_time = -time_cost``); must be 0 if the
        features have no ``time``.

    Returns
    -------
    ndarray, shape (K,)
        ``-BEHAVIOUR_COSTS[behaviour]`` in the order of ``feature_names``, 0 for the
        features the behaviour does not weigh, ``-time_cost`` on ``time``.

    Raises
    ------
    ParameterError
        For an unknown behaviour, a bad ``time_cost``, or features that lack one the
        behaviour weighs (e.g. ``polite`` on the corridor's flow features).
    """
    behaviour = _check_behaviour(behaviour)
    time_cost = _check_time_cost(time_cost)
    names = tuple(feature_names)
    w = weights_from_costs(behaviour, BEHAVIOUR_COSTS[behaviour], names)
    if "time" in names:
        w[names.index("time")] = -time_cost
    elif time_cost != 0:
        raise ParameterError(
            f"`time_cost` = {time_cost!r} needs a 'time' feature, but the features are {names}"
        )
    return w


def behaviours_for(feature_names: Sequence[str]) -> tuple[str, ...]:
    """The behaviours whose weighted features are all among ``feature_names``.

    Parameters
    ----------
    feature_names : sequence of str

    Returns
    -------
    tuple of str
        In the order of :data:`BEHAVIOURS`; ``("polite", "sociable", "rude")`` on the
        lobby, ``("merge", "no_merge")`` on the corridor, the paper's five on the airport,
        ``("slipstream", "direct")`` on the street.
    """
    names = set(feature_names)
    return tuple(b for b in BEHAVIOURS if set(BEHAVIOUR_COSTS[b]) <= names)


def behaviour_scene(
    name: str, *, rng: np.random.Generator | int, crossing_pair: bool = True
) -> Scene:
    """A static scene preset for behaviour experiments.

    Parameters
    ----------
    name : {"lobby", "corridor", "airport", "street"}
        ``"lobby"``: :func:`~pm_birl.worlds.navigation.presets.lobby` with 2 related pairs
        and 2 single people, plus (``crossing_pair``) a related pair standing at
        ``(5, 4.4)`` and ``(5, 5.6)``, facing each other, across the straight line from the
        start ``(1, 5)`` to the goal ``(9, 5)``. ``"corridor"``:
        :func:`~pm_birl.worlds.navigation.presets.corridor` (10 flow members). ``"airport"``:
        :func:`~pm_birl.worlds.navigation.presets.airport`. ``"street"``:
        :func:`~pm_birl.worlds.navigation.presets.street` (3 walkers toward the goal, 4
        people standing). All with ``moving=False``.
    rng : Generator or int
        Places the preset's people.
    crossing_pair : bool, default True
        Add the crossing pair (lobby only; ignored on the other scenes, which have their own
        geometry).

    Returns
    -------
    Scene

    Raises
    ------
    ParameterError
        For an unknown name or a non-bool ``crossing_pair``.
    """
    if not isinstance(name, str) or name not in SCENES:
        raise ParameterError(f"`scene` must be one of {list(SCENES)}, got {name!r}")
    if not isinstance(crossing_pair, bool):
        raise ParameterError(f"`crossing_pair` must be True or False, got {crossing_pair!r}")
    if name == "corridor":
        return corridor(rng=rng, moving=False)
    if name == "airport":
        return airport(rng=rng, moving=False)
    if name == "street":
        return street(rng=rng, moving=False)
    sc = lobby(rng=rng, n_groups=2, n_singles=2)
    if not crossing_pair:
        return sc
    p = sc.people
    n = len(p)
    return Scene(
        sc.area,
        sc.start,
        sc.goal,
        goal_radius=sc.goal_radius,
        obstacles=sc.obstacles,
        people=People(
            np.vstack([p.positions, [[5.0, 4.4], [5.0, 5.6]]]),
            np.r_[p.headings, math.pi / 2, -math.pi / 2],
            np.r_[p.speeds, 0.0, 0.0],
        ),
        relations=np.vstack([sc.relations, [[n, n + 1]]]).astype(np.int64),
        robot_radius=sc.robot_radius,
        feature_names=sc.feature_names,
        feature_params=sc.feature_params,
    )


def _check_rationality(rationality) -> float | None:
    if rationality is None:
        return None
    if isinstance(rationality, bool) or not isinstance(rationality, numbers.Real):
        raise ParameterError(
            f"`rationality` must be None (the optimal expert) or a finite number > 0, got "
            f"{rationality!r}"
        )
    v = float(rationality)
    if not (math.isfinite(v) and v > 0):
        raise ParameterError(
            f"`rationality` must be None (the optimal expert) or a finite number > 0, got "
            f"{rationality!r}"
        )
    return v


def expert_policy(nav, weights, *, rationality: float | None) -> np.ndarray:
    """The expert's stochastic policy on a navigation graph.

    Parameters
    ----------
    nav : NavigationGraph
    weights : array_like, shape (K,)
        Generating reward weights.
    rationality : float or None
        ``pi(a | s) ∝ exp(rationality Q*(s, a))`` over the available actions; None for
        the optimal policy (ties to the lowest slot).

    Returns
    -------
    ndarray, shape (S, A)
        Rows of terminal states are 0.
    """
    rationality = _check_rationality(rationality)
    mdp = as_mdp(nav)
    Q = optimal_q(mdp, weights)
    live = ~mdp.terminal
    if rationality is None:
        q = np.where(mdp.action_mask, Q, -np.inf)
        pol = np.zeros_like(Q)
        pol[np.flatnonzero(live), np.argmax(q[live], axis=1)] = 1.0
        return pol
    pol = boltzmann_policy(np.where(mdp.action_mask, Q, 0.0), rationality, mdp.action_mask)
    pol[~live] = 0.0
    return pol


def expert_demonstrations(
    nav,
    weights,
    *,
    n_demonstrations: int,
    rationality: float | None,
    horizon: int = 100,
    rng: np.random.Generator | int,
) -> Demonstrations:
    """Demonstrations of an expert with known weights: rollouts on the controller graph.

    Every rollout starts at ``nav.start_vertex`` and follows :func:`expert_policy`
    through the graph's transitions (a controller fails with ``1 - probability`` and
    leaves the robot where it was) until the goal or ``horizon`` controllers.

    Parameters
    ----------
    nav : NavigationGraph
    weights : array_like, shape (K,)
    n_demonstrations : int
        Rollouts, >= 1.
    rationality : float or None
        See :func:`expert_policy`.
    horizon : int, default 100
        Most controllers per rollout, >= 1.
    rng : Generator or int

    Returns
    -------
    Demonstrations
        Trajectory ids ``0 .. n_demonstrations - 1``.
    """
    from pm_birl.fitting.trajectory import sample_trajectories

    for name, value in (("n_demonstrations", n_demonstrations), ("horizon", horizon)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
            raise ParameterError(f"`{name}` must be an integer >= 1, got {value!r}")
    if rng is None or isinstance(rng, bool):
        raise ParameterError(f"`rng` must be a Generator or an int seed, got {rng!r}")
    pol = expert_policy(nav, weights, rationality=rationality)
    return sample_trajectories(
        nav,
        pol,
        n_trajectories=int(n_demonstrations),
        horizon=int(horizon),
        start_states=np.array([nav.start_vertex]),
        rng=rng,
    )


def demonstration_paths(
    nav, demos: Demonstrations, *, horizon: int | None = None
) -> list[tuple[np.ndarray, bool]]:
    """The driven path of each demonstrated trajectory, and whether it reached the goal.

    Consecutive repeats of a vertex (a failed controller) are merged: the path is that of
    the controllers that succeeded. A trajectory reached the goal when its last controller
    leads into it and, with ``horizon``, it is shorter than ``horizon`` (a rollout stops
    early only on arrival; one of exactly ``horizon`` steps may have failed its last
    controller, and counts as not arrived).

    Parameters
    ----------
    nav : NavigationGraph
    demos : Demonstrations
        Trajectories on ``nav``.
    horizon : int, optional
        The rollouts' horizon.

    Returns
    -------
    list of (ndarray of shape (T, 3), bool)
        One per trajectory id, ascending.
    """
    targets = nav.targets
    out = []
    for pairs in demos.split():
        states = pairs[:, 0]
        actions = pairs[:, 1]
        keep = np.r_[True, states[1:] != states[:-1]]
        verts = list(states[keep])
        last = int(targets[states[-1], actions[-1]])
        reached = last == nav.goal_vertex and (horizon is None or len(states) < horizon)
        if reached:
            verts.append(last)
        path = nav.path(vertices=np.array(verts, dtype=np.int64))
        out.append((path, bool(reached)))
    return out


def path_metrics(scene: Scene, path, dt: float) -> dict[str, float]:
    """Behaviour metrics of one path (see the module docstring).

    Parameters
    ----------
    scene : Scene
        A static scene.
    path : array_like, shape (T, 3)
        Poses ``(x, y, theta)`` every ``dt`` seconds, ``T >= 1``.
    dt : float
        Seconds, > 0.

    Returns
    -------
    dict of str to float
        The :data:`METRIC_NAMES`; ``min_distance`` is inf without people,
        ``flow_alignment`` NaN outside every flow and ``wake_time`` NaN on a scene without
        the ``slipstream`` feature.

    Raises
    ------
    WorldError
        For a moving scene (its people are not where a time-invariant graph saw them).
    ParameterError
        For a path that is not a finite ``(T, 3)`` array or a bad ``dt``.
    """
    if not isinstance(scene, Scene):
        raise ParameterError(f"`scene` must be a Scene, got {type(scene).__name__}")
    if scene.moving:
        raise WorldError(
            "behaviour metrics need a static scene (crowd=None): a moving crowd is not where "
            "a time-invariant controller graph scored it"
        )
    p = np.asarray(path, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 1 or not np.isfinite(p).all():
        raise ParameterError(
            f"`path` must be a finite (T, 3) array of poses with T >= 1, got shape {p.shape}"
        )
    if (
        isinstance(dt, bool)
        or not isinstance(dt, numbers.Real)
        or not (math.isfinite(dt) and dt > 0)
    ):
        raise ParameterError(f"`dt` must be a finite number > 0 (s), got {dt!r}")
    dt = float(dt)
    xy, theta = p[:, :2], p[:, 2]
    people = scene.people

    def duration(mask: np.ndarray) -> float:  # trapezoid integral of an indicator
        m = mask.astype(np.float64)
        return float(dt * (m.sum() - 0.5 * (m[0] + m[-1]))) if m.size > 1 else 0.0

    if len(people):
        d = xy[:, None, :] - people.positions[None]
        min_distance = float(np.sqrt((d**2).sum(-1)).min())
        social = social_disturbance(
            xy,
            people.positions[None],
            people.headings[None],
            people.speeds[None],
            params=scene.feature_params,
        )
        relation = relation_disturbance(
            xy, people.positions[None], scene.relations, sigma=scene.feature_params.relation_sigma
        )
    else:
        min_distance = math.inf
        social = relation = np.zeros(p.shape[0])
    align = []
    for fl in scene.flows:
        inside = fl.region.contains(xy)
        align.append(np.cos(theta[inside] - fl.angle))
    cos = np.concatenate(align) if align else np.zeros(0)
    if "slipstream" in scene.feature_names:
        wake = 1.0 - slipstream_deficit(
            xy,
            theta,
            people.positions[None],
            people.headings[None],
            people.speeds[None],
            scene.goal,
            params=scene.feature_params,
        )
        wake_time = duration(wake >= _INSIDE)
    else:
        wake_time = math.nan
    return {
        "min_distance": min_distance,
        "intrusion_time": duration(social >= _INSIDE),
        "group_time": duration(relation >= _INSIDE),
        "path_length": float(np.hypot(*np.diff(xy, axis=0).T).sum()),
        "time_to_goal": float((p.shape[0] - 1) * dt),
        "flow_alignment": float(cos.mean()) if cos.size else math.nan,
        "wake_time": wake_time,
    }


def policy_metrics(nav, weights) -> tuple[dict[str, float], np.ndarray | None]:
    """Behaviour metrics of the optimal policy of ``weights``, along its nominal path.

    Parameters
    ----------
    nav : NavigationGraph
    weights : array_like, shape (K,)

    Returns
    -------
    metrics : dict of str to float
        :func:`path_metrics` of the nominal path from the start; every metric NaN when
        that path loops without reaching the goal.
    path : ndarray of shape (T, 3), or None
        The nominal path (None when it loops).
    """
    mdp = as_mdp(nav)
    Q = optimal_q(mdp, weights)
    q = np.where(mdp.action_mask, Q, -np.inf)
    pi = np.where(mdp.terminal, 0, np.argmax(q, axis=1)).astype(np.int64)
    try:
        path = nav.path(pi)
    except WorldError:  # the policy loops: it never reaches the goal
        return dict.fromkeys(METRIC_NAMES, math.nan), None
    return path_metrics(nav.scene, path, nav.dt), path


def metrics_table(rows: Mapping[str, Mapping[str, float]]):
    """The behaviour metrics of several paths or policies as a table.

    Parameters
    ----------
    rows : mapping of str to mapping of str to float
        Row label (e.g. ``"learned"``, ``"expert:polite"``) to its metrics.

    Returns
    -------
    pandas.DataFrame
        Index the row labels, columns :data:`METRIC_NAMES`.
    """
    import pandas as pd

    return pd.DataFrame(
        [[float(r[m]) for m in METRIC_NAMES] for r in rows.values()],
        index=list(rows),
        columns=list(METRIC_NAMES),
    )


def metric_distances(metrics: Mapping[str, float], experts) -> dict[str, float]:
    """Distance of one metric vector to each expert's (see the module docstring).

    Parameters
    ----------
    metrics : mapping of str to float
        The compared policy's metrics (:data:`METRIC_NAMES`).
    experts : pandas.DataFrame
        One row per expert (index: behaviour name), columns :data:`METRIC_NAMES`; at
        least two rows.

    Returns
    -------
    dict of str to float
        Expert name to ``sqrt(mean_m ((x_m - e_m) / spread_m)^2)`` over the metrics
        ``m`` that are finite for every expert and vary among them (``spread_m`` = max -
        min over the experts); inf if ``x_m`` is not finite for such an ``m``.

    Raises
    ------
    ParameterError
        With fewer than two experts, or when no metric separates them.
    """
    if len(experts) < 2:
        raise ParameterError(f"`experts` must hold at least two rows, got {len(experts)}")
    E = experts[list(METRIC_NAMES)].to_numpy(dtype=np.float64)
    finite = np.isfinite(E).all(axis=0)
    spread = np.zeros(E.shape[1])
    spread[finite] = E[:, finite].max(axis=0) - E[:, finite].min(axis=0)
    use = finite & (spread > 0)
    if not use.any():
        raise ParameterError(
            f"no behaviour metric differs between the experts {list(experts.index)}: their "
            "metrics are identical, so no distance can tell them apart"
        )
    x = np.array([float(metrics[m]) for m in METRIC_NAMES])[use]
    out = {}
    for name, e in zip(experts.index, E[:, use], strict=True):
        if not np.isfinite(x).all():
            out[str(name)] = math.inf
            continue
        out[str(name)] = float(np.sqrt(np.mean(((x - e) / spread[use]) ** 2)))
    return out
