"""Behaviour metrics of navigation paths and policies, and the distance between behaviours.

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
from collections.abc import Mapping

import numpy as np

from pm_birl._validation import check_real
from pm_birl.data import Demonstrations
from pm_birl.errors import ParameterError, WorldError
from pm_birl.planning import as_mdp, optimal_q
from pm_birl.worlds.navigation.features import (
    relation_disturbance,
    slipstream_deficit,
    social_disturbance,
)
from pm_birl.worlds.navigation.scene import Scene

__all__ = [
    "METRIC_NAMES",
    "demonstration_paths",
    "path_metrics",
    "policy_metrics",
    "metrics_table",
    "metric_distances",
]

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
#: Threshold of "inside" a personal space or a group: the 1-sigma contour.
_INSIDE = math.exp(-0.5)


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
    dt = check_real("dt", dt, lower=0.0, strict=True)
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
