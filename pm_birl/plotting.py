"""Matplotlib plots of grid-world rewards, policies and reward posteriors.

Every function draws with the object-oriented Matplotlib API on the given ``ax`` (or on a
new figure when ``ax`` is None), returns the Axes or Figure, and never calls
``plt.show``. Cells are drawn with ``imshow`` conventions: column ``col`` at ``x = col``,
row ``row`` at ``y = row`` with row 0 at the top, so a policy can be drawn over a reward.
Only :class:`~pm_birl.worlds.GridWorld` worlds can be drawn; any other world raises
:class:`TypeError`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import xarray as xr

from pm_birl._validation import as_finite_float_array, as_index_array
from pm_birl.errors import ParameterError
from pm_birl.worlds.grid import GridWorld

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["plot_reward", "plot_policy", "plot_reward_posterior"]

#: Arrow components (dx, dy) in data coordinates of up, right, down, left.
_ARROWS = np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])


def _check_grid(world) -> GridWorld:
    if not isinstance(world, GridWorld):
        raise TypeError(
            f"`world` must be a GridWorld to be drawn on a grid, got {type(world).__name__}"
        )
    return world


def _new_axes(ax, figsize=None):
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    _, ax = plt.subplots(figsize=figsize)
    return ax


def _draw_grid(ax, world: GridWorld, values: np.ndarray, *, title, cmap, label: str):
    n = world.size
    im = ax.imshow(values, cmap=cmap, origin="upper", interpolation="nearest")
    ax.figure.colorbar(im, ax=ax, label=label, fraction=0.046, pad=0.04)
    _mark_goals(ax, world)
    ax.set_xticks(np.arange(n))
    ax.set_yticks(np.arange(n))
    ax.set_xlabel("col")
    ax.set_ylabel("row")
    if title is not None:
        ax.set_title(title)
    return im


def _mark_goals(ax, world: GridWorld) -> None:
    for g in world.goals:
        r, c = world.position(int(g))
        ax.text(
            c, r, "G", ha="center", va="center", fontweight="bold", color="w",
            bbox={"boxstyle": "round", "facecolor": "k", "alpha": 0.4, "linewidth": 0},
        )  # fmt: skip


def plot_reward(
    world: GridWorld,
    w,
    *,
    ax: Axes | None = None,
    title: str | None = None,
    cmap: str = "viridis",
) -> Axes:
    """Heatmap of the state reward ``features[s] @ w`` of a grid world.

    Parameters
    ----------
    world : GridWorld
    w : array_like, shape (K,)
        Reward weights.
    ax : matplotlib Axes, optional
        Axes to draw on; a new figure by default.
    title : str, optional
    cmap : str, default "viridis"

    Returns
    -------
    matplotlib.axes.Axes
        With one image of shape ``(size, size)`` (``ax.images[0]``), goals marked "G".
    """
    world = _check_grid(world)
    w = as_finite_float_array("w", w, ndim=1, error=ParameterError)
    ax = _new_axes(ax)
    _draw_grid(ax, world, world.reward_grid(w), title=title, cmap=cmap, label="reward")
    return ax


def plot_policy(world: GridWorld, policy, *, ax: Axes | None = None, color: str = "k") -> Axes:
    """Arrows of a policy on a grid world.

    Parameters
    ----------
    world : GridWorld
    policy : array_like
        Deterministic, int array of shape ``(S,)`` of actions (0 up, 1 right, 2 down,
        3 left), or stochastic, shape ``(S, A)``, of which the argmax is drawn.
    ax : matplotlib Axes, optional
        Axes to draw on (for example the one :func:`plot_reward` returned); a new figure
        by default.
    color : str, default "k"

    Returns
    -------
    matplotlib.axes.Axes
        With one quiver (``ax.collections``) of one arrow per non-goal cell.
    """
    world = _check_grid(world)
    S, A = world.n_states, world.n_actions
    arr = np.asarray(policy)
    if arr.ndim == 2:
        probs = as_finite_float_array("policy", arr, ndim=2, error=ParameterError)
        if probs.shape != (S, A):
            raise ParameterError(
                f"a stochastic `policy` must have shape (S, A) = {(S, A)}, got {probs.shape}"
            )
        actions = np.argmax(probs, axis=1)
    elif arr.ndim == 1:
        if arr.shape != (S,) or (arr.size and not np.issubdtype(arr.dtype, np.integer)):
            raise ParameterError(
                f"a deterministic `policy` must be an int array of shape (S,) = ({S},), "
                f"got {arr.dtype} array of shape {arr.shape}"
            )
        actions = as_index_array("policy", arr, upper=A, error=ParameterError, what="action")
    else:
        raise ParameterError(
            f"`policy` must have shape (S,) = ({S},) or (S, A) = {(S, A)}, got {arr.shape}"
        )
    n = world.size
    new = ax is None
    ax = _new_axes(ax)
    live = ~world.mdp.terminal
    rows, cols = np.divmod(np.flatnonzero(live), n)
    uv = _ARROWS[actions[live]]
    ax.quiver(
        cols,
        rows,
        uv[:, 0],
        uv[:, 1],
        angles="xy",
        scale_units="xy",
        scale=1.6,  # arrows of 0.625 cells
        pivot="middle",
        color=color,
    )
    if new or not ax.images:
        ax.set_xlim(-0.5, n - 0.5)
        ax.set_ylim(n - 0.5, -0.5)
        ax.set_aspect("equal")
        ax.set_xticks(np.arange(n))
        ax.set_yticks(np.arange(n))
        ax.set_xlabel("col")
        ax.set_ylabel("row")
        for g in world.goals:
            r, c = world.position(int(g))
            ax.text(c, r, "G", ha="center", va="center", fontweight="bold", color=color)
    return ax


def _posterior_draws(idata_or_draws, var_name: str, K: int) -> np.ndarray:
    """Draws of ``w`` as an array of shape ``(n, K)``."""
    obj = idata_or_draws
    if isinstance(obj, xr.DataTree):
        if "posterior" not in obj.children:
            raise ParameterError(
                f"the DataTree has no 'posterior' group (groups: {sorted(obj.children)})"
            )
        obj = obj["posterior"].to_dataset()
    if isinstance(obj, xr.Dataset):
        if var_name not in obj.data_vars:
            raise ParameterError(
                f"the posterior has no variable `var_name` = {var_name!r} "
                f"(variables: {sorted(str(v) for v in obj.data_vars)})"
            )
        obj = obj[var_name]
    if isinstance(obj, xr.DataArray):
        sample_dims = [d for d in ("chain", "draw") if d in obj.dims]
        other = [d for d in obj.dims if d not in sample_dims]
        if not sample_dims or len(other) != 1:
            raise ParameterError(
                f"posterior variable {var_name!r} must have dims (chain, draw, feature), "
                f"got {obj.dims}"
            )
        obj = obj.stack(sample=sample_dims).transpose("sample", other[0]).values
    draws = as_finite_float_array("draws", obj, ndim=2, error=ParameterError)
    if draws.shape[1] != K or draws.shape[0] == 0:
        raise ParameterError(
            f"posterior draws of `w` must have shape (n, K) with n >= 1 and K = {K}, "
            f"got shape {draws.shape}"
        )
    return draws


def plot_reward_posterior(
    world: GridWorld,
    idata_or_draws,
    *,
    w_true=None,
    var_name: str = "w",
    figsize: tuple[float, float] | None = None,
) -> Figure:
    """Panels of the true, posterior-mean and posterior-sd reward on a grid world.

    The reward of each posterior draw ``w_i`` is ``world.reward_grid(w_i)``; the mean and
    standard deviation are taken over these rewards (not over the weights).

    Parameters
    ----------
    world : GridWorld
    idata_or_draws : xarray.DataTree, xarray.Dataset, xarray.DataArray or ndarray
        A DataTree with group ``"posterior"`` holding ``var_name`` with dims
        ``(chain, draw, feature)`` (as from ``pm.sample``), that group as a Dataset, the
        variable itself, or a plain array of draws of shape ``(n, K)``.
    w_true : array_like, shape (K,), optional
        True weights; adds a first panel with the true reward.
    var_name : str, default "w"
        Name of the weight variable in the posterior.
    figsize : (float, float), optional
        Figure size; ``(4.2 * n_panels, 3.6)`` by default.

    Returns
    -------
    matplotlib.figure.Figure
        With 2 or 3 panels, each with one image of shape ``(size, size)``.
    """
    world = _check_grid(world)
    draws = _posterior_draws(idata_or_draws, var_name, world.n_features)
    rewards = world.reward_grid(draws)  # (n, size, size)
    panels = []
    if w_true is not None:
        w_true = as_finite_float_array("w_true", w_true, ndim=1, error=ParameterError)
        panels.append(("true reward", world.reward_grid(w_true), "viridis", "reward"))
    panels.append(("posterior mean reward", rewards.mean(axis=0), "viridis", "reward"))
    panels.append(("posterior sd of reward", rewards.std(axis=0), "magma", "sd"))
    import matplotlib.pyplot as plt

    if figsize is None:
        figsize = (4.2 * len(panels), 3.6)
    fig, axes = plt.subplots(1, len(panels), figsize=figsize, squeeze=False, layout="constrained")
    for ax, (title, values, cmap, label) in zip(axes[0], panels, strict=True):
        _draw_grid(ax, world, values, title=title, cmap=cmap, label=label)
    return fig
