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

The busy airport (:func:`~pm_birl.worlds.navigation.presets.busy_airport`, moving) holds
groups, single people, a flow and walkers toward the goal at once, so every behaviour is
defined there on the same eight features (``ALL_FEATURE_NAMES``): :data:`AIRPORT_COSTS`,
:func:`airport_weights`, :func:`airport_scene`. They are the costs above, except
``direct``, which is ``slipstream`` without the wake: the same social and goal-deviation
costs and the slipstream cost's 2 per second paid in a wake too (so that on the airport it
differs from ``rude``, and from ``slipstream`` only by the wake).

Scenes (:func:`behaviour_scene`) are the presets, **static** (the people are a snapshot,
so that a controller graph, its features and the metrics below all see the same people).
The lobby gets one more related pair standing *across* the straight line from the start to
the goal (``crossing_pair=True``, at ``(5, 4.4)`` and ``(5, 5.6)``, facing each other), so
that going straight means cutting through a conversation: rude does, sociable goes around
the pair but close to people, polite keeps out of personal spaces.

Experts (:func:`expert_demonstrations`) are Boltzmann policies ``pi(a | s) ∝
exp(rationality Q*(s, a))`` (or the optimal policy) rolled out on the controller graph
from its start vertex, whose controllers fail with the graph's probabilities.

Behaviour metrics (:data:`METRIC_NAMES`, :func:`path_metrics`, :func:`policy_metrics`)
and the distance between behaviours (:func:`metric_distances`) are in
:mod:`pm_birl.experiments.behaviour_metrics`; their names are re-exported here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from pm_birl._validation import check_real, is_int, is_real
from pm_birl.data import Demonstrations, sample_trajectories
from pm_birl.errors import ParameterError
from pm_birl.experiments.behaviour_metrics import (
    METRIC_NAMES,
    demonstration_paths,
    metric_distances,
    metrics_table,
    path_metrics,
    policy_metrics,
)
from pm_birl.planning import as_mdp, boltzmann_policy, optimal_q
from pm_birl.worlds.navigation.features import ALL_FEATURE_NAMES
from pm_birl.worlds.navigation.presets import (
    REFERENCE_COSTS,
    airport,
    busy_airport,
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
    "LEARNED_IN",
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
    "AIRPORT_COSTS",
    "airport_weights",
    "airport_scene",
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
#: The scene each behaviour is learned in (the ``models/nav-*.toml`` cards, the tests,
#: ``benchmarks/bench_behaviours.py`` and the table of ``docs/behaviours.md``).
LEARNED_IN: dict[str, str] = {
    "polite": "lobby",
    "sociable": "lobby",
    "rude": "lobby",
    "merge": "corridor",
    "slipstream": "street",
}
#: Cost per second on the ``time`` feature added to the paper's weights.
DEFAULT_TIME_COST = 0.1
#: The behaviours' costs in the busy airport, by feature (positive = cost), on the eight
#: features ``ALL_FEATURE_NAMES``; a ``time`` entry is paid on top of the time cost.
AIRPORT_COSTS: dict[str, dict[str, float]] = {
    **REFERENCE_COSTS,
    "slipstream": dict(STREET_COSTS["slipstream"]),
    "direct": {"social": 0.5, "goal_deviation": 0.05, "time": 2.0},
}


def _check_behaviour(behaviour) -> str:
    if not isinstance(behaviour, str) or behaviour not in BEHAVIOURS:
        raise ParameterError(f"`behaviour` must be one of {list(BEHAVIOURS)}, got {behaviour!r}")
    return behaviour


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
    time_cost = check_real("time_cost", time_cost, lower=0.0)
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
    if rationality is not None and not (is_real(rationality) and rationality > 0):
        raise ParameterError(
            f"`rationality` must be None (the optimal expert) or a finite number > 0, got "
            f"{rationality!r}"
        )
    return None if rationality is None else float(rationality)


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
    for name, value in (("n_demonstrations", n_demonstrations), ("horizon", horizon)):
        if not is_int(value) or value < 1:
            raise ParameterError(f"`{name}` must be an integer >= 1, got {value!r}")
    if not (isinstance(rng, np.random.Generator) or is_int(rng)):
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


def airport_weights(
    behaviour: str,
    feature_names: Sequence[str] = ALL_FEATURE_NAMES,
    *,
    time_cost: float = DEFAULT_TIME_COST,
) -> np.ndarray:
    """Generating reward weights of a behaviour in the busy airport.

    Parameters
    ----------
    behaviour : str
        One of the keys of :data:`AIRPORT_COSTS`: ``polite``, ``sociable``, ``rude``,
        ``merge``, ``no_merge``, ``slipstream``, ``direct``.
    feature_names : sequence of str, default ``ALL_FEATURE_NAMES``
        The graph's features (names from ``ALL_FEATURE_NAMES``, with ``time``).
    time_cost : float, default 0.1
        Cost per second on ``time``, added to the behaviour's own ``time`` cost (only
        ``direct`` has one: 2.0).

    Returns
    -------
    ndarray, shape (K,)
        ``-AIRPORT_COSTS[behaviour]`` in the order of ``feature_names``, 0 where
        unweighed, ``-(time_cost + AIRPORT_COSTS[behaviour].get("time", 0))`` on ``time``.

    Raises
    ------
    ParameterError
        For an unknown behaviour, a bad ``time_cost``, or features that lack ``time`` or
        one the behaviour weighs.
    """
    if not isinstance(behaviour, str) or behaviour not in AIRPORT_COSTS:
        raise ParameterError(
            f"`behaviour` must be one of {list(AIRPORT_COSTS)}, got {behaviour!r}"
        )
    time_cost = check_real("time_cost", time_cost, lower=0.0)
    names = tuple(feature_names) if not isinstance(feature_names, str) else feature_names
    costs = dict(AIRPORT_COSTS[behaviour])
    own_time = costs.pop("time", 0.0)
    w = weights_from_costs(behaviour, costs, names)
    if "time" not in names:
        raise ParameterError(
            f"`feature_names` = {names} lacks 'time', on which every airport behaviour pays "
            "its time cost"
        )
    w[names.index("time")] = -(time_cost + own_time)
    return w


def airport_scene(*, rng: np.random.Generator | int, moving: bool = True, **counts) -> Scene:
    """The busy airport of the behaviour experiments.

    :func:`~pm_birl.worlds.navigation.presets.busy_airport` (defaults: 3 groups, 3
    singles, 8 in the flow, 3 walkers toward the goal; 21 people). ``moving=False`` gives
    its static snapshot, on which a :class:`NavigationGraph` and
    :func:`path_metrics` see the same people (the static check of
    :data:`AIRPORT_COSTS` in ``docs/behaviours.md``).

    Parameters
    ----------
    rng : Generator or int
    moving : bool, default True
    **counts
        Other keywords of :func:`~pm_birl.worlds.navigation.presets.busy_airport`
        (``n_groups``, ``n_people``, ...).

    Returns
    -------
    Scene
        With all of ``ALL_FEATURE_NAMES``.
    """
    return busy_airport(rng=rng, moving=moving, **counts)
