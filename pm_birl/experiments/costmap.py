"""Costmaps for motion planners: the learned cost rate over a scene, and ROS map files.

The seed's use of a learned reward is to "generate costmaps for motion planning".
:func:`costmap` renders the cost rate ``-(w . r(pose))`` (reward units per second) of
reward weights ``w`` on a grid of cells over a navigation scene, for a single point or for
posterior draws (then the posterior mean and an upper quantile, so that a planner can be
cautious where the posterior is unsure); :func:`write_ros_map` writes one of its layers as
the YAML + PGM pair that the ROS map servers (``map_server`` of ROS 1, ``nav2_map_server``)
load, and :func:`read_ros_map` reads such a pair back; :func:`plot_costmap` draws a layer
with the scene's people on top.

Conventions
-----------
* Grid: cell ``(j, i)`` (row ``j`` along y, column ``i`` along x) covers
  ``[i r, (i + 1) r] x [j r, (j + 1) r]`` (m), ``r`` the resolution; the coordinates ``x``
  and ``y`` are the cell centres ``(i + 1/2) r``, ``(j + 1/2) r``, increasing (row 0 is the
  bottom, smallest y). ``ceil(width / r)`` columns and ``ceil(height / r)`` rows cover the
  scene's area ``[0, width] x [0, height]``; the origin (the lower-left corner of cell
  ``(0, 0)``) is ``(0, 0)``.
* Lethal cells: a cell whose centre lies outside the area or closer than ``inflation``
  (default: the scene's ``robot_radius``, i.e. outside the scene's free space,
  :meth:`Scene.is_free <pm_birl.worlds.navigation.scene.Scene.is_free>`) to an obstacle
  holds :data:`LETHAL` (``+inf``) in every layer. People are not lethal: the social
  features charge for passing near them, as in the controller graph.
* Headings: see :func:`costmap`.
"""

from __future__ import annotations

import logging
import math
import re
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from pm_birl._validation import (
    as_finite_float_array,
    check_magnitude,
    check_positive,
    check_real,
    is_int,
    is_real,
)
from pm_birl.errors import ParameterError
from pm_birl.worlds.navigation.features import check_feature_names
from pm_birl.worlds.navigation.scene import Scene

__all__ = [
    "LETHAL",
    "HEADING_FEATURES",
    "costmap",
    "write_ros_map",
    "read_ros_map",
    "plot_costmap",
]

logger = logging.getLogger(__name__)

#: The cost of a lethal cell (an obstacle, or outside the area): ``+inf``.
LETHAL = math.inf

#: The features whose rate depends on the robot's heading ``theta``; the others depend on
#: the position only.
HEADING_FEATURES: tuple[str, ...] = ("goal_deviation", "flow_heading", "slipstream")

#: Cells at most (a costmap finer than this is refused before any work: 10^7 cells of
#: float64 layers are 240 MB).
MAX_CELLS = 10_000_000

#: Poses per call of ``Scene.feature_rates``; (cell, draw) costs per block (512 kB, cached).
_POSES_PER_CALL = 1 << 18
_BLOCK = 1 << 16

#: Occupancy levels of finite costs in the ROS files (0 .. 99); 100 is lethal.
_LEVELS = 99

_UNITS = "reward units per second (cost rate -w . r at the cell centre)"


# ------------------------------------------------------------------------- validation
def _check_scene(scene) -> Scene:
    if not isinstance(scene, Scene):
        raise ParameterError(
            f"`scene` must be a pm_birl.worlds.navigation.Scene, got {type(scene).__name__}"
        )
    return scene


def _check_quantile(quantile) -> float:
    if not is_real(quantile) or not 0.0 < float(quantile) < 1.0:
        raise ParameterError(f"`quantile` must be a number in (0, 1), got {quantile!r}")
    return float(quantile)


def _check_weights(weights, names: tuple[str, ...]) -> tuple[np.ndarray, bool]:
    """``weights`` as ``(D, F)`` and whether it was a single point ``(F,)``."""
    w = as_finite_float_array("weights", weights, error=ParameterError)
    k = len(names)
    form = f"({k},) (one point) or (D, {k}) (D draws), one column per feature {list(names)}"
    if w.ndim not in (1, 2) or w.shape[-1] != k or w.shape[0] == 0:
        raise ParameterError(f"`weights` must have shape {form}, got shape {w.shape}")
    check_magnitude("weights", w)
    point = w.ndim == 1
    return np.atleast_2d(w), point


def _check_headings(headings) -> int | str:
    if isinstance(headings, str):
        if headings != "goal":
            raise ParameterError(
                f"`headings` must be an int >= 1 (headings to minimise over) or 'goal', "
                f"got {headings!r}"
            )
        return headings
    if not is_int(headings) or headings < 1:
        raise ParameterError(
            f"`headings` must be an int >= 1 (headings to minimise over) or 'goal', "
            f"got {headings!r}"
        )
    return int(headings)


def _grid(area: tuple[float, float], r: float) -> tuple[np.ndarray, np.ndarray]:
    nx = max(1, math.ceil(area[0] / r - 1e-9))
    ny = max(1, math.ceil(area[1] / r - 1e-9))
    if nx * ny > MAX_CELLS:
        raise ParameterError(
            f"`resolution` = {r!r} m gives {nx} x {ny} = {nx * ny} cells over the area "
            f"{area}; expected at most {MAX_CELLS} cells (a coarser resolution)"
        )
    return (np.arange(nx) + 0.5) * r, (np.arange(ny) + 0.5) * r


# ---------------------------------------------------------------------------- costmap
def costmap(
    scene: Scene,
    weights,
    *,
    resolution: float,
    time: float | None = None,
    quantile: float = 0.95,
    headings: int | str = 16,
    feature_names: tuple[str, ...] | None = None,
    inflation: float | None = None,
) -> xr.Dataset:
    """The learned cost rate over a scene's area, for a planner: mean and upper quantile.

    The cost of a robot in a cell is ``-(w . r(pose))`` per second, with ``r`` the
    feature rates (:meth:`Scene.feature_rates
    <pm_birl.worlds.navigation.scene.Scene.feature_rates>`) of a pose at the cell centre,
    against the people at scene time ``time`` (a moving scene is scored against its crowd
    at that instant, :meth:`Scene.at_time <pm_birl.worlds.navigation.scene.Scene.at_time>`).
    A path's cost is the integral of the rate over the time it takes, as in the controller
    graph's edge features (so a planner that sums cost per metre divides by the speed).

    **Headings.** Three features depend on the robot's heading (:data:`HEADING_FEATURES`:
    ``goal_deviation``, ``flow_heading``, ``slipstream``) and a 2-D map has none. With
    ``headings = H`` (default 16) a cell's cost is the **minimum over headings**: the cost
    of the best way through the cell, which is what a planner that chooses its path (and
    so its heading) can get; it never charges a cell for a heading nobody has to take (a
    flow lane is cheap *along* the flow, a wake *behind* the person). The headings tried
    are ``H`` equally spaced ones, ``-pi + 2 pi k / H``, plus the bearing to the goal,
    each flow's direction and (with ``slipstream``) each person's heading, at which each
    heading feature alone is at its minimum, so the minimum is exact whenever one heading
    feature has weight (and within the ``2 pi / H`` grid otherwise). The minimum is taken
    per weight draw, then the draws are summarised. ``headings = "goal"`` instead scores
    every cell heading straight at the goal (the heading of a robot that does not
    deviate: ``goal_deviation`` is 0 everywhere, a flow against the goal direction is
    costly). The heading-free features are evaluated once per cell.

    Parameters
    ----------
    scene : Scene
    weights : array-like, shape (F,) or (D, F)
        Reward weights: one point, or ``D`` posterior draws; columns in the order of
        ``feature_names``. Finite.
    resolution : float
        Cell size (m), > 0; at most :data:`MAX_CELLS` cells.
    time : float, optional
        Scene time (s) the people are taken at, ``>= scene.time``; ``scene.time`` by
        default. A static scene is the same at every time.
    quantile : float, default 0.95
        In ``(0, 1)``: the level of the layer ``upper`` (the ``quantile`` of the cost over
        the draws).
    headings : int or "goal", default 16
        ``H >= 1`` equally spaced headings (and the special ones above) to minimise the
        heading features over, or ``"goal"``. Irrelevant without heading features.
    feature_names : tuple of str, optional
        The features of the weight columns, each one of ``scene.feature_names``; the
        scene's features not named get weight 0. ``scene.feature_names`` by default.
    inflation : float, optional
        Clearance (m, >= 0) from obstacles below which a cell centre is lethal;
        ``scene.robot_radius`` by default (the scene's free space; 0 marks the obstacles
        themselves, for a planner that inflates by its own footprint).

    Returns
    -------
    xarray.Dataset
        Dims ``("y", "x")`` of sizes ``(ceil(height / r), ceil(width / r))``, coordinates
        the cell centres (m, increasing). Variables: ``mean`` (posterior mean of the cost
        rate), ``upper`` (its ``quantile`` over the draws), both :data:`LETHAL` (``+inf``)
        in lethal cells, and ``lethal`` (bool). ``attrs``: ``units``, ``resolution`` (m),
        ``origin`` (``[x, y]`` of the lower-left corner of cell ``(0, 0)``, m), ``time``
        (s), ``quantile``, ``n_draws`` ``D``, ``point_estimate`` (1 for a single point,
        when ``mean`` and ``upper`` are the same; 0 otherwise), ``headings`` (how heading
        was chosen, in words), ``feature_names``, ``weights`` (the point, or the draws'
        mean), ``inflation`` (m), ``lethal`` (``"inf"``).

    Raises
    ------
    ParameterError
        For a scene that is not a :class:`~pm_birl.worlds.navigation.scene.Scene`, weights
        of the wrong shape or not finite, a non-positive resolution or one giving too many
        cells, a time before the scene's clock, a quantile outside ``(0, 1)``, bad
        ``headings``, unknown or repeated feature names, a negative inflation.

    Examples
    --------
    >>> from pm_birl.worlds.navigation.presets import lobby, reference_weights
    >>> scene = lobby(rng=0)
    >>> w = reference_weights("polite", feature_names=scene.feature_names)
    >>> cm = costmap(scene, w, resolution=0.25)
    >>> cm["mean"].dims
    ('y', 'x')
    """
    scene = _check_scene(scene)
    if feature_names is None:
        names = tuple(scene.feature_names)
    else:
        names = check_feature_names(feature_names, error=ParameterError)
        missing = [n for n in names if n not in scene.feature_names]
        if missing:
            raise ParameterError(
                f"`feature_names` holds {missing}, which the scene does not report; "
                f"expected names from the scene's features {scene.feature_names}"
            )
    w, point = _check_weights(weights, names)
    r = check_positive("resolution", resolution)
    q = _check_quantile(quantile)
    n_head = _check_headings(headings)
    t = scene.time if time is None else check_real("time", time, lower=0.0)
    if scene.moving and t < scene.time:
        raise ParameterError(
            f"`time` = {time!r} is before the scene's clock time = {scene.time}: expected "
            "a time >= scene.time (a crowd is not run backwards)"
        )
    clear = (
        scene.robot_radius if inflation is None else check_real("inflation", inflation, lower=0.0)
    )
    xs, ys = _grid(scene.area, r)
    xx, yy = np.meshgrid(xs, ys)  # (ny, nx)
    xy = np.column_stack([xx.ravel(), yy.ravel()])
    free = scene.is_free(xy, margin=clear - scene.robot_radius)
    snap = scene.at_time(t)

    used = [i for i in range(len(names)) if np.any(w[:, i] != 0.0)] or [0]
    flat = [names[i] for i in used if names[i] not in HEADING_FEATURES]
    turn = [names[i] for i in used if names[i] in HEADING_FEATURES]
    w_flat = w[:, [names.index(n) for n in flat]]
    w_turn = w[:, [names.index(n) for n in turn]]
    thetas = _candidate_headings(snap, n_head, turn)

    cells = xy[free]
    n_free, n_draws = cells.shape[0], w.shape[0]
    mean = np.full(xy.shape[0], LETHAL)
    upper = np.full(xy.shape[0], LETHAL)
    m_free = np.empty(n_free)
    u_free = np.empty(n_free)
    if n_free:
        flat_scene = _with_features(snap, flat)
        turn_scene = _with_features(snap, turn)
        n_h = 1 if turn_scene is None else (1 if n_head == "goal" else thetas.shape[0] + 1)
        chunk = max(1, min(n_free, _POSES_PER_CALL // n_h))
        sub = max(1, _BLOCK // n_draws)  # cells per block of (cells, draws) costs
        neg_flat, neg_turn = -w_flat.T, -w_turn.T  # (Ff, D), (Ft, D)
        for lo in range(0, n_free, chunk):
            c = cells[lo : lo + chunk]
            n = c.shape[0]
            flat_rates = turn_rates = None
            if flat_scene is not None:
                flat_rates = flat_scene.feature_rates(np.column_stack([c, np.zeros(n)]))
            if turn_scene is not None:
                th = _cell_headings(c, snap.goal, n_head, thetas)  # (n, n_h)
                poses = np.column_stack([np.repeat(c, th.shape[1], axis=0), th.reshape(-1)])
                turn_rates = turn_scene.feature_rates(poses).reshape(n, th.shape[1], -1)
            for b in range(0, n, sub):
                cost = np.zeros((min(sub, n - b), n_draws))
                if flat_rates is not None:
                    cost += flat_rates[b : b + sub] @ neg_flat
                if turn_rates is not None:  # the cheapest heading, per draw
                    block = turn_rates[b : b + sub]
                    best = block[:, 0] @ neg_turn
                    for h in range(1, block.shape[1]):
                        np.minimum(best, block[:, h] @ neg_turn, out=best)
                    cost += best
                at = slice(lo + b, lo + b + cost.shape[0])
                m_free[at] = cost.mean(axis=1)
                u_free[at] = cost[:, 0] if n_draws == 1 else np.quantile(cost, q, axis=1)
    mean[free] = m_free
    upper[free] = u_free

    shape = (ys.size, xs.size)
    if not turn:
        how = "no heading feature has weight: heading-free"
    elif n_head == "goal":
        how = "heading toward the goal"
    else:
        how = (
            f"minimum over {n_head} equally spaced headings, the bearing to the goal, the "
            "flow directions"
            + (" and the people's headings" if "slipstream" in turn else "")
            + " (per draw)"
        )
    coords = {
        "y": ("y", ys, {"units": "m", "long_name": "cell centre y"}),
        "x": ("x", xs, {"units": "m", "long_name": "cell centre x"}),
    }
    attrs: dict[str, Any] = {
        "units": _UNITS,
        "resolution": r,
        "origin": [0.0, 0.0],
        "time": float(t),
        "quantile": q,
        "n_draws": int(n_draws),
        "point_estimate": int(point or n_draws == 1),
        "headings": how,
        "feature_names": list(names),
        "weights": [float(v) for v in w.mean(axis=0)],
        "inflation": float(clear),
        "lethal": "inf",
    }
    if point or n_draws == 1:
        attrs["note"] = "one weight point: `upper` equals `mean` (no posterior spread)"
    data = {
        "mean": (("y", "x"), mean.reshape(shape), {"units": _UNITS, "long_name": "mean cost"}),
        "upper": (
            ("y", "x"),
            upper.reshape(shape),
            {"units": _UNITS, "long_name": f"{q:g} quantile of the cost over the draws"},
        ),
        "lethal": (("y", "x"), ~free.reshape(shape), {"long_name": "lethal cell"}),
    }
    logger.debug(
        "costmap: %d x %d cells (%d free), %d draws, headings %s", shape[1], shape[0],
        n_free, n_draws, how,
    )  # fmt: skip
    return xr.Dataset(data, coords=coords, attrs=attrs)


def _with_features(scene: Scene, names: list[str]) -> Scene | None:
    """``scene`` reporting only ``names`` (in that order); None for no names."""
    if not names:
        return None
    if tuple(names) == tuple(scene.feature_names):
        return scene
    import dataclasses

    return dataclasses.replace(scene, feature_names=tuple(names))


def _candidate_headings(scene: Scene, n_head, turn: list[str]) -> np.ndarray:
    """The fixed headings tried in every cell (the goal bearing is added per cell)."""
    if not turn or n_head == "goal":
        return np.zeros(0)
    parts = [-math.pi + 2.0 * math.pi * np.arange(n_head) / n_head]
    if "flow_heading" in turn and scene.flows:
        d = np.array([fl.direction for fl in scene.flows])
        parts.append(np.arctan2(d[:, 1], d[:, 0]))
    if "slipstream" in turn and len(scene.people):
        walking = scene.people.speeds > 0
        parts.append(np.asarray(scene.people.headings)[walking])
    return np.concatenate(parts)


def _cell_headings(cells: np.ndarray, goal: np.ndarray, n_head, fixed: np.ndarray) -> np.ndarray:
    """Headings per cell ``(n, n_h)``: the goal bearing, then the fixed ones."""
    bearing = np.arctan2(goal[1] - cells[:, 1], goal[0] - cells[:, 0])[:, None]
    if n_head == "goal":
        return bearing
    return np.concatenate([bearing, np.broadcast_to(fixed, (cells.shape[0], fixed.size))], 1)


# --------------------------------------------------------------------------- ROS files
def _layer(costmap: xr.Dataset | xr.DataArray, variable: str) -> xr.DataArray:
    if isinstance(costmap, xr.Dataset):
        if not isinstance(variable, str) or variable not in costmap.data_vars:
            raise ParameterError(
                f"`variable` = {variable!r} is not a layer of the costmap; expected one of "
                f"{sorted(str(v) for v in costmap.data_vars)}"
            )
        da = costmap[variable]
        attrs = {**costmap.attrs, **da.attrs}
    elif isinstance(costmap, xr.DataArray):
        da, attrs = costmap, dict(costmap.attrs)
    else:
        raise ParameterError(
            "`costmap` must be the xarray.Dataset of costmap() or one of its DataArrays, "
            f"got {type(costmap).__name__}"
        )
    if da.dims != ("y", "x") or "x" not in da.coords or "y" not in da.coords:
        raise ParameterError(
            f"`costmap` must have dims ('y', 'x') with coordinates x and y (cell centres, "
            f"m), got dims {da.dims}"
        )
    return da.assign_attrs(attrs)


def _spacing(da: xr.DataArray) -> tuple[float, float, float]:
    """Resolution and origin ``(r, x0, y0)`` of a layer, checked against its coordinates."""
    xs = np.asarray(da["x"].values, dtype=np.float64)
    ys = np.asarray(da["y"].values, dtype=np.float64)
    r = da.attrs.get("resolution")
    if r is None:
        steps = np.concatenate([np.diff(xs), np.diff(ys)])
        if steps.size == 0:
            raise ParameterError(
                "`costmap` of one cell needs attrs['resolution'] (m); it has none"
            )
        r = float(steps[0])
    r = check_positive("costmap.attrs['resolution']", r)
    for name, c in (("x", xs), ("y", ys)):
        if c.size > 1 and not np.allclose(np.diff(c), r, rtol=1e-9, atol=1e-9 * r):
            raise ParameterError(
                f"`costmap` coordinate {name} must increase in steps of the resolution "
                f"{r} m, got steps {np.unique(np.diff(c))[:4].tolist()}"
            )
    return r, float(xs[0] - r / 2), float(ys[0] - r / 2)


def _levels(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Occupancy levels: finite costs to ``0 .. 99`` over ``[lo, hi]``, +inf to 100,
    NaN to -1 (unknown)."""
    out = np.full(values.shape, -1, dtype=np.int64)
    fin = np.isfinite(values)
    span = hi - lo
    scaled = np.zeros(values.shape) if span <= 0 else (values - lo) / span * _LEVELS
    out[fin] = np.clip(np.rint(scaled[fin]), 0, _LEVELS).astype(np.int64)
    out[values == np.inf] = 100
    return out


def write_ros_map(
    costmap: xr.Dataset | xr.DataArray,
    path: str | PathLike[str],
    *,
    variable: str = "mean",
    mode: str = "raw",
    cost_range: tuple[float, float] | None = None,
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.196,
) -> tuple[Path, Path]:
    """Write a costmap layer as the YAML + PGM pair that ROS map servers load.

    **Cost to occupancy.** Finite costs ``c`` map linearly onto the occupancy levels
    ``v = rint(99 (c - lo) / (hi - lo))`` in ``0 .. 99`` (clipped; ``[lo, hi]`` is
    ``cost_range``, by default the layer's finite minimum and maximum, so 0 is the
    cheapest cell and 99 the dearest), lethal cells (``+inf``) are 100 and NaN cells
    unknown (-1). ``lo`` and ``hi`` go into the YAML as ``cost_min`` and ``cost_max`` (keys
    the map servers ignore), so :func:`read_ros_map` maps levels back to costs.

    **Levels to pixels** (8-bit grey, binary PGM "P5", row 0 = the top of the map = the
    largest y, as ROS reads images; ``negate: 0``):

    * ``mode="raw"`` (default): pixel = ``v`` (0 .. 100; 255 for unknown). The map servers
      publish the pixel value itself as the ``OccupancyGrid`` value, so the grid holds
      exactly ``v``; nav2's costmap static layer (``trinary_costmap: false``,
      ``lethal_cost_threshold: 100``) turns ``v`` into the costmap cost ``v / 100 * 254``
      and 100 into ``LETHAL_OBSTACLE``.
    * ``mode="scale"``: pixel = ``rint(255 (1 - p))`` with occupancy probability
      ``p = free_thresh + v / 100 (occupied_thresh - free_thresh)``, lethal pixel 0
      (``p = 1 > occupied_thresh``). nav2's map server publishes
      ``rint(100 (p - free_thresh) / (occupied_thresh - free_thresh))``, which is ``v``
      to within one level (the pixel quantisation; ROS 1 publishes ``1 + 98 (p - free) /
      (occ - free)``, the same scale compressed to 1 .. 99). The P5 image has no alpha, so
      NaN cells cannot be written in this mode.

    Parameters
    ----------
    costmap : xarray.Dataset or xarray.DataArray
        :func:`costmap`'s Dataset (the layer ``variable`` is written) or one layer, dims
        ``("y", "x")``, coordinates the cell centres (m) in steps of the resolution.
    path : str or path-like
        The YAML file, ending in ``.yaml`` or ``.yml``; its folder must exist. The PGM goes
        next to it with the suffix ``.pgm``, and the YAML names it relative to its folder.
    variable : str, default "mean"
        The layer of a Dataset: ``"mean"`` or ``"upper"`` of :func:`costmap`.
    mode : {"raw", "scale"}, default "raw"
    cost_range : (float, float), optional
        ``(lo, hi)``, finite, ``lo <= hi``; the layer's finite minimum and maximum by
        default.
    occupied_thresh, free_thresh : float, defaults 0.65 and 0.196
        The YAML's thresholds (ROS's customary values), ``0 <= free_thresh <
        occupied_thresh <= 1``; the pixel mapping of ``mode="scale"`` uses them.

    Returns
    -------
    (pathlib.Path, pathlib.Path)
        The YAML and PGM files written.

    Raises
    ------
    ParameterError
        For a costmap that is not a layer on a ``("y", "x")`` grid, an unknown
        ``variable`` or ``mode``, ``-inf`` costs, NaN in ``mode="scale"``, a bad
        ``cost_range`` or thresholds, a path that does not end in ``.yaml`` or whose folder
        does not exist.

    Notes
    -----
    The YAML holds ``image``, ``mode``, ``resolution`` (m per cell), ``origin`` (``[x, y,
    yaw]`` of the lower-left corner of the lower-left cell, yaw 0), ``negate``,
    ``occupied_thresh`` and ``free_thresh`` (what both map servers read), then
    ``cost_variable``, ``cost_min``, ``cost_max``, ``cost_units``, ``time`` and
    ``quantile`` (pm_birl's, ignored by the servers).
    """
    da = _layer(costmap, variable)
    if mode not in ("raw", "scale"):
        raise ParameterError(f"`mode` must be 'raw' or 'scale', got {mode!r}")
    occ = check_real("occupied_thresh", occupied_thresh, lower=0.0)
    fre = check_real("free_thresh", free_thresh, lower=0.0)
    if not fre < occ <= 1.0:
        raise ParameterError(
            f"`free_thresh` = {free_thresh!r} and `occupied_thresh` = {occupied_thresh!r} "
            "must satisfy 0 <= free_thresh < occupied_thresh <= 1"
        )
    out = Path(path)
    if out.suffix not in (".yaml", ".yml"):
        raise ParameterError(f"`path` = {str(out)!r} must name the YAML file (*.yaml, *.yml)")
    if not out.parent.is_dir():
        raise ParameterError(
            f"cannot write `path` = {str(out)!r}: directory {str(out.parent)!r} does not exist"
        )
    r, x0, y0 = _spacing(da)
    values = np.asarray(da.values, dtype=np.float64)
    if np.any(values == -np.inf):
        raise ParameterError("`costmap` holds -inf costs; expected finite costs or +inf (lethal)")
    if mode == "scale" and np.isnan(values).any():
        raise ParameterError(
            "`costmap` holds NaN cells, which mode='scale' cannot write (a P5 image has no "
            "alpha channel); expected mode='raw' (NaN -> unknown, pixel 255)"
        )
    fin = values[np.isfinite(values)]
    if cost_range is None:
        lo, hi = (float(fin.min()), float(fin.max())) if fin.size else (0.0, 0.0)
    else:
        try:
            lo, hi = (float(v) for v in cost_range)
        except (TypeError, ValueError):
            raise ParameterError(
                f"`cost_range` must be (lo, hi), two finite numbers, got {cost_range!r}"
            ) from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ParameterError(
                f"`cost_range` must be (lo, hi), finite with lo <= hi, got {cost_range!r}"
            )
    level = _levels(values, lo, hi)
    if mode == "raw":
        pixels = np.where(level < 0, 255, level)
    else:
        p = fre + level / 100.0 * (occ - fre)
        pixels = np.where(level == 100, 0, np.rint(255.0 * (1.0 - p)))
    image = pixels.astype(np.uint8)[::-1]  # row 0 = top = largest y
    pgm = out.with_suffix(".pgm")
    name = str(da.name or variable).replace("\n", " ")
    header = f"P5\n# pm_birl costmap: {name}\n{image.shape[1]} {image.shape[0]}\n255\n"
    pgm.write_bytes(header.encode("ascii") + np.ascontiguousarray(image).tobytes())
    lines = [
        f"image: {pgm.name}",
        f"mode: {mode}",
        f"resolution: {r!r}",
        f"origin: [{x0!r}, {y0!r}, 0.0]",
        "negate: 0",
        f"occupied_thresh: {occ!r}",
        f"free_thresh: {fre!r}",
        f"cost_variable: {_yaml_str(str(da.name or variable))}",
        f"cost_min: {lo!r}",
        f"cost_max: {hi!r}",
        f"cost_units: {_yaml_str(str(da.attrs.get('units', _UNITS)))}",
    ]
    for key in ("time", "quantile"):
        if is_real(da.attrs.get(key)):
            lines.append(f"{key}: {float(da.attrs[key])!r}")
    out.write_text("\n".join(lines) + "\n")
    logger.info("wrote %s and %s", out, pgm)
    return out, pgm


def _yaml_str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _parse_yaml(text: str, where: str) -> dict[str, Any]:
    """The flat ``key: value`` YAML of a ROS map (numbers, strings, one list)."""
    out: dict[str, Any] = {}
    for n, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        key, sep, value = line.partition(":")
        if not sep or not key.strip():
            raise ParameterError(f"{where} line {n}: expected `key: value`, got {raw!r}")
        out[key.strip()] = _yaml_value(value.strip(), f"{where} line {n}")
    return out


def _yaml_value(v: str, where: str):
    if v.startswith('"') and v.endswith('"') and len(v) >= 2:
        return re.sub(r"\\(.)", r"\1", v[1:-1])
    if v.startswith("'") and v.endswith("'") and len(v) >= 2:
        return v[1:-1].replace("''", "'")
    if " #" in v:
        v = v.split(" #", 1)[0].strip()
    if v.startswith("["):
        if not v.endswith("]"):
            raise ParameterError(f"{where}: unterminated list {v!r}")
        return [_yaml_value(p.strip(), where) for p in v[1:-1].split(",") if p.strip()]
    try:
        return int(v)
    except ValueError:
        pass
    try:
        return float(v)
    except ValueError:
        return v


def _read_pgm(path: Path) -> np.ndarray:
    data = path.read_bytes()
    tokens: list[bytes] = []
    i = 0
    while len(tokens) < 4:
        while i < len(data) and data[i : i + 1].isspace():
            i += 1
        if i < len(data) and data[i : i + 1] == b"#":
            while i < len(data) and data[i : i + 1] not in (b"\n", b"\r"):
                i += 1
            continue
        j = i
        while j < len(data) and not data[j : j + 1].isspace():
            j += 1
        if j == i:
            break
        tokens.append(data[i:j])
        i = j
    if len(tokens) < 4 or tokens[0] != b"P5":
        raise ParameterError(f"{str(path)!r} is not a binary PGM (P5) image")
    try:
        width, height, maxval = (int(t) for t in tokens[1:])
    except ValueError:
        raise ParameterError(f"{str(path)!r} has a malformed PGM header {tokens}") from None
    if not 0 < maxval < 256:
        raise ParameterError(f"{str(path)!r}: maxval {maxval}; expected an 8-bit PGM (<= 255)")
    body = data[i + 1 : i + 1 + width * height]
    if len(body) != width * height:
        raise ParameterError(
            f"{str(path)!r} holds {len(body)} pixel bytes; expected {width} x {height}"
        )
    pixels = np.frombuffer(body, dtype=np.uint8).reshape(height, width).astype(np.float64)
    return pixels * (255.0 / maxval)


def read_ros_map(yaml_path: str | PathLike[str]) -> xr.DataArray:
    """Read a ROS map (YAML + image) back as a layer on metre coordinates.

    The pixels are turned into the ``OccupancyGrid`` values the map servers publish
    (nav2's rules: ``mode`` ``trinary``, ``scale`` or ``raw``, with ``negate`` and the
    thresholds; -1 unknown); if the YAML has ``cost_min`` and ``cost_max`` (written by
    :func:`write_ros_map`) the levels ``0 .. 99`` become costs again, ``lo + v / 99 (hi -
    lo)``, 100 becomes :data:`LETHAL` and unknown NaN. Exact to the quantisation of
    :func:`write_ros_map`: half a level ``(hi - lo) / 198`` in mode raw, about one level
    in mode scale.

    Parameters
    ----------
    yaml_path : str or path-like
        The map's YAML; its ``image`` (a binary PGM) is read relative to the YAML's folder.

    Returns
    -------
    xarray.DataArray
        Dims ``("y", "x")``, cell centres ``origin + (index + 1/2) resolution`` (m,
        increasing, so row 0 is the bottom of the image); named ``cost_variable`` (or
        ``"occupancy"``); ``attrs``: ``units`` (the costs', or ``"occupancy (0-100, -1
        unknown)"``), ``resolution``, ``origin`` (``[x, y]``), ``mode``, ``cost_min`` and
        ``cost_max`` when present, ``time`` and ``quantile`` when present.

    Raises
    ------
    ParameterError
        For a missing file, a YAML without ``image``, ``resolution`` or ``origin``, a
        non-zero origin yaw, an unknown mode, raw mode with ``negate: 1``, or an image
        that is not a binary 8-bit PGM.
    """
    path = Path(yaml_path)
    if not path.is_file():
        raise ParameterError(f"`yaml_path` = {str(path)!r} is not a file")
    meta = _parse_yaml(path.read_text(), str(path))
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise ParameterError(f"{str(path)!r} lacks the key {key!r} of a ROS map YAML")
    r = check_positive(f"{path.name}: resolution", meta["resolution"])
    origin = meta["origin"]
    if not isinstance(origin, list) or len(origin) != 3 or not all(is_real(v) for v in origin):
        raise ParameterError(f"{str(path)!r}: origin must be [x, y, yaw], got {origin!r}")
    if origin[2] != 0:
        raise ParameterError(
            f"{str(path)!r}: origin yaw = {origin[2]!r}; only axis-aligned maps (yaw 0) "
            "are supported"
        )
    mode = str(meta.get("mode", "trinary"))
    negate = int(meta.get("negate", 0))
    occ_t = float(meta.get("occupied_thresh", 0.65))
    free_t = float(meta.get("free_thresh", 0.196))
    image = Path(str(meta["image"]))
    image = image if image.is_absolute() else path.parent / image
    if not image.is_file():
        raise ParameterError(f"{str(path)!r}: its image {str(image)!r} is not a file")
    pixels = _read_pgm(image)[::-1]  # row 0 = bottom = smallest y
    shade = pixels / 255.0
    occ = shade if negate else 1.0 - shade
    if mode == "raw":
        if negate:
            raise ParameterError(
                f"{str(path)!r}: mode raw with negate 1 (the ROS 1 and nav2 map servers "
                "disagree on it); expected negate 0"
            )
        grid = np.where(pixels <= 100, np.rint(pixels), -1.0)
    elif mode == "scale":
        mid = np.rint((occ - free_t) / (occ_t - free_t) * 100.0)
        grid = np.where(occ > occ_t, 100.0, np.where(occ < free_t, 0.0, mid))
    elif mode == "trinary":
        grid = np.where(occ > occ_t, 100.0, np.where(occ < free_t, 0.0, -1.0))
    else:
        raise ParameterError(f"{str(path)!r}: mode {mode!r}; expected 'trinary', 'scale' or 'raw'")
    ny, nx = grid.shape
    coords = {
        "y": ("y", origin[1] + (np.arange(ny) + 0.5) * r, {"units": "m"}),
        "x": ("x", origin[0] + (np.arange(nx) + 0.5) * r, {"units": "m"}),
    }
    attrs: dict[str, Any] = {"resolution": r, "origin": [float(origin[0]), float(origin[1])]}
    attrs["mode"] = mode
    if is_real(meta.get("cost_min")) and is_real(meta.get("cost_max")):
        lo, hi = float(meta["cost_min"]), float(meta["cost_max"])
        values = np.where(grid < 0, np.nan, lo + np.minimum(grid, _LEVELS) / _LEVELS * (hi - lo))
        values = np.where(grid == 100, LETHAL, values)
        name = str(meta.get("cost_variable", "cost"))
        attrs.update(units=str(meta.get("cost_units", _UNITS)), cost_min=lo, cost_max=hi)
    else:
        values = np.where(grid < 0, np.nan, grid)
        name = "occupancy"
        attrs["units"] = "occupancy (0-100, -1 unknown)"
    for key in ("time", "quantile"):
        if is_real(meta.get(key)):
            attrs[key] = float(meta[key])
    return xr.DataArray(values, dims=("y", "x"), coords=coords, name=name, attrs=attrs)


# --------------------------------------------------------------------------- plotting
def plot_costmap(
    costmap: xr.Dataset | xr.DataArray,
    ax=None,
    *,
    variable: str = "mean",
    scene: Scene | None = None,
    cmap: str = "viridis",
    colorbar: bool = True,
):
    """Draw a costmap layer on metre axes, lethal cells grey, the scene's people on top.

    Parameters
    ----------
    costmap : xarray.Dataset or xarray.DataArray
        As for :func:`write_ros_map`.
    ax : matplotlib.axes.Axes, optional
        Drawn on a new figure when None.
    variable : str, default "mean"
    scene : Scene, optional
        Drawn on top with :func:`~pm_birl.worlds.navigation.plotting.plot_scene` (without
        the personal-space contours), its people at the costmap's ``attrs["time"]``.
    cmap : str, default "viridis"
    colorbar : bool, default True

    Returns
    -------
    matplotlib.axes.Axes
        With the image (``imshow``, ``origin="lower"``, extent the cells' edges in m).
    """
    da = _layer(costmap, variable)
    r, x0, y0 = _spacing(da)
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(7, 6))
    values = np.asarray(da.values, dtype=np.float64)
    shown = np.ma.masked_invalid(values)
    colours = plt.get_cmap(cmap).with_extremes(bad="0.35")
    ny, nx = values.shape
    im = ax.imshow(
        shown, origin="lower", extent=(x0, x0 + nx * r, y0, y0 + ny * r), cmap=colours,
        interpolation="nearest",
    )  # fmt: skip
    if scene is not None:
        from pm_birl.worlds.navigation.plotting import plot_scene

        at = _check_scene(scene)
        t = da.attrs.get("time")
        if at.moving and is_real(t) and t >= at.time:
            at = at.at_time(float(t))
        plot_scene(at, ax, personal_space=False, legend=False)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if colorbar:
        ax.figure.colorbar(im, ax=ax, label="cost rate (1/s)", shrink=0.8)
    return ax
