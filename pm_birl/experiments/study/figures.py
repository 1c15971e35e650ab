"""The study's figures and tables, drawn from its results Dataset.

The results Dataset has the study's axes as dims, in card order (``method``,
``n_features``, ``coverage``, ..., ``replicate`` last), and the extra dims ``feature``,
``state`` and ``iteration`` of the per-task vectors (see ``docs/study.md``). Every
function here takes any subset of the axes: an axis the study did not sweep is simply
absent (or a scalar coordinate after ``results.sel(axis=value)``). The figures are:

* :func:`plot_distance`: the survey's figure 1, the distance of the estimate to the true
  reward per iteration, ``n_features`` across, ``coverage`` down (100% at the top), one
  line per method (median over replicates) with a band of quantiles over replicates;
* :func:`plot_reward_heatmaps`: the survey's figure 2, the true reward and each method's
  posterior-mean reward as ``size x size`` heatmaps, one symmetric colour scale per row;
* :func:`plot_nevd_coverage`: normalised EVD against coverage, one panel per
  ``n_features``, one line per method with a band over replicates;

and the tables :func:`time_table` (seconds per configuration and method, the fraction of
runs with R-hat >= 1.01, failed tasks) and :func:`summary_table` (medians and quantiles
over replicates of the centred cosine, the normalised EVD and the final distance).

A task whose ``status`` is not ``"ok"`` (``"failed"`` or ``"missing"``) is left out of
every reduction (its values are masked, whatever they hold), and every figure says in its
titles how many tasks it left out. Figures are made with ``pyplot.figure`` (so that they
show in notebooks) and drawn with the object API; nothing calls ``plt.show``: close them
with ``plt.close(fig)`` in scripts.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import xarray as xr

from pm_birl.errors import ParameterError

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "AXES",
    "NOT_MCMC",
    "plot_distance",
    "plot_reward_heatmaps",
    "plot_nevd_coverage",
    "time_table",
    "summary_table",
]

logger = logging.getLogger(__name__)

#: The axes a study may sweep, in card order (``replicate`` always present and always last).
#: The functions take the Dataset's own dims, in its order, as the axes.
AXES = (
    "method",
    "n_features",
    "coverage",
    "n_trajectories",
    "beta",
    "size",
    "slip",
    "discount",
    "design",
    "preferences",
    "replicate",
)

#: The dims of the per-task vectors, which are not axes of the study.
EXTRA_DIMS = ("feature", "state", "iteration")

#: Methods that do not sample by MCMC: they have no R-hat (its column is NaN for them).
NOT_MCMC = frozenset({"map", "advi", "avril", "trajectory"})

#: A fixed colour per known method, so that a method has its colour in every figure.
_COLOURS = {
    m: f"C{i}"
    for i, m in enumerate(("birl", "policy_walk", "brex", "avril", "trajectory", "map", "advi"))
}

#: The axes that a figure draws as its own panels, lines or replicates.
_DRAWN = ("method", "replicate")


# -- preparing the Dataset ---------------------------------------------------------------


def _prepare(results: xr.Dataset, required: Iterable[str]) -> xr.Dataset:
    """Check the variables and give the Dataset a ``method`` and a ``replicate`` dim."""
    if not isinstance(results, xr.Dataset):
        raise TypeError(
            f"`results` must be the study's xarray.Dataset, got {type(results).__name__}"
        )
    missing = [name for name in ("status", *required) if name not in results.data_vars]
    if missing:
        raise ParameterError(
            f"`results` lacks the variables {missing} of the study's results "
            f"(it has {sorted(str(v) for v in results.data_vars)})"
        )
    for axis, default in (("method", "estimate"), ("replicate", 0)):
        if axis in results.dims:
            continue
        if axis in results.coords:  # a scalar coordinate after results.sel(axis=value)
            results = results.expand_dims(axis)
        else:
            results = results.expand_dims({axis: [default]})
    return results


def _axes(ds: xr.Dataset) -> list[str]:
    """The study's axes of ``ds``: the dims of ``status`` in their (card) order, ``replicate``
    last."""
    dims = [str(d) for d in ds["status"].dims]
    return [*(d for d in dims if d not in EXTRA_DIMS and d != "replicate"), "replicate"]


def _config_axes(ds: xr.Dataset) -> list[str]:
    """The axes of a configuration: every axis but ``method`` and ``replicate``."""
    return [a for a in _axes(ds) if a not in _DRAWN]


def _python(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else value


def _values(ds: xr.Dataset, axis: str) -> list[Any]:
    return [_python(v) for v in np.asarray(ds[axis].values).ravel()]


def _only(ds: xr.Dataset, *, keep: Sequence[str], figure: str) -> xr.Dataset:
    """Drop every configuration axis but ``keep`` that has one value; refuse one with more."""
    for axis in _config_axes(ds):
        if axis in keep:
            continue
        values = _values(ds, axis)
        if len(values) > 1:
            raise ParameterError(
                f"`results` has {len(values)} values on the axis {axis!r} ({values}) and "
                f"{figure} draws only {', '.join(keep)} and method: select one value with "
                f"`results.sel({axis}={values[0]!r})`"
            )
        ds = ds.isel({axis: 0})
    return ds


def _label(axis: str, value: Any) -> str:
    if axis == "coverage":
        return f"coverage {value:.0%}"
    if axis == "n_features":
        return f"K = {value}"
    return f"{axis} = {value}"


def _fixed(ds: xr.Dataset) -> str:
    """The scalar coordinates of the study's axes (what the caller selected), as text."""
    parts = [
        _label(str(name), _python(ds[name].values))
        for name in ds.coords
        if ds[name].ndim == 0 and name not in _DRAWN and name not in EXTRA_DIMS
    ]
    return ", ".join(parts)


def _check_band(band: Sequence[float]) -> tuple[float, float]:
    try:
        lo, hi = (float(q) for q in band)
    except (TypeError, ValueError):
        raise ParameterError(
            f"`band` must be two quantiles (lo, hi) with 0 <= lo < hi <= 1, got {band!r}"
        ) from None
    if not 0.0 <= lo < hi <= 1.0:
        raise ParameterError(
            f"`band` must be two quantiles (lo, hi) with 0 <= lo < hi <= 1, got {band!r}"
        )
    return lo, hi


def _ok(ds: xr.Dataset) -> xr.DataArray:
    return ds["status"] == "ok"


def _skipped_note(skipped: int, total: int) -> str:
    if not skipped:
        return ""
    return f"{skipped} of {total} tasks skipped (failed or missing)"


# -- NaN-aware reductions that never warn ------------------------------------------------


def _quantiles(values: np.ndarray, qs: Sequence[float], *, axis: int = -1) -> np.ndarray:
    """Quantiles over ``axis`` of the finite values; NaN where none is finite.

    Parameters
    ----------
    values : array_like, shape (..., n) with ``n`` along ``axis``
    qs : sequence of float, length Q

    Returns
    -------
    numpy.ndarray, shape (Q, ...)
        The other axes in their order. No all-NaN-slice warning: slices without a finite
        value are never handed to :func:`numpy.nanquantile`.
    """
    x = np.moveaxis(np.asarray(values, dtype=float), axis, -1)
    out = np.full((len(qs), *x.shape[:-1]), np.nan)
    finite = np.isfinite(x)
    has = finite.any(axis=-1)
    if np.any(has):
        rows = np.where(finite[has], x[has], np.nan)
        out[:, has] = np.nanquantile(rows, list(qs), axis=-1)
    return out


def _sum_or_nan(x: np.ndarray, axis: int | tuple[int, ...]) -> np.ndarray:
    finite = np.isfinite(x)
    total = np.where(finite, x, 0.0).sum(axis=axis)
    return np.where(finite.any(axis=axis), total, np.nan)


def _mean_or_nan(x: np.ndarray, axis: int | tuple[int, ...]) -> np.ndarray:
    finite = np.isfinite(x)
    n = finite.sum(axis=axis)
    total = np.where(finite, x, 0.0).sum(axis=axis)
    return np.divide(total, n, out=np.full(np.shape(total), np.nan), where=n > 0)


def _final(distance: xr.DataArray) -> xr.DataArray:
    """The last finite value of each task's distance, shape (axes...); NaN if none."""
    x = distance.transpose(..., "iteration").values.astype(float)
    finite = np.isfinite(x)
    dims = distance.transpose(..., "iteration").dims[:-1]
    if x.shape[-1] == 0:
        vals = np.full(x.shape[:-1], np.nan)
    else:
        last = x.shape[-1] - 1 - np.argmax(finite[..., ::-1], axis=-1)
        vals = np.take_along_axis(x, last[..., None], axis=-1)[..., 0]
        vals = np.where(finite.any(axis=-1), vals, np.nan)
    coords = {k: v for k, v in distance.coords.items() if "iteration" not in v.dims}
    return xr.DataArray(vals, dims=dims, coords=coords)


def _float(da: xr.DataArray, ok: xr.DataArray) -> xr.DataArray:
    """``da`` as floats with every task that is not ok masked to NaN."""
    return da.astype(float).where(ok)


# -- drawing helpers ---------------------------------------------------------------------


def _figure(figsize: tuple[float, float]) -> Figure:
    import matplotlib.pyplot as plt

    return plt.figure(figsize=figsize, layout="constrained")


def _colours(methods: Sequence[Any]) -> dict[Any, str]:
    """A colour per method: the known ones keep theirs, the others take the next free."""
    used = {_COLOURS[m] for m in methods if m in _COLOURS}
    spare = (f"C{i}" for i in itertools.count() if f"C{i}" not in used)
    return {m: _COLOURS[m] if m in _COLOURS else next(spare) for m in methods}


def _legend(fig: Figure, methods: Sequence[Any], colours: dict[Any, str], drawn: set) -> None:
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], color=colours[m], label=str(m) if m in drawn else f"{m} (no run)")
        for m in methods
    ]
    fig.legend(handles=handles, loc="outside right upper", title="method")


def _band_line(
    ax: Axes, x: np.ndarray, q: np.ndarray, *, colour: str, label: str, marker: str | None
) -> None:
    """The median ``q[0]`` as one line and the band ``q[1]..q[2]`` as one fill."""
    ax.plot(x, q[0], color=colour, label=label, marker=marker)
    ax.fill_between(x, q[1], q[2], color=colour, alpha=0.25, linewidth=0)


def _axis_values(ds: xr.Dataset, axis: str, *, descending: bool = False) -> list[Any]:
    """Sorted values of a dim ``axis``, or ``[None]`` when it is not a dim."""
    if axis not in ds.dims:
        return [None]
    return sorted(_values(ds, axis), reverse=descending)


def _cell(ds: xr.Dataset, **where: Any) -> xr.Dataset:
    return ds.sel({k: v for k, v in where.items() if v is not None})


# -- figure 1 ----------------------------------------------------------------------------


def plot_distance(
    results: xr.Dataset,
    *,
    band: tuple[float, float] = (0.1, 0.9),
    logx: bool = False,
    sharey: bool | str = "col",
    figsize: tuple[float, float] | None = None,
) -> Figure:
    """The survey's figure 1: distance to the true reward per iteration.

    ``n_features`` across (ascending, one column), ``coverage`` down (descending: 100% in
    the top row, 25% at the bottom, as the survey's "from bottom to top state coverages
    25%..100%"), one line per method: the median over replicates of ``distance`` at each
    iteration, with a shaded band between the quantiles ``band`` over replicates.

    Parameters
    ----------
    results : xarray.Dataset
        The study's results, with ``status`` (axes) and ``distance`` (axes + ``iteration``,
        NaN after a task's last iteration). ``n_features`` and ``coverage`` may be absent
        (one column, one row). Any other axis must have one value: select it first.
    band : (float, float), default (0.1, 0.9)
        The quantiles over replicates that bound the shaded band, ``0 <= lo < hi <= 1``.
    logx : bool, default False
        A log-scale x axis.
    sharey : bool or {"row", "col", "all", "none"}, default "col"
        Passed to ``Figure.subplots``; by default the panels of one ``n_features`` share
        their y axis.
    figsize : (float, float), optional
        By default 3.4 x 2.5 inches per panel.

    Returns
    -------
    matplotlib.figure.Figure
        ``F x C`` panels (``C`` coverages, rows; ``F`` feature counts, columns), each with
        one line (``ax.get_lines()``) and one band (``ax.collections``) per method with a
        finished task in that panel. The x axis is the iteration counted from 1 (the
        ``iteration`` coordinate + 1), so each method's line is as long as its longest
        task. Panel titles name the configuration and how many of its tasks were skipped;
        the figure's title the selected axes and the skipped tasks of the whole figure.

    Raises
    ------
    ParameterError
        For a ``band`` that is not two increasing quantiles, missing variables, and an
        axis other than method, n_features, coverage and replicate with more than one
        value (the message names the axis and its values: use ``results.sel(axis=value)``).
    """
    lo, hi = _check_band(band)
    ds = _prepare(results, ("distance",))
    ds = _only(ds, keep=("n_features", "coverage"), figure="plot_distance")
    features = _axis_values(ds, "n_features")
    coverages = _axis_values(ds, "coverage", descending=True)
    methods = _values(ds, "method")
    colours = _colours(methods)
    nrows, ncols = len(coverages), len(features)
    fig = _figure(figsize or (3.4 * ncols + 1.6, 2.5 * nrows + 0.9))
    axs = fig.subplots(nrows, ncols, squeeze=False, sharex=True, sharey=sharey)
    ok_all = _ok(ds)
    skipped_all = int((~ok_all).sum())
    drawn: set = set()
    for i, coverage in enumerate(coverages):
        for j, k in enumerate(features):
            ax = axs[i, j]
            cell = _cell(ds, n_features=k, coverage=coverage)
            ok = _ok(cell)
            distance = _float(cell["distance"], ok).transpose("method", "replicate", "iteration")
            x = np.arange(1, distance.sizes["iteration"] + 1)
            for m, method in enumerate(methods):
                q = _quantiles(distance.values[m], (0.5, lo, hi), axis=0)
                finite = np.flatnonzero(np.isfinite(q[0]))
                if finite.size == 0:
                    continue
                end = finite[-1] + 1
                _band_line(
                    ax, x[:end], q[:, :end], colour=colours[method], label=str(method),
                    marker=None,
                )  # fmt: skip
                drawn.add(method)
            where = (("n_features", k), ("coverage", coverage))
            title = ", ".join(_label(a, v) for a, v in where if v is not None)
            skipped = int((~ok).sum())
            if skipped:
                title = f"{title} · {skipped} skipped" if title else f"{skipped} skipped"
            ax.set_title(title, fontsize="medium")
            if logx:
                ax.set_xscale("log")
            if i == nrows - 1:
                ax.set_xlabel("iteration")
            if j == 0:
                ax.set_ylabel("distance to the true reward")
    n_rep = ds.sizes["replicate"]
    head = f"{results.attrs.get('name', 'study')}: distance to the true reward per iteration"
    lines = [head + (f" ({_fixed(ds)})" if _fixed(ds) else "")]
    lines.append(f"median over {n_rep} replicates, band {lo:.0%}..{hi:.0%} quantiles")
    if note := _skipped_note(skipped_all, ok_all.size):
        lines.append(note)
        logger.info("plot_distance: %s", note)
    fig.suptitle("\n".join(lines))
    _legend(fig, methods, colours, drawn)
    return fig


# -- figure 2 ----------------------------------------------------------------------------


def _select(results: xr.Dataset, selection: dict[str, Any]) -> xr.Dataset:
    axes = [str(d) for d in results["status"].dims]
    for axis, value in selection.items():
        if axis not in axes:
            raise ParameterError(f"`{axis}` is not an axis of the study's results (axes: {axes})")
        try:
            results = results.sel({axis: value})
        except KeyError:
            raise ParameterError(
                f"`{axis}` = {value!r} is not among the axis' values {_values(results, axis)}"
            ) from None
    return results


def _grid_side(cell: xr.Dataset, attrs: dict) -> int:
    """The side of the row's grid: its ``size`` coordinate, the ``size`` attribute, or the
    square root of the number of finite true rewards."""
    if "size" in cell.coords and cell["size"].ndim == 0:
        return int(cell["size"].values)
    if "size" in attrs:
        return int(attrs["size"])
    true = cell["reward_true"].transpose(..., "state").values.astype(float)
    n = int(np.isfinite(true.reshape(-1, true.shape[-1])).any(axis=0).sum())
    side = math.isqrt(n)
    if side * side != n or side == 0:
        raise ParameterError(
            f"cannot tell the grid size: `results` has no `size` coordinate or attribute and "
            f"{n} finite state rewards are not a square number"
        )
    return side


def plot_reward_heatmaps(
    results: xr.Dataset,
    *,
    replicate: int = 0,
    max_rows: int = 12,
    cmap: str = "viridis",
    figsize: tuple[float, float] | None = None,
    **selection: Any,
) -> Figure:
    """The survey's figure 2: the true reward and each method's posterior-mean reward.

    One row per configuration (every combination of the values of the axes other than
    method and replicate that remain after ``selection``; by default every
    ``(n_features, coverage)`` pair), one column for the truth and one per method, each a
    ``size x size`` heatmap of the per-state reward (row-major grid states, row 0 at the
    top). All heatmaps of a row share ONE symmetric colour scale ``[-m, m]``, ``m`` the
    largest ``|reward|`` of the row's truth and estimates (0 in the middle of the map), with
    one colorbar: separate scales would make truth and estimate look alike when they span
    -1..1 and -1.6..1.6.

    Parameters
    ----------
    results : xarray.Dataset
        The study's results with ``status`` (axes), ``reward_true`` and ``reward_mean``
        (axes + ``state``, NaN-padded beyond ``size * size``).
    replicate : int, default 0
        The replicate drawn (ignored when ``results`` has no ``replicate`` dim).
    max_rows : int, default 12
        The most configurations drawn; more raise (select some with ``selection``).
    cmap : str, default "viridis"
    figsize : (float, float), optional
        By default 2.2 inches per panel.
    **selection
        ``axis=value`` or ``axis=[values]`` selections of the study's axes, e.g.
        ``n_features=4`` or ``coverage=[0.25, 1.0]`` or ``method=["birl", "avril"]``.

    Returns
    -------
    matplotlib.figure.Figure
        ``rows x (1 + methods)`` panels and one colorbar per row. The truth of a row comes
        from the first method whose task recorded it. A failed or missing task's panel has
        no image but its status as text and in its title; the figure's title counts them.

    Raises
    ------
    ParameterError
        For an unknown selection axis or value, a replicate that is not in the results,
        more than ``max_rows`` configurations, missing variables, and an unknown grid
        size.
    """
    from matplotlib.colors import Normalize

    if not isinstance(max_rows, int) or max_rows < 1:
        raise ParameterError(f"`max_rows` must be an int >= 1, got {max_rows!r}")
    required = ("reward_true", "reward_mean")
    _prepare(results, required)  # the named errors before any selection
    results = _select(results, selection)
    ds = _prepare(results, required)
    if "replicate" in results.dims:
        if replicate not in _values(ds, "replicate"):
            raise ParameterError(
                f"`replicate` = {replicate!r} is not among the replicates "
                f"{_values(ds, 'replicate')}"
            )
        ds = ds.sel(replicate=replicate)
    else:  # one replicate already selected (or none recorded)
        ds = ds.isel(replicate=0)
    replicate = _python(ds["replicate"].values)
    config = _config_axes(ds)
    rows = [
        dict(zip(config, combo, strict=True))
        for combo in itertools.product(*(_values(ds, a) for a in config))
    ]
    if len(rows) > max_rows:
        counts = {a: ds.sizes[a] for a in config}
        raise ParameterError(
            f"{len(rows)} configurations ({counts} values) are more than `max_rows` = "
            f"{max_rows}: select some, e.g. plot_reward_heatmaps(results, "
            f"{config[0]}={_values(ds, config[0])[0]!r})"
        )
    methods = _values(ds, "method")
    ncols = 1 + len(methods)
    fig = _figure(figsize or (2.2 * ncols + 1.2, 2.2 * len(rows) + 0.9))
    axs = fig.subplots(len(rows), ncols, squeeze=False)
    skipped = 0
    for i, row in enumerate(rows):
        cell = ds.sel(row) if row else ds
        side = _grid_side(cell, results.attrs)
        n = side * side
        status = [str(s) for s in cell["status"].transpose("method").values]
        true = cell["reward_true"].transpose("method", "state").values[:, :n].astype(float)
        mean = cell["reward_mean"].transpose("method", "state").values[:, :n].astype(float)
        recorded = [m for m in range(len(methods)) if np.isfinite(true[m]).any()]
        truth = true[recorded[0]] if recorded else np.full(n, np.nan)
        grids = [truth] + [
            mean[m] if status[m] == "ok" else np.full(n, np.nan) for m in range(len(methods))
        ]
        finite = np.concatenate([g[np.isfinite(g)] for g in grids])
        norm = None
        if finite.size:
            top = float(np.abs(finite).max()) or 1.0  # all zero: any scale around 0
            norm = Normalize(-top, top)
        image = None
        for j, grid in enumerate(grids):
            ax = axs[i, j]
            ax.set_xticks([])
            ax.set_yticks([])
            title = "truth" if j == 0 else str(methods[j - 1])
            state = "ok" if j == 0 else status[j - 1]
            if j > 0 and state != "ok":
                skipped += 1
                title = f"{title}: {state}"
            if norm is None or not np.isfinite(grid).any():
                ax.text(0.5, 0.5, state if state != "ok" else "no reward", ha="center",
                        va="center", transform=ax.transAxes)  # fmt: skip
            else:
                im = ax.imshow(
                    grid.reshape(side, side), cmap=cmap, norm=norm, interpolation="nearest"
                )
                if image is None:
                    image = im
            ax.set_title(title, fontsize="medium")
            if j == 0:
                label = ", ".join(_label(a, v) for a, v in row.items())
                ax.set_ylabel(label or "reward")
        if image is not None:
            fig.colorbar(image, ax=list(axs[i, :]), label="reward", shrink=0.9)
    head = f"{results.attrs.get('name', 'study')}: true and posterior-mean reward"
    fixed = _fixed(ds)
    lines = [f"{head}, replicate {replicate}" + (f" ({fixed})" if fixed else "")]
    if note := _skipped_note(skipped, len(rows) * len(methods)):
        lines.append(note)
        logger.info("plot_reward_heatmaps: %s", note)
    fig.suptitle("\n".join(lines))
    return fig


# -- NEVD against coverage ---------------------------------------------------------------


def plot_nevd_coverage(
    results: xr.Dataset,
    *,
    band: tuple[float, float] = (0.1, 0.9),
    sharey: bool | str = True,
    figsize: tuple[float, float] | None = None,
) -> Figure:
    """Normalised expected value difference against state coverage.

    One panel per ``n_features`` (ascending), one line per method: the median over
    replicates of ``nevd`` at each coverage (ascending), with markers, and a band between
    the quantiles ``band`` over replicates.

    Parameters
    ----------
    results : xarray.Dataset
        The study's results with ``status`` and ``nevd`` (axes). ``n_features`` may be
        absent (one panel), so may ``coverage`` (one point per method, at the selected
        coverage if ``results`` has it as a scalar coordinate). Any other axis must have
        one value: select it first.
    band : (float, float), default (0.1, 0.9)
        Quantiles over replicates that bound the band, ``0 <= lo < hi <= 1``.
    sharey : bool or {"row", "col", "all", "none"}, default True
    figsize : (float, float), optional
        By default 3.6 x 3 inches per panel.

    Returns
    -------
    matplotlib.figure.Figure
        ``F`` panels in one row, each with one line (``ax.get_lines()``, x the coverages,
        y the medians) and one band (``ax.collections``) per method with a finished task
        in that panel; titles count the skipped tasks.

    Raises
    ------
    ParameterError
        For a bad ``band``, missing variables, and an axis other than method, n_features,
        coverage and replicate with more than one value (use ``results.sel(axis=value)``).
    """
    from matplotlib.ticker import PercentFormatter

    lo, hi = _check_band(band)
    ds = _prepare(results, ("nevd",))
    ds = _only(ds, keep=("n_features", "coverage"), figure="plot_nevd_coverage")
    features = _axis_values(ds, "n_features")
    if "coverage" in ds.dims:
        ds = ds.sortby("coverage")
        x = np.asarray(_values(ds, "coverage"), dtype=float)
    else:
        value = _python(ds["coverage"].values) if "coverage" in ds.coords else None
        x = np.array([np.nan if value is None else float(value)])
        ds = ds.expand_dims("coverage")
    methods = _values(ds, "method")
    colours = _colours(methods)
    fig = _figure(figsize or (3.6 * len(features) + 1.6, 3.0 + 0.9))
    axs = fig.subplots(1, len(features), squeeze=False, sharey=sharey)[0]
    ok_all = _ok(ds)
    drawn: set = set()
    for j, k in enumerate(features):
        ax = axs[j]
        cell = _cell(ds, n_features=k)
        ok = _ok(cell)
        nevd = _float(cell["nevd"], ok).transpose("method", "coverage", "replicate").values
        xs = x if np.isfinite(x).all() else np.zeros_like(x)
        for m, method in enumerate(methods):
            q = _quantiles(nevd[m], (0.5, lo, hi), axis=-1)
            if not np.isfinite(q[0]).any():
                continue
            _band_line(ax, xs, q, colour=colours[method], label=str(method), marker="o")
            drawn.add(method)
        if np.isfinite(x).all():
            ax.set_xticks(x)
            ax.xaxis.set_major_formatter(PercentFormatter(1.0))
        else:
            ax.set_xticks([0.0], ["(one coverage)"])
        title = _label("n_features", k) if k is not None else ""
        if skipped := int((~ok).sum()):
            title = f"{title} · {skipped} skipped" if title else f"{skipped} skipped"
        ax.set_title(title, fontsize="medium")
        ax.set_xlabel("state coverage")
        if j == 0:
            ax.set_ylabel("normalised EVD")
    head = f"{results.attrs.get('name', 'study')}: normalised EVD against coverage"
    fixed = _fixed(ds)
    lines = [head + (f" ({fixed})" if fixed else "")]
    lines.append(
        f"median over {ds.sizes['replicate']} replicates, band {lo:.0%}..{hi:.0%} quantiles"
    )
    if note := _skipped_note(int((~ok_all).sum()), ok_all.size):
        lines.append(note)
        logger.info("plot_nevd_coverage: %s", note)
    fig.suptitle("\n".join(lines))
    _legend(fig, methods, colours, drawn)
    return fig


# -- tables ------------------------------------------------------------------------------


def _table(reduced: dict[str, xr.DataArray], ds: xr.Dataset) -> pd.DataFrame:
    """One row per (configuration..., method), one column per reduced variable."""
    order = [*_config_axes(ds), "method"]
    table = xr.Dataset(reduced).reset_coords(drop=True).transpose(*order)
    frame = table.to_dataframe(dim_order=order)
    return frame[list(reduced)]


def time_table(results: xr.Dataset, *, r_hat: float = 1.01) -> pd.DataFrame:
    """Time per configuration and method, the fraction of high R-hats and failed tasks.

    Parameters
    ----------
    results : xarray.Dataset
        The study's results with ``status``, ``fit_seconds``, ``compile_seconds``,
        ``seconds``, ``compiled`` and ``r_hat_max`` (axes).
    r_hat : float, default 1.01
        The R-hat at or above which a run counts as not converged.

    Returns
    -------
    pandas.DataFrame
        Indexed by the configuration axes (every axis but method and replicate, card
        order) and ``method``; columns:

        ``tasks``
            replicates of the configuration and method;
        ``failed``, ``missing``
            tasks with that status;
        ``fit_seconds``
            mean fit (sampling or optimisation) seconds per finished task;
        ``compile_seconds``
            compile seconds summed over the tasks (a worker compiles a shape once, so
            this is what the configuration paid for its compilations);
        ``compilations``
            tasks that compiled their model;
        ``seconds``, ``minutes``
            wall seconds of the tasks summed over replicates (the survey's "minutes per
            configuration") and the same in minutes;
        ``r_hat_fraction``
            fraction of the finished runs with a finite ``r_hat_max >= r_hat``; NaN for
            the methods that are not MCMC (:data:`NOT_MCMC`) and where no run has an
            R-hat.

        Sums and means are over the tasks with a finite value; NaN where there is none.
    """
    ds = _prepare(results, ("fit_seconds", "compile_seconds", "seconds", "compiled", "r_hat_max"))
    ok = _ok(ds)
    status = ds["status"]
    rep = "replicate"

    def count(mask: xr.DataArray) -> xr.DataArray:
        return mask.sum(rep).astype(int)

    compiled = ds["compiled"]
    if compiled.dtype.kind == "f":
        compiled = compiled.fillna(0.0) != 0.0
    rhat = _float(ds["r_hat_max"], ok)
    finite = np.isfinite(rhat)
    n_rhat = finite.sum(rep)
    high = (rhat >= r_hat).sum(rep)
    fraction = (high / n_rhat.where(n_rhat > 0)).where(~ds["method"].isin(sorted(NOT_MCMC)))
    seconds = ds["seconds"].astype(float).reduce(_sum_or_nan, dim=rep)
    reduced = {
        "tasks": xr.full_like(status.isel({rep: 0}), ds.sizes[rep], dtype=int),
        "failed": count(status == "failed"),
        "missing": count(status == "missing"),
        "fit_seconds": _float(ds["fit_seconds"], ok).reduce(_mean_or_nan, dim=rep),
        "compile_seconds": ds["compile_seconds"].astype(float).reduce(_sum_or_nan, dim=rep),
        "compilations": count(compiled.astype(bool)),
        "seconds": seconds,
        "minutes": seconds / 60.0,
        "r_hat_fraction": fraction.astype(float),
    }
    return _table(reduced, ds)


def summary_table(results: xr.Dataset, *, band: tuple[float, float] = (0.1, 0.9)) -> pd.DataFrame:
    """Medians and quantiles over replicates of the accuracy of each configuration and method.

    Parameters
    ----------
    results : xarray.Dataset
        The study's results with ``status``, ``centred_cosine``, ``nevd`` (axes) and
        ``distance`` (axes + ``iteration``).
    band : (float, float), default (0.1, 0.9)
        The quantiles reported beside the median, ``0 <= lo < hi <= 1``.

    Returns
    -------
    pandas.DataFrame
        Indexed by the configuration axes and ``method``; columns ``runs`` (finished
        tasks), ``skipped`` (failed or missing), then for each of ``centred_cosine``,
        ``nevd`` and ``final_distance`` (a task's distance at its last iteration) the
        columns ``<name>_median``, ``<name>_q<100 lo>`` and ``<name>_q<100 hi>`` (e.g.
        ``nevd_q10`` and ``nevd_q90``), over the finished tasks; NaN where there is none.
    """
    lo, hi = _check_band(band)
    ds = _prepare(results, ("centred_cosine", "nevd", "distance"))
    ok = _ok(ds)
    metrics = {
        "centred_cosine": _float(ds["centred_cosine"], ok),
        "nevd": _float(ds["nevd"], ok),
        "final_distance": _final(ds["distance"]).where(ok),
    }
    reduced: dict[str, xr.DataArray] = {
        "runs": ok.sum("replicate").astype(int),
        "skipped": (~ok).sum("replicate").astype(int),
    }
    names = ("median", f"q{100 * lo:g}", f"q{100 * hi:g}")
    for name, da in metrics.items():
        da = da.transpose(..., "replicate")
        q = _quantiles(da.values, (0.5, lo, hi), axis=-1)
        template = da.isel(replicate=0, drop=True)
        for stat, values in zip(names, q, strict=True):
            reduced[f"{name}_{stat}"] = template.copy(data=values)
    return _table(reduced, ds)
