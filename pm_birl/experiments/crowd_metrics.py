"""Metrics of closed-loop runs in a moving crowd, and their summary over runs and draws.

:func:`closed_loop_metrics` measures one run from plain arrays (``times (T,)``, the
robot's ``poses (T, 3)``, the people's ``positions (T, P, 2)`` and ``velocities
(T, P, 2)`` at the same instants), every person seen where they were at each instant.
The metrics (:data:`CLOSED_LOOP_METRIC_NAMES`; formulas and units in
``docs/navigation.md``, "Closed-loop metrics"):

``success``
    1 if the run reached the goal without a collision, else 0.
``collisions``
    The number of collisions the run reports.
``time_to_goal``
    ``times[-1] - times[0]`` (s) of a run that reached the goal; **NaN** otherwise.
``path_length``
    ``sum_k |p_{k+1} - p_k|`` (m).
``path_irregularity``
    ``sum_k |wrap(theta_{k+1} - theta_k)| / path_length`` (rad/m): total absolute heading
    change per metre; **NaN** for a robot that did not move.
``min_distance``
    ``min_{k, i} |p_k - x_{k, i}|`` (m), centre to centre; inf without people.
``<zone>_time``, ``<zone>_count`` for the proxemic zones of Hall (:data:`ZONES`)
    Intimate ``d < 0.45`` m, personal ``d < 1.2`` m, social ``d < 3.6`` m (discs, so the
    personal zone holds the intimate one). Time (s) with someone in the zone; count: the
    entries, one per person per entry (a person in the zone at the first instant counts
    as an entry; staying in it does not count again).
``group_crossings``
    Crossings of the link (segment) between two related people: the robot's step
    ``p_k -> p_{k+1}`` crosses the link at the step's mid instant (each end the mean of
    its person's positions at ``k`` and ``k + 1``) from one side to the other.
``flow_time``
    Time (s) inside a flow region.
``flow_alignment``
    Mean of ``cos(theta_k - phi_f)`` over the poses inside a flow region ``f``; **NaN**
    where no pose is.
``wake_time``
    Time (s) in the wake of a person walking toward the goal: ``1 - slipstream >=
    exp(-1/2)`` (the 1-sigma wake of
    :func:`~pm_birl.worlds.navigation.features.slipstream_deficit`), against each
    person's heading and speed from their velocity at that instant.

Times are integrals of an indicator by the trapezoid rule over the (possibly uneven)
instants, as :func:`~pm_birl.experiments.behaviour_metrics.path_metrics` does on an even
step. The result is a :class:`~pm_birl.experiments.behaviour_metrics.BehaviourMetrics`:
each NaN carries its reason in ``.undefined``.

:func:`closed_loop_table` stacks the metrics of many runs (of many posterior draws) in an
:class:`xarray.Dataset` along ``run``; :func:`closed_loop_summary` gives each metric's
median and equal-tailed interval (90% by default) and the success rate.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence

import numpy as np

from pm_birl._validation import is_int, is_real
from pm_birl.errors import ParameterError
from pm_birl.experiments.behaviour_metrics import BehaviourMetrics
from pm_birl.worlds.navigation.features import slipstream_deficit
from pm_birl.worlds.navigation.scene import Scene

__all__ = [
    "ZONES",
    "CLOSED_LOOP_METRIC_NAMES",
    "closed_loop_metrics",
    "closed_loop_table",
    "closed_loop_summary",
]

#: Hall's proxemic zones: the radius (m) of each, centre to centre.
ZONES: dict[str, float] = {"intimate": 0.45, "personal": 1.2, "social": 3.6}

#: Closed-loop metrics, in table order.
CLOSED_LOOP_METRIC_NAMES: tuple[str, ...] = (
    "success",
    "collisions",
    "time_to_goal",
    "path_length",
    "path_irregularity",
    "min_distance",
    *(f"{z}_{kind}" for z in ZONES for kind in ("time", "count")),
    "group_crossings",
    "flow_time",
    "flow_alignment",
    "wake_time",
)

#: Threshold of "inside" a wake: its 1-sigma contour.
_INSIDE = math.exp(-0.5)

_NOT_REACHED = (
    "the run did not reach the goal (it timed out or stopped at a collision): it has no "
    "time to goal"
)
_DID_NOT_MOVE = "the robot did not move: a heading change per metre over no metres has no value"
_NO_FLOW = "the scene has no flow region, so there is no flow to walk with or against"
_OUTSIDE_FLOWS = "the run never enters a flow region: a mean over no poses has no value"


def _array(name: str, value, shape: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(
            f"`{name}` must be a finite array of shape {shape}, got {value!r:.80}"
        ) from None
    return arr


def _check_finite(name: str, arr: np.ndarray, shape: str) -> None:
    if not np.isfinite(arr).all():
        idx = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise ParameterError(
            f"`{name}` must be a finite array of shape {shape}, but {name}{list(idx)} = {arr[idx]}"
        )


def _check_run(scene, times, poses, people, people_velocities, reached, collisions):
    if not isinstance(scene, Scene):
        raise ParameterError(f"`scene` must be a Scene, got {type(scene).__name__}")
    t = _array("times", times, "(T,)")
    if t.ndim != 1 or t.shape[0] < 1:
        raise ParameterError(f"`times` must have shape (T,) with T >= 1, got shape {t.shape}")
    _check_finite("times", t, "(T,)")
    if t.shape[0] > 1 and not (np.diff(t) > 0).all():
        k = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise ParameterError(
            f"`times` must increase strictly, but times[{k}] = {t[k]} and times[{k + 1}] = "
            f"{t[k + 1]}"
        )
    n_t = t.shape[0]
    n_p = len(scene.people)
    p = _array("poses", poses, "(T, 3)")
    if p.shape != (n_t, 3):
        raise ParameterError(
            f"`poses` must have shape (T, 3) = ({n_t}, 3) of (x, y, theta), one per time, got "
            f"shape {p.shape}"
        )
    _check_finite("poses", p, "(T, 3)")
    arrays = []
    for name, value in (("people", people), ("people_velocities", people_velocities)):
        a = _array(name, value, "(T, P, 2)")
        if a.shape != (n_t, n_p, 2):
            raise ParameterError(
                f"`{name}` must have shape (T, P, 2) = ({n_t}, {n_p}, 2) (P: the scene's "
                f"people), got shape {a.shape}"
            )
        _check_finite(name, a, "(T, P, 2)")
        arrays.append(a)
    if not isinstance(reached, bool | np.bool_):
        raise ParameterError(f"`reached` must be True or False, got {reached!r}")
    if not is_int(collisions) or collisions < 0:
        raise ParameterError(f"`collisions` must be an integer >= 0, got {collisions!r}")
    return t, p, arrays[0], arrays[1], bool(reached), int(collisions)


def _duration(times: np.ndarray, mask: np.ndarray) -> float:
    """Trapezoid integral (s) of an indicator ``mask`` (T,) over the instants ``times``."""
    if times.shape[0] < 2:
        return 0.0
    m = mask.astype(np.float64)
    return float(np.sum(np.diff(times) * 0.5 * (m[:-1] + m[1:])))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _group_crossings(xy: np.ndarray, people: np.ndarray, relations: np.ndarray) -> int:
    """Steps whose motion crosses a related pair's link at the step's mid instant."""
    if xy.shape[0] < 2 or relations.shape[0] == 0:
        return 0
    mid = 0.5 * (people[:-1] + people[1:])  # (T-1, P, 2)
    a = mid[:, relations[:, 0]]  # (T-1, R, 2)
    e = mid[:, relations[:, 1]] - a
    r0 = xy[:-1, None, :]
    r1 = xy[1:, None, :]
    # half-open sides (>= 0 on one side), so a pose exactly on the link counts once
    side0 = _cross(e, r0 - a) >= 0.0
    side1 = _cross(e, r1 - a) >= 0.0
    step = r1 - r0
    denom = _cross(step, e)
    flips = (side0 != side1) & (denom != 0.0)
    s = np.where(flips, _cross(a - r0, step) / np.where(denom != 0.0, denom, 1.0), -1.0)
    return int(np.count_nonzero(flips & (s >= 0.0) & (s <= 1.0)))


def closed_loop_metrics(
    scene: Scene,
    times,
    poses,
    people,
    people_velocities,
    *,
    reached: bool,
    collisions: int,
) -> BehaviourMetrics:
    """Metrics of one closed-loop run (see the module docstring for each formula).

    Parameters
    ----------
    scene : Scene
        The run's scene: its goal, relations, flow regions and wake parameters
        (``feature_params``). Its people's positions are not used: ``people`` are.
    times : array_like, shape (T,)
        Seconds, strictly increasing, ``T >= 1``.
    poses : array_like, shape (T, 3)
        The robot's ``(x, y, theta)`` at each time.
    people : array_like, shape (T, P, 2)
        Every person's position (m) at each time; ``P = len(scene.people)``, in the
        scene's order (its relations and flow members refer to them).
    people_velocities : array_like, shape (T, P, 2)
        Their velocities (m/s).
    reached : bool
        Whether the run reached the goal.
    collisions : int
        Collisions counted by the run, >= 0.

    Returns
    -------
    BehaviourMetrics
        A dict of :data:`CLOSED_LOOP_METRIC_NAMES` to float (counts as floats);
        ``.undefined`` gives the reason of each NaN (``time_to_goal`` of a run that did
        not arrive, ``path_irregularity`` of a robot that did not move,
        ``flow_alignment`` without a pose in a flow).

    Raises
    ------
    ParameterError
        For a ``scene`` that is not a Scene, arrays of the wrong shape or with non-finite
        values, ``times`` that do not increase strictly, a non-bool ``reached`` or a
        ``collisions`` that is not an integer >= 0.
    """
    t, p, pos, vel, reached, collisions = _check_run(
        scene, times, poses, people, people_velocities, reached, collisions
    )
    xy, theta = p[:, :2], p[:, 2]
    undefined: dict[str, str] = {}
    values: dict[str, float] = {
        "success": float(reached and collisions == 0),
        "collisions": float(collisions),
    }
    if reached:
        values["time_to_goal"] = float(t[-1] - t[0])
    else:
        values["time_to_goal"] = math.nan
        undefined["time_to_goal"] = _NOT_REACHED
    length = float(np.hypot(*np.diff(xy, axis=0).T).sum())
    values["path_length"] = length
    turn = np.diff(theta)
    turn = float(np.abs(np.arctan2(np.sin(turn), np.cos(turn))).sum())
    if length > 0.0:
        values["path_irregularity"] = turn / length
    else:
        values["path_irregularity"] = math.nan
        undefined["path_irregularity"] = _DID_NOT_MOVE
    n_p = pos.shape[1]
    dist = np.hypot(*(xy[:, None, :] - pos).transpose(2, 0, 1)) if n_p else np.zeros((len(t), 0))
    values["min_distance"] = float(dist.min()) if n_p else math.inf
    for zone, radius in ZONES.items():
        inside = dist < radius  # (T, P)
        values[f"{zone}_time"] = _duration(t, inside.any(axis=1))
        entries = inside[0].sum() + (inside[1:] & ~inside[:-1]).sum()
        values[f"{zone}_count"] = float(entries)
    values["group_crossings"] = float(_group_crossings(xy, pos, scene.relations))
    in_flow = np.zeros(len(t), dtype=bool)
    cos = []
    for fl in scene.flows:
        inside = fl.region.contains(xy)
        in_flow |= inside
        cos.append(np.cos(theta[inside] - fl.angle))
    values["flow_time"] = _duration(t, in_flow)
    cos_all = np.concatenate(cos) if cos else np.zeros(0)
    if cos_all.size:
        values["flow_alignment"] = float(cos_all.mean())
    else:
        values["flow_alignment"] = math.nan
        undefined["flow_alignment"] = _OUTSIDE_FLOWS if scene.flows else _NO_FLOW
    speeds = np.hypot(vel[..., 0], vel[..., 1])
    headings = np.arctan2(vel[..., 1], vel[..., 0])
    wake = 1.0 - slipstream_deficit(
        xy, theta, pos, headings, speeds, scene.goal, params=scene.feature_params
    )
    values["wake_time"] = _duration(t, wake >= _INSIDE)
    return BehaviourMetrics({m: values[m] for m in CLOSED_LOOP_METRIC_NAMES}, undefined)


def closed_loop_table(runs, *, draws=None):
    """The metrics of many closed-loop runs as a tidy :class:`xarray.Dataset`.

    Parameters
    ----------
    runs : sequence of mapping, or pandas.DataFrame
        One :func:`closed_loop_metrics` result (or any mapping holding every metric of
        :data:`CLOSED_LOOP_METRIC_NAMES`) per run, or a table with a row per run and a
        column per metric.
    draws : array_like of int, shape (n_runs,), optional
        The posterior draw whose policy each run followed (kept as the ``draw``
        coordinate).

    Returns
    -------
    xarray.Dataset
        Dimension ``run`` (``0 .. n_runs - 1``), one float variable per metric,
        coordinate ``draw`` if given. ``attrs["undefined"]`` maps each metric that is NaN
        in some run to ``{run: reason}`` (from the runs that are
        :class:`~pm_birl.experiments.behaviour_metrics.BehaviourMetrics`).

    Raises
    ------
    ParameterError
        For no runs, a run lacking a metric or holding a non-number, or ``draws`` of the
        wrong length or not integers.
    """
    import pandas as pd
    import xarray as xr

    if isinstance(runs, pd.DataFrame):
        rows = [row for _, row in runs.iterrows()]
    elif isinstance(runs, Sequence) and not isinstance(runs, str):
        rows = list(runs)
    else:
        raise ParameterError(
            f"`runs` must be a sequence of metric mappings or a pandas.DataFrame, got "
            f"{type(runs).__name__}"
        )
    if not rows:
        raise ParameterError("`runs` must hold at least one run, got none")
    data = np.empty((len(rows), len(CLOSED_LOOP_METRIC_NAMES)))
    undefined: dict[str, dict[int, str]] = {}
    for i, row in enumerate(rows):
        if not isinstance(row, Mapping | pd.Series):
            raise ParameterError(
                f"`runs[{i}]` must be a mapping of metric names to numbers, got "
                f"{type(row).__name__}"
            )
        missing = [m for m in CLOSED_LOOP_METRIC_NAMES if m not in row]
        if missing:
            raise ParameterError(f"`runs[{i}]` lacks the metrics {missing}")
        for j, m in enumerate(CLOSED_LOOP_METRIC_NAMES):
            v = row[m]
            if not isinstance(v, numbers.Real) or isinstance(v, bool | np.bool_):
                raise ParameterError(f"`runs[{i}]['{m}']` must be a number, got {v!r}")
            data[i, j] = float(v)
        for m, why in getattr(row, "undefined", {}).items():
            undefined.setdefault(m, {})[i] = why
    coords: dict = {"run": np.arange(len(rows))}
    if draws is not None:
        d = np.asarray(draws)
        if d.shape != (len(rows),) or not (d.size == 0 or np.issubdtype(d.dtype, np.integer)):
            raise ParameterError(
                f"`draws` must be an int array of shape (n_runs,) = ({len(rows)},), got "
                f"{draws!r:.80} (shape {d.shape})"
            )
        coords["draw"] = ("run", d.astype(np.int64))
    ds = xr.Dataset(
        {m: ("run", data[:, j]) for j, m in enumerate(CLOSED_LOOP_METRIC_NAMES)}, coords=coords
    )
    ds.attrs["undefined"] = undefined
    return ds


def _quantile(values: np.ndarray, q: float) -> float:
    """numpy's "linear" quantile of sorted-able values, exact where both neighbours are inf."""
    v = np.sort(values)
    h = (v.size - 1) * q
    lo, hi = int(math.floor(h)), int(math.ceil(h))
    if v[lo] == v[hi]:
        return float(v[lo])
    return float(v[lo] + (h - lo) * (v[hi] - v[lo]))


def closed_loop_summary(runs, *, draws=None, interval: float = 0.9):
    """Median and equal-tailed interval of each closed-loop metric, and the success rate.

    Over every run given (of one behaviour: e.g. the policies of many posterior draws,
    each run closed-loop, pooled: the posterior predictive of each metric). A metric that
    is NaN in some runs (``time_to_goal`` of the runs that failed, ``flow_alignment`` of
    those that never entered a flow) is summarised over the runs where it is defined
    (``n_defined``); where it is defined in none, its median and bounds are NaN.

    Parameters
    ----------
    runs : sequence of mapping, pandas.DataFrame or xarray.Dataset
        As for :func:`closed_loop_table`, or its result.
    draws : array_like of int, shape (n_runs,), optional
        As for :func:`closed_loop_table` (not with a Dataset).
    interval : float, default 0.9
        Mass of the interval, in (0, 1): its bounds are the ``(1 -+ interval) / 2``
        quantiles (numpy's linear interpolation).

    Returns
    -------
    xarray.Dataset
        Dimension ``metric`` (:data:`CLOSED_LOOP_METRIC_NAMES`) with variables
        ``median``, ``lower``, ``upper`` (float) and ``n_defined`` (int); scalar
        variables ``success_rate`` (mean of ``success``), ``n_runs`` and, with draws,
        ``n_draws`` (distinct draws). ``attrs``: ``interval`` and ``undefined`` (each
        metric NaN in some run: its reasons, distinct, in run order).

    Raises
    ------
    ParameterError
        For bad ``runs`` or ``draws`` (see :func:`closed_loop_table`) or an ``interval``
        outside (0, 1).
    """
    import xarray as xr

    if not (is_real(interval) and 0.0 < interval < 1.0):
        raise ParameterError(f"`interval` must be a number in (0, 1), got {interval!r}")
    if isinstance(runs, xr.Dataset):
        if draws is not None:
            raise ParameterError(
                "`draws` must not be given with a Dataset of runs: its `draw` coordinate "
                "holds them"
            )
        missing = [m for m in CLOSED_LOOP_METRIC_NAMES if m not in runs]
        if missing or "run" not in runs.dims:
            raise ParameterError(
                f"`runs` Dataset must have dimension 'run' and every metric; it lacks "
                f"{missing or ['the run dimension']}"
            )
        table = runs
    else:
        table = closed_loop_table(runs, draws=draws)
    lo_q, hi_q = (1.0 - interval) / 2.0, (1.0 + interval) / 2.0
    med, lower, upper, n_def = [], [], [], []
    for m in CLOSED_LOOP_METRIC_NAMES:
        v = np.asarray(table[m].values, dtype=np.float64)
        v = v[~np.isnan(v)]
        n_def.append(v.size)
        if v.size == 0:
            med.append(math.nan)
            lower.append(math.nan)
            upper.append(math.nan)
            continue
        med.append(_quantile(v, 0.5))
        lower.append(_quantile(v, lo_q))
        upper.append(_quantile(v, hi_q))
    out = xr.Dataset(
        {
            "median": ("metric", np.array(med)),
            "lower": ("metric", np.array(lower)),
            "upper": ("metric", np.array(upper)),
            "n_defined": ("metric", np.array(n_def, dtype=np.int64)),
            "success_rate": float(np.mean(table["success"].values)),
            "n_runs": int(table.sizes["run"]),
        },
        coords={"metric": list(CLOSED_LOOP_METRIC_NAMES)},
    )
    if "draw" in table.coords:
        out["n_draws"] = int(np.unique(table["draw"].values).size)
    reasons = table.attrs.get("undefined", {})
    out.attrs["interval"] = float(interval)
    out.attrs["undefined"] = {m: list(dict.fromkeys(r.values())) for m, r in reasons.items()}
    return out
