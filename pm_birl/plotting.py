"""Matplotlib plots of grid-world rewards, policies, reward posteriors and predictive checks.

Every function draws with the object-oriented Matplotlib API on the given ``ax`` (or on a
new figure when ``ax`` is None), returns the Axes or Figure, and never calls
``plt.show``. Cells are drawn with ``imshow`` conventions: column ``col`` at ``x = col``,
row ``row`` at ``y = row`` with row 0 at the top, so a policy can be drawn over a reward.
The grid plots take only :class:`~pm_birl.worlds.GridWorld` worlds; any other world
raises :class:`TypeError`.

So that the figures do not mislead:

* rewards are drawn on a **symmetric** colour scale ``[-m, m]`` (0 in the middle of the
  colour map), and the truth and the posterior mean of :func:`plot_reward_posterior`
  share **one** scale and one colour bar, with ``m`` the largest ``|reward|`` of both;
* demonstrated cells are outlined (label ``"demonstrated"``) and goals marked "G", both
  with a legend entry;
* axes of actions and features carry their names: the world's action names
  (``GridWorld.ACTIONS``) or the result's ``action`` coordinate, and the ``feature``
  coordinate of the posterior.

Every function that takes a fit result takes a :class:`~pm_birl.fitting.result.FitResult`
(fresh or from :func:`pm_birl.load`), an :class:`xarray.DataTree` or any object with an
``idata`` DataTree (:func:`~pm_birl.fitting.result.as_datatree`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import xarray as xr

from pm_birl._validation import as_finite_float_array, as_index_array
from pm_birl.data.demonstrations import Demonstrations
from pm_birl.errors import ParameterError
from pm_birl.fitting.result import as_datatree
from pm_birl.worlds.grid import GridWorld

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "plot_reward",
    "plot_policy",
    "plot_reward_posterior",
    "plot_weight_posterior",
    "plot_action_rootogram",
]

#: Arrow components (dx, dy) in data coordinates of up, right, down, left.
_ARROWS = np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])

#: Legend labels of the marks on a grid.
GOAL_LABEL = "goal (G)"
DEMONSTRATED_LABEL = "demonstrated"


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

    _, ax = plt.subplots(figsize=figsize, layout="constrained")
    return ax


def _symmetric_norm(*grids: np.ndarray, vlim: float | None = None):
    """One ``Normalize(-m, m)`` with ``m = vlim`` or the largest finite ``|value|``."""
    from matplotlib.colors import Normalize

    if vlim is None:
        finite = np.concatenate([g[np.isfinite(g)].ravel() for g in grids])
        m = float(np.abs(finite).max()) if finite.size else 1.0
    else:
        try:
            m = float(vlim)
        except (TypeError, ValueError):
            m = float("nan")
        if not np.isfinite(m) or m <= 0:
            raise ParameterError(f"`vlim` must be a finite number > 0, got {vlim!r}")
    return Normalize(-m, m) if m > 0 else Normalize(-1.0, 1.0)


def _demonstrated_states(world: GridWorld, demonstrations, tree=None) -> np.ndarray:
    """Sorted unique demonstrated states: from ``demonstrations``, else the result's data.

    ``demonstrations`` is a :class:`~pm_birl.Demonstrations`, an int array of states, or
    False (mark nothing). With None the states are read from the result's
    ``constant_data["demo_state"]`` (every Boltzmann-likelihood fit records it); none are
    marked when there is no result or the result has none.
    """
    if demonstrations is False:
        return np.zeros(0, dtype=np.int64)
    if demonstrations is None:
        if tree is None or "constant_data" not in tree.children:
            return np.zeros(0, dtype=np.int64)
        data = tree["constant_data"]
        if "demo_state" not in data.data_vars:
            return np.zeros(0, dtype=np.int64)
        demonstrations = np.asarray(data["demo_state"].values)
    if isinstance(demonstrations, Demonstrations):
        states = demonstrations.states
    else:
        arr = np.asarray(demonstrations)
        if arr.ndim != 1 or (arr.size and not np.issubdtype(arr.dtype, np.integer)):
            raise ParameterError(
                "`demonstrations` must be pm_birl.Demonstrations, an int array of states of "
                f"shape (N,), False or None, got {arr.dtype} array of shape {arr.shape}"
            )
        states = arr
    states = as_index_array(
        "demonstrations", states, upper=world.n_states, error=ParameterError, what="state"
    )
    return np.unique(states)


def _mark_demonstrated(ax, world: GridWorld, states: np.ndarray, *, color: str = "w") -> None:
    """Outline each demonstrated cell (one PatchCollection labelled ``"demonstrated"``)."""
    if states.size == 0:
        return
    from matplotlib import patheffects
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Rectangle

    rows, cols = np.divmod(states, world.size)
    inset = 0.06
    boxes = [
        Rectangle((c - 0.5 + inset, r - 0.5 + inset), 1 - 2 * inset, 1 - 2 * inset)
        for r, c in zip(rows, cols, strict=True)
    ]
    ax.add_collection(
        PatchCollection(
            boxes,
            facecolor="none",
            edgecolor=color,
            linewidth=1.3,
            linestyle="--",
            label=DEMONSTRATED_LABEL,
            zorder=2.5,
            # white dashes on a dark stroke: visible on every colour of the map
            path_effects=[patheffects.withStroke(linewidth=2.6, foreground="k")],
        )
    )


def _mark_goals(ax, world: GridWorld, *, color: str = "w", boxed: bool = True) -> None:
    bbox = {"boxstyle": "round", "facecolor": "k", "alpha": 0.4, "linewidth": 0}
    for g in world.goals:
        r, c = world.position(int(g))
        ax.text(
            c, r, "G", ha="center", va="center", fontweight="bold", color=color,
            bbox=bbox if boxed else None,
        )  # fmt: skip


def _grid_handles(world: GridWorld, n_demonstrated: int) -> list:
    """Legend proxies: the goal (a "G" marker) and, if any, the demonstrated outline."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = []
    if len(world.goals):
        handles.append(
            Line2D([], [], ls="none", marker="$G$", color="k", markersize=9, label=GOAL_LABEL)
        )
    if n_demonstrated:
        handles.append(
            Patch(facecolor="0.7", edgecolor="k", ls="--", label=f"{DEMONSTRATED_LABEL} state")
        )
    return handles


def _grid_axes(ax, world: GridWorld) -> None:
    n = world.size
    ax.set_xticks(np.arange(n))
    ax.set_yticks(np.arange(n))
    ax.set_xlabel("col")
    ax.set_ylabel("row")


def _draw_grid(ax, world: GridWorld, values: np.ndarray, *, title, cmap, norm, demo_states):
    im = ax.imshow(values, cmap=cmap, norm=norm, origin="upper", interpolation="nearest")
    _mark_goals(ax, world)
    _mark_demonstrated(ax, world, demo_states)
    _grid_axes(ax, world)
    if title is not None:
        ax.set_title(title)
    return im


def plot_reward(
    world: GridWorld,
    w,
    *,
    ax: Axes | None = None,
    title: str | None = None,
    cmap: str = "viridis",
    vlim: float | None = None,
    demonstrations=None,
    legend: bool = True,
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
    vlim : float, optional
        The colour scale is ``[-vlim, vlim]``; the largest ``|reward|`` by default. Give
        several calls the same ``vlim`` to compare their panels (or use
        :func:`plot_reward_posterior`, which shares one scale between truth and estimate).
    demonstrations : Demonstrations or array_like of int, shape (N,), optional
        Demonstrated states, whose cells are outlined.
    legend : bool, default True
        A legend below the axes for the goal and the demonstrated cells.

    Returns
    -------
    matplotlib.axes.Axes
        With one image of shape ``(size, size)`` (``ax.images[0]``, clim ``(-m, m)``), its
        colour bar (label ``"reward"``), goals marked "G", and demonstrated cells outlined
        by a collection labelled ``"demonstrated"``.
    """
    world = _check_grid(world)
    w = as_finite_float_array("w", w, ndim=1, error=ParameterError)
    demo_states = _demonstrated_states(world, demonstrations)
    values = world.reward_grid(w)
    ax = _new_axes(ax)
    norm = _symmetric_norm(values, vlim=vlim)
    im = _draw_grid(ax, world, values, title=title, cmap=cmap, norm=norm, demo_states=demo_states)
    ax.figure.colorbar(im, ax=ax, label="reward", fraction=0.046, pad=0.04)
    if legend and (handles := _grid_handles(world, demo_states.size)):
        ax.legend(
            handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncols=2,
            frameon=False, fontsize="small",
        )  # fmt: skip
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
        With one quiver (``ax.collections``, label ``"policy"``) of one arrow per
        non-goal cell.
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
        label="policy",
    )
    if new or not ax.images:
        ax.set_xlim(-0.5, n - 0.5)
        ax.set_ylim(n - 0.5, -0.5)
        ax.set_aspect("equal")
        _grid_axes(ax, world)
        _mark_goals(ax, world, color=color, boxed=False)
    return ax


# -- posteriors ----------------------------------------------------------------------------


def _is_draws(obj) -> bool:
    # a FitResult is a NamedTuple, so a tuple: look for a result before plain draws
    if isinstance(obj, xr.DataTree) or hasattr(obj, "idata"):
        return False
    return isinstance(obj, np.ndarray | list | tuple | xr.Dataset | xr.DataArray)


def _posterior(result, *, arg: str) -> tuple[Any, xr.DataTree | None]:
    """``(draws source, tree)``: a result's posterior variable and its DataTree, or the
    plain draws (Dataset, DataArray, array) with no tree."""
    if _is_draws(result):
        return result, None
    tree = as_datatree(result, arg=arg)
    if "posterior" not in tree.children:
        raise ParameterError(f"`{arg}` has no 'posterior' group (groups: {sorted(tree.children)})")
    return tree["posterior"].to_dataset(), tree


def _posterior_draws(obj, var_name: str, K: int) -> np.ndarray:
    """Draws of ``w`` as an array of shape ``(n, K)``."""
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
    result,
    *,
    w_true=None,
    demonstrations=None,
    var_name: str = "w",
    cmap: str = "viridis",
    figsize: tuple[float, float] | None = None,
) -> Figure:
    """Panels of the true, posterior-mean and posterior-sd reward on a grid world.

    The reward of each posterior draw ``w_i`` is ``world.reward_grid(w_i)``; the mean and
    standard deviation are taken over these rewards (not over the weights). The truth and
    the mean share one symmetric colour scale ``[-m, m]`` (``m`` the largest ``|reward|``
    of both) and **one** colour bar, so that a mean spanning -1.6..1.6 does not look like
    a truth spanning -1..1; the sd has its own scale from 0.

    Parameters
    ----------
    world : GridWorld
    result : FitResult, xarray.DataTree, xarray.Dataset, xarray.DataArray or ndarray
        A fit result (a :class:`~pm_birl.fitting.result.FitResult`, fresh or loaded, a
        DataTree with group ``"posterior"`` holding ``var_name`` with dims
        ``(chain, draw, feature)``, or an object with such an ``idata``), the posterior
        group as a Dataset, the variable itself, or a plain array of draws of shape
        ``(n, K)``.
    w_true : array_like, shape (K,), optional
        True weights; adds a first panel with the true reward.
    demonstrations : Demonstrations, array_like of int, shape (N,), or False, optional
        Demonstrated states, outlined on every panel. By default read from the result's
        ``constant_data["demo_state"]`` (none for plain draws); False marks none.
    var_name : str, default "w"
        Name of the weight variable in the posterior.
    cmap : str, default "viridis"
        Colour map of the truth and the mean ("magma" for the sd).
    figsize : (float, float), optional
        Figure size; ``(4.0 * n_panels + 1, 4.0)`` by default.

    Returns
    -------
    matplotlib.figure.Figure
        With 2 or 3 panels, each with one image of shape ``(size, size)``; the images of
        truth and mean share one norm and one colour bar (label ``"reward"``), the sd its
        own (label ``"sd of reward"``). A figure legend names the goal and, if any, the
        demonstrated cells.
    """
    world = _check_grid(world)
    source, tree = _posterior(result, arg="result")
    draws = _posterior_draws(source, var_name, world.n_features)
    demo_states = _demonstrated_states(world, demonstrations, tree)
    rewards = world.reward_grid(draws)  # (n, size, size)
    panels = []
    if w_true is not None:
        w_true = as_finite_float_array("w_true", w_true, ndim=1, error=ParameterError)
        panels.append(("true reward", world.reward_grid(w_true)))
    panels.append(("posterior mean reward", rewards.mean(axis=0)))
    sd = rewards.std(axis=0)
    import matplotlib.pyplot as plt
    from matplotlib.colors import Normalize

    n_panels = len(panels) + 1
    if figsize is None:
        figsize = (4.0 * n_panels + 1.0, 4.0)
    fig, axes = plt.subplots(1, n_panels, figsize=figsize, squeeze=False, layout="constrained")
    axes = axes[0]
    norm = _symmetric_norm(*(values for _, values in panels))
    image = None
    for ax, (title, values) in zip(axes, panels, strict=False):
        image = _draw_grid(
            ax, world, values, title=title, cmap=cmap, norm=norm, demo_states=demo_states
        )
    fig.colorbar(image, ax=list(axes[: len(panels)]), label="reward", fraction=0.046, pad=0.04)
    sd_max = float(sd.max())
    sd_image = _draw_grid(
        axes[-1], world, sd, title="posterior sd of reward", cmap="magma",
        norm=Normalize(0.0, sd_max if sd_max > 0 else 1.0), demo_states=demo_states,
    )  # fmt: skip
    fig.colorbar(sd_image, ax=axes[-1], label="sd of reward", fraction=0.046, pad=0.04)
    if handles := _grid_handles(world, demo_states.size):
        fig.legend(handles=handles, loc="outside lower center", ncols=2, frameon=False)
    return fig


def plot_weight_posterior(
    result,
    *,
    w_true=None,
    var_name: str = "w",
    prob: float = 0.9,
    ax: Axes | None = None,
) -> Axes:
    """The posterior of each reward weight: median and central ``prob`` interval, by name.

    Parameters
    ----------
    result : FitResult or xarray.DataTree
        Any fit result (:func:`~pm_birl.fitting.result.as_datatree`) whose posterior has
        ``var_name`` with dims ``(chain, draw, feature)``.
    w_true : array_like, shape (K,), optional
        True weights, drawn as crosses.
    var_name : str, default "w"
    prob : float, default 0.9
        Mass of the central interval, ``0 < prob < 1``.
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib.axes.Axes
        x tick labels are the posterior's ``feature`` coordinate (the feature names), one
        errorbar container labelled ``"posterior median, <prob> interval"`` and, with
        ``w_true``, a line labelled ``"truth"``; a legend with those entries.
    """
    if not isinstance(prob, float | int) or not 0.0 < float(prob) < 1.0:
        raise ParameterError(f"`prob` must be a number with 0 < prob < 1, got {prob!r}")
    tree = as_datatree(result, arg="result")
    if "posterior" not in tree.children:
        raise ParameterError(
            f"`result` has no 'posterior' group (groups: {sorted(tree.children)})"
        )
    post = tree["posterior"].to_dataset()
    if var_name not in post.data_vars:
        raise ParameterError(
            f"the posterior has no variable `var_name` = {var_name!r} "
            f"(variables: {sorted(str(v) for v in post.data_vars)})"
        )
    da = post[var_name]
    other = [d for d in da.dims if d not in ("chain", "draw")]
    if len(other) != 1:
        raise ParameterError(
            f"posterior variable {var_name!r} must have dims (chain, draw, feature), got {da.dims}"
        )
    dim = other[0]
    names = [str(v) for v in (da[dim].values if dim in da.coords else range(da.sizes[dim]))]
    draws = da.stack(sample=("chain", "draw")).transpose("sample", dim).values
    K = len(names)
    lo, med, hi = np.quantile(draws, [(1 - prob) / 2, 0.5, (1 + prob) / 2], axis=0)
    ax = _new_axes(ax, figsize=(max(4.0, 1.0 + 0.9 * K), 3.2))
    x = np.arange(K)
    ax.errorbar(
        x, med, yerr=np.stack([med - lo, hi - med]), fmt="o", capsize=3, color="C0",
        label=f"posterior median, {prob:.0%} interval",
    )  # fmt: skip
    if w_true is not None:
        w_true = as_finite_float_array("w_true", w_true, ndim=1, error=ParameterError)
        if w_true.shape != (K,):
            raise ParameterError(
                f"`w_true` must have shape (K,) = ({K},) (features {names}), got {w_true.shape}"
            )
        ax.plot(x, w_true, "x", color="k", ms=9, ls="none", label="truth")
    ax.axhline(0.0, color="0.6", lw=0.8, zorder=0)
    ax.set_xticks(x, names)
    ax.set_xlabel(dim)
    ax.set_ylabel(var_name)
    ax.legend(fontsize="small")
    return ax


# -- posterior predictive --------------------------------------------------------------------


def _action_names(world, tree: xr.DataTree, n_actions: int) -> list[str]:
    """The world's action names, else the result's ``action`` coordinate, else indices."""
    names = None
    if world is not None:
        names = getattr(world, "action_names", None) or getattr(world, "ACTIONS", None)
    if names is None:
        for group in tree.children.values():
            if "action" in group.coords:
                names = [str(v) for v in group["action"].values]
                break
    if names is None or len(names) != n_actions:
        return [str(a) for a in range(n_actions)]
    return [str(v) for v in names]


def plot_action_rootogram(
    result,
    *,
    world=None,
    var_name: str = "actions",
    prob: float = 0.9,
    ax: Axes | None = None,
) -> Axes:
    """Hanging rootogram of the demonstrated actions against the posterior predictive.

    For each action ``a``: the square root of its expected count under the posterior
    predictive (the mean over draws of ``#{i : a_i = a}``, a point with the central
    ``prob`` interval) and a bar of height ``sqrt(observed count)`` hanging from it, so a
    bar that ends above (below) 0 is an action demonstrated less (more) often than the
    model predicts. The x axis names the actions.

    Parameters
    ----------
    result : FitResult or xarray.DataTree
        Any fit result (:func:`~pm_birl.fitting.result.as_datatree`) with groups
        ``observed_data`` and ``posterior_predictive`` holding ``var_name`` (int actions,
        dims ``(demo,)`` and ``(chain, draw, demo)``), e.g. after
        ``pm.sample_posterior_predictive(tree, model=model, extend_inferencedata=True)``.
    world : world, optional
        Gives the action names (``action_names`` or ``ACTIONS``, as
        :class:`~pm_birl.GridWorld`'s); by default the result's ``action`` coordinate (the
        model's coords), else the indices.
    var_name : str, default "actions"
    prob : float, default 0.9
        Mass of the central predictive interval, ``0 < prob < 1``.
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib.axes.Axes
        One bar per action (``ax.patches``, label ``"observed (hanging)"``), an errorbar
        container labelled ``"posterior predictive"``, x tick labels the action names,
        x label ``"action"``, y label ``"sqrt(count)"``, and a legend.

    Raises
    ------
    ParameterError
        For a result without those groups or variable (the message says how to add the
        posterior predictive), or a bad ``prob``.
    """
    if not isinstance(prob, float | int) or not 0.0 < float(prob) < 1.0:
        raise ParameterError(f"`prob` must be a number with 0 < prob < 1, got {prob!r}")
    tree = as_datatree(result, arg="result")
    for group in ("observed_data", "posterior_predictive"):
        if group not in tree.children or var_name not in tree[group].data_vars:
            raise ParameterError(
                f"`result` has no {group}[{var_name!r}] (groups: {sorted(tree.children)}); "
                "add the posterior predictive with pm.sample_posterior_predictive(idata, "
                "model=model, extend_inferencedata=True)"
            )
    observed = np.asarray(tree["observed_data"][var_name].values).ravel()
    pred = tree["posterior_predictive"][var_name]
    demo_dims = [d for d in pred.dims if d not in ("chain", "draw")]
    predicted = pred.stack(sample=("chain", "draw")).transpose("sample", *demo_dims).values
    predicted = predicted.reshape(predicted.shape[0], -1)
    for name, values in (("observed_data", observed), ("posterior_predictive", predicted)):
        if values.size and not np.issubdtype(values.dtype, np.integer):
            raise ParameterError(
                f"{name}[{var_name!r}] must hold int actions, got dtype {values.dtype}"
            )
    n_actions = None
    if world is not None:
        n_actions = getattr(world, "n_actions", None)
    if n_actions is None:
        n_actions = int(max(observed.max(initial=-1), predicted.max(initial=-1))) + 1
    observed = as_index_array(
        f"observed_data[{var_name!r}]", observed, upper=n_actions, error=ParameterError,
        what="action",
    )  # fmt: skip
    counts = np.stack([np.bincount(row, minlength=n_actions) for row in predicted])
    obs_counts = np.bincount(observed, minlength=n_actions)
    expected = np.sqrt(counts.mean(axis=0))
    lo, hi = np.sqrt(np.quantile(counts, [(1 - prob) / 2, (1 + prob) / 2], axis=0))
    names = _action_names(world, tree, n_actions)
    ax = _new_axes(ax, figsize=(max(4.0, 1.2 * n_actions), 3.2))
    x = np.arange(n_actions)
    root = np.sqrt(obs_counts)
    ax.bar(
        x, root, bottom=expected - root, width=0.6, color="0.75", edgecolor="0.3",
        label="observed (hanging)",
    )  # fmt: skip
    ax.errorbar(
        x, expected, yerr=np.stack([expected - lo, hi - expected]), fmt="o", color="C3",
        capsize=4, label=f"posterior predictive (mean, {prob:.0%} interval)",
    )  # fmt: skip
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xticks(x, names)
    ax.set_xlabel("action")
    ax.set_ylabel("sqrt(count)")
    ax.legend(fontsize="small")
    return ax
