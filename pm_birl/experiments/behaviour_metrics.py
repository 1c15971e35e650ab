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
    flow's direction): 1 walking with the flow, -1 against it. **Undefined (NaN)** where
    no pose is inside a flow: on a scene without flow regions (the lobby and the street
    have none: their people stand in groups or walk alone, not in a stream), or when the
    path never enters one; a mean over no poses has no value.
``wake_time``
    Time (s) in the wake of a person walking toward the robot's goal: where
    ``1 - slipstream`` (the best wake, see
    :func:`~pm_birl.worlds.navigation.features.slipstream_deficit`) is at least
    ``exp(-1/2)``. Defined on every static scene, whether or not its reward scores the
    ``slipstream`` feature: 0 where nobody walks (no wake) or the path stays out of every
    wake.

Every NaN comes with its reason: :func:`path_metrics` and :func:`policy_metrics` return
:class:`BehaviourMetrics`, a dict whose ``undefined`` maps each NaN metric to why (also
every metric of a policy that loops without reaching the goal), and
:func:`metrics_table` keeps those reasons in ``table.attrs["undefined"]``;
:func:`undefined_notes` turns them into one printable line per metric.

Distance between behaviours (:func:`metric_distances`): each metric is divided by its
spread (max - min) over the experts compared, metrics that are NaN for some expert or do
not vary are left out, and the distance is the root mean square of the scaled
differences. A NaN metric of the policy being compared where the experts have one gives
an infinite distance.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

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
    "BehaviourMetrics",
    "undefined_notes",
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

#: Why a metric is NaN, by case.
_NO_FLOW = (
    "the scene has no flow region (its people stand in groups or walk alone, not in a "
    "stream), so there is no flow to walk with or against"
)
_OUTSIDE_FLOWS = "the path never enters a flow region: a mean over no poses has no value"
_LOOPS = "the policy loops without reaching the goal: there is no path to measure"


class BehaviourMetrics(dict):
    """Behaviour metrics of one path or policy: a ``dict`` of :data:`METRIC_NAMES` to float.

    Attributes
    ----------
    undefined : dict of str to str
        Each metric whose value is NaN, and why it is undefined (see the module
        docstring); empty when every metric has a value.
    """

    def __init__(self, values: Mapping[str, float], undefined: Mapping[str, str] | None = None):
        super().__init__(values)
        self.undefined: dict[str, str] = dict(undefined or {})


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
    BehaviourMetrics
        The :data:`METRIC_NAMES` (a dict of str to float); ``min_distance`` is inf
        without people; ``flow_alignment`` is NaN where no pose is inside a flow, with
        the reason in ``.undefined``.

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
    wake = 1.0 - slipstream_deficit(
        xy,
        theta,
        people.positions[None],
        people.headings[None],
        people.speeds[None],
        scene.goal,
        params=scene.feature_params,
    )
    undefined = {}
    if not cos.size:
        undefined["flow_alignment"] = _OUTSIDE_FLOWS if scene.flows else _NO_FLOW
    values = {
        "min_distance": min_distance,
        "intrusion_time": duration(social >= _INSIDE),
        "group_time": duration(relation >= _INSIDE),
        "path_length": float(np.hypot(*np.diff(xy, axis=0).T).sum()),
        "time_to_goal": float((p.shape[0] - 1) * dt),
        "flow_alignment": float(cos.mean()) if cos.size else math.nan,
        "wake_time": duration(wake >= _INSIDE),
    }
    return BehaviourMetrics(values, undefined)


def policy_metrics(nav, weights) -> tuple[BehaviourMetrics, np.ndarray | None]:
    """Behaviour metrics of the optimal policy of ``weights``, along its nominal path.

    Parameters
    ----------
    nav : NavigationGraph
    weights : array_like, shape (K,)

    Returns
    -------
    metrics : BehaviourMetrics
        :func:`path_metrics` of the nominal path from the start; every metric NaN when
        that path loops without reaching the goal (the reason in ``.undefined``).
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
        nan = dict.fromkeys(METRIC_NAMES, math.nan)
        return BehaviourMetrics(nan, dict.fromkeys(METRIC_NAMES, _LOOPS)), None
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
        Index the row labels, columns :data:`METRIC_NAMES`. ``attrs["undefined"]`` maps
        each metric that is NaN in some row to ``{row: reason}``, from the rows that are
        :class:`BehaviourMetrics`; a NaN of another row (e.g. a mean over paths) takes
        the reason that the :class:`BehaviourMetrics` rows with some defined metric give
        for the same metric, when they give exactly one (a scene-level one such as "no
        flow region"; a looping policy's row, NaN everywhere, does not count).
    """
    import pandas as pd

    table = pd.DataFrame(
        [[float(r[m]) for m in METRIC_NAMES] for r in rows.values()],
        index=list(rows),
        columns=list(METRIC_NAMES),
    )
    known: dict[str, dict[str, str]] = {}
    partial: dict[str, set[str]] = {}  # reasons of rows with some metric defined
    for label, r in rows.items():
        why_of = getattr(r, "undefined", {})
        for m, why in why_of.items():
            known.setdefault(m, {})[str(label)] = why
            if len(why_of) < len(METRIC_NAMES):
                partial.setdefault(m, set()).add(why)
    undefined: dict[str, dict[str, str]] = {}
    for m in METRIC_NAMES:
        nan_rows = [str(label) for label in table.index[table[m].isna()]]
        if not nan_rows:
            continue
        reasons = partial.get(m, set())
        shared = next(iter(reasons)) if len(reasons) == 1 else None
        undefined[m] = {
            label: known.get(m, {}).get(label, shared or "not given") for label in nan_rows
        }
    table.attrs["undefined"] = undefined
    return table


def undefined_notes(table) -> list[str]:
    """One line per metric that is NaN in ``table``, saying where and why.

    Parameters
    ----------
    table : pandas.DataFrame
        A :func:`metrics_table`.

    Returns
    -------
    list of str
        E.g. ``"flow_alignment is NaN (all rows): the scene has no flow region ..."``;
        empty when no metric is NaN.
    """
    out = []
    for m, by_row in table.attrs.get("undefined", {}).items():
        for why in dict.fromkeys(by_row.values()):
            where = [r for r, w in by_row.items() if w == why]
            rows = "all rows" if len(where) == len(table) else ", ".join(where)
            out.append(f"{m} is NaN ({rows}): {why}")
    return out


def metric_distances(
    metrics: Mapping[str, float], experts, *, names: Sequence[str] | None = None
) -> dict[str, float]:
    """Distance of one metric vector to each expert's (see the module docstring).

    Parameters
    ----------
    metrics : mapping of str to float
        The compared policy's metrics (:data:`METRIC_NAMES`).
    experts : pandas.DataFrame
        One row per expert (index: behaviour name), columns :data:`METRIC_NAMES` (or
        ``names``); at least two rows.
    names : sequence of str, optional
        The metrics compared (columns of ``experts``, keys of ``metrics``);
        :data:`METRIC_NAMES` by default (the closed-loop distance of
        :mod:`pm_birl.experiments.airport` passes its own).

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
    names = list(METRIC_NAMES if names is None else names)
    E = experts[names].to_numpy(dtype=np.float64)
    finite = np.isfinite(E).all(axis=0)
    spread = np.zeros(E.shape[1])
    spread[finite] = E[:, finite].max(axis=0) - E[:, finite].min(axis=0)
    use = finite & (spread > 0)
    if not use.any():
        raise ParameterError(
            f"no behaviour metric differs between the experts {list(experts.index)}: their "
            "metrics are identical, so no distance can tell them apart"
        )
    x = np.array([float(metrics[m]) for m in names])[use]
    out = {}
    for name, e in zip(experts.index, E[:, use], strict=True):
        if not np.isfinite(x).all():
            out[str(name)] = math.inf
            continue
        out[str(name)] = float(np.sqrt(np.mean(((x - e) / spread[use]) ** 2)))
    return out
