"""Matplotlib drawing of a navigation :class:`~pm_birl.worlds.navigation.scene.Scene` and of
a :class:`~pm_birl.worlds.navigation.graph.NavigationGraph` built on it.

Every kind of thing drawn has exactly one legend entry, whatever the number drawn:
:data:`LEGEND_LABELS` names them (start, goal, controllers, vertices, pair links,
obstacles, people, personal space, flows, policy). Labels go on the first artist of each
kind only, so a later ``ax.legend()`` (as :meth:`NavigationResult.plot
<pm_birl.experiments.results.NavigationResult.plot>` calls it) lists each once too.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from pm_birl.worlds.navigation.scene import Circle, Scene

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["LEGEND_LABELS", "add_legend", "personal_space_outline", "plot_graph", "plot_scene"]

#: The legend label of each kind of thing drawn, in legend order.
LEGEND_LABELS = {
    "start": "start",
    "goal": "goal",
    "edges": "controllers (edges)",
    "vertices": "vertices",
    "policy": "policy",
    "relations": "pair links",
    "obstacles": "obstacles (pillars, walls)",
    "people": "people",
    "personal_space": "personal space (1 sigma)",
    "flows": "flows",
}


def personal_space_outline(
    position: np.ndarray,
    heading: float,
    speed: float,
    *,
    scene: Scene,
    n: int = 48,
) -> np.ndarray:
    """The 1-sigma contour of a person's personal space (where ``social = exp(-1/2)``).

    Parameters
    ----------
    position : ndarray, shape (2,)
    heading : float
        Radians.
    speed : float
        m/s; scales the front of the region.
    scene : Scene
        Gives the :class:`~pm_birl.worlds.navigation.features.FeatureParameters`.
    n : int, default 48
        Number of vertices.

    Returns
    -------
    ndarray, shape (n, 2)
        Polygon vertices in world coordinates.
    """
    p = scene.feature_params
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    front = p.sigma_front * (1.0 + p.speed_scaling * speed)
    u = np.cos(a) * np.where(np.cos(a) >= 0, front, p.sigma_rear)
    v = np.sin(a) * p.sigma_side
    c, s = np.cos(heading), np.sin(heading)
    return np.stack([position[0] + c * u - s * v, position[1] + s * u + c * v], axis=1)


def _first(label: str, i: int) -> str:
    """``label`` for the first artist of a kind, no legend entry for the others."""
    return label if i == 0 else "_nolegend_"


def add_legend(ax: Axes, **kwargs):
    """One legend entry per label on ``ax``, in :data:`LEGEND_LABELS` order, then the rest.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    **kwargs
        Passed to :meth:`~matplotlib.axes.Axes.legend`; by default the legend sits outside
        the axes, to the right of its top.

    Returns
    -------
    matplotlib.legend.Legend or None
        None when nothing on ``ax`` has a label.
    """
    handles, labels = ax.get_legend_handles_labels()
    unique: dict[str, object] = {}
    for h, label in zip(handles, labels, strict=True):
        unique.setdefault(label, h)
    if not unique:
        return None
    order = list(LEGEND_LABELS.values())
    names = sorted(unique, key=lambda n: order.index(n) if n in order else len(order))
    kwargs = {"loc": "upper left", "bbox_to_anchor": (1.02, 1.0), "fontsize": "small", **kwargs}
    return ax.legend([unique[n] for n in names], names, **kwargs)


def plot_scene(
    scene: Scene,
    ax: Axes | None = None,
    *,
    personal_space: bool = True,
    title: str | None = None,
    legend: bool = True,
) -> Axes:
    """Draw a scene: area, obstacles, flows, people, relations, start and goal.

    People are dots with an arrow along their heading (length proportional to speed,
    a short tick for standing people) and, with ``personal_space``, the 1-sigma contour of
    their personal space. Related people are joined by a dashed line ("pair links").
    Flow regions are shaded with an arrow along the flow. The start is a triangle pointing
    along its heading, the goal a star inside its goal radius.

    Parameters
    ----------
    scene : Scene
    ax : matplotlib.axes.Axes, optional
        Drawn on a new figure when None.
    personal_space : bool, default True
    title : str, optional
    legend : bool, default True
        Add a legend (:func:`add_legend`) with one entry per kind drawn.

    Returns
    -------
    matplotlib.axes.Axes
        x label ``"x (m)"``, y label ``"y (m)"``; the first artist of each kind drawn
        carries its :data:`LEGEND_LABELS` label, the others none.
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"`scene` must be a Scene, got {type(scene).__name__}")
    from matplotlib import patches

    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(6, 6))
    w, h = scene.area
    ax.add_patch(patches.Rectangle((0, 0), w, h, fill=False, edgecolor="black", lw=1.5))
    for i, flow in enumerate(scene.flows):
        r = flow.region
        ax.add_patch(
            patches.Rectangle(
                (r.x_min, r.y_min),
                r.x_max - r.x_min,
                r.y_max - r.y_min,
                facecolor="tab:blue",
                alpha=0.12,
                edgecolor="none",
                label=_first(LEGEND_LABELS["flows"], i),
            )
        )
        centre = np.array([(r.x_min + r.x_max) / 2, (r.y_min + r.y_max) / 2])
        d = flow.direction * 0.3 * min(r.x_max - r.x_min, r.y_max - r.y_min, 3.0)
        ax.annotate(
            "",
            xy=centre + d,
            xytext=centre - d,
            arrowprops={"arrowstyle": "-|>", "color": "tab:blue", "lw": 2},
        )
    for i, ob in enumerate(scene.obstacles):
        label = _first(LEGEND_LABELS["obstacles"], i)
        if isinstance(ob, Circle):
            ax.add_patch(patches.Circle(tuple(ob.center), ob.radius, color="dimgray", label=label))
        else:
            ax.add_patch(
                patches.Rectangle(
                    (ob.x_min, ob.y_min),
                    ob.x_max - ob.x_min,
                    ob.y_max - ob.y_min,
                    color="dimgray",
                    label=label,
                )  # fmt: skip
            )
    people = scene.people
    pos = people.positions
    for i, (a, b) in enumerate(scene.relations):
        ax.plot(
            pos[[a, b], 0], pos[[a, b], 1], ls="--", color="tab:purple", lw=1.5,
            label=_first(LEGEND_LABELS["relations"], i),
        )  # fmt: skip
    if personal_space:
        for i in range(len(people)):
            outline = personal_space_outline(
                pos[i], float(people.headings[i]), float(people.speeds[i]), scene=scene
            )
            ax.add_patch(
                patches.Polygon(
                    outline,
                    closed=True,
                    fill=False,
                    edgecolor="tab:orange",
                    lw=0.8,
                    label=_first(LEGEND_LABELS["personal_space"], i),
                )  # fmt: skip
            )
    if len(people):
        ax.scatter(
            pos[:, 0], pos[:, 1], s=40, color="tab:red", zorder=3, label=LEGEND_LABELS["people"]
        )
        length = np.maximum(people.speeds * 0.6, 0.3)
        ax.quiver(
            pos[:, 0],
            pos[:, 1],
            length * np.cos(people.headings),
            length * np.sin(people.headings),
            angles="xy",
            scale_units="xy",
            scale=1.0,
            color="tab:red",
            width=0.004,
            zorder=3,
        )
    sx, sy, st = scene.start
    ax.scatter(
        [sx], [sy], marker=(3, 0, np.degrees(st) - 90), s=150, color="tab:green", zorder=4,
        label=LEGEND_LABELS["start"],
    )  # fmt: skip
    ax.add_patch(
        patches.Circle(tuple(scene.goal), scene.goal_radius, fill=False, edgecolor="tab:green")
    )
    ax.scatter(
        [scene.goal[0]], [scene.goal[1]], marker="*", s=150, color="tab:green", zorder=4,
        label=LEGEND_LABELS["goal"],
    )  # fmt: skip
    ax.set_xlim(-0.2, w + 0.2)
    ax.set_ylim(-0.2, h + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title is not None:
        ax.set_title(title)
    if legend:
        add_legend(ax)
    return ax


def plot_graph(
    graph,
    ax: Axes | None = None,
    *,
    policy=None,
    title: str | None = None,
    legend: bool = True,
) -> Axes:
    """Draw a navigation graph: its scene, every edge's trajectory, the vertices (with
    headings), start, goal and a policy's nominal path.

    Parameters
    ----------
    graph : NavigationGraph
        A :class:`~pm_birl.worlds.navigation.graph.NavigationGraph`; its ``scene`` is
        drawn by :func:`plot_scene` (without personal spaces) when it is a :class:`Scene`,
        else as its area and goal circle.
    ax : matplotlib.axes.Axes, optional
        Drawn on a new figure when None.
    policy : array_like of int, shape (S,), optional
        Its nominal path from the start vertex is drawn in bold (label ``"policy"``).
    title : str, optional
    legend : bool, default True
        Add a legend (:func:`add_legend`): one entry each for start, goal, controllers,
        vertices and, where drawn, the policy and the scene's pair links, obstacles,
        people and flows. The start is drawn once (the scene's start pose is the start
        vertex).

    Returns
    -------
    matplotlib.axes.Axes
    """
    needed = ("poses", "graph", "scene", "start_vertex", "goal_vertex", "path")
    if not all(hasattr(graph, name) for name in needed):
        raise TypeError(f"`graph` must be a NavigationGraph, got {type(graph).__name__}")
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(6, 6))
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle, Rectangle

    scene = graph.scene
    width, height = (float(v) for v in scene.area)
    P = graph.poses
    if isinstance(scene, Scene):
        plot_scene(scene, ax=ax, personal_space=False, legend=False)
    else:
        ax.add_patch(Rectangle((0, 0), width, height, fill=False, color="k", lw=1))
        goal = P[graph.goal_vertex]
        ax.add_patch(
            Circle(goal[:2], float(scene.goal_radius), color="C2", alpha=0.4, zorder=2,
                   label=LEGEND_LABELS["goal"])
        )  # fmt: skip
        st = P[graph.start_vertex]
        ax.plot(st[0], st[1], "s", color="C3", ms=7, zorder=3, label=LEGEND_LABELS["start"])
    segs = [np.asarray(d["trajectory"])[:, :2] for _, _, d in graph.graph.edges(data=True)]
    ax.add_collection(
        LineCollection(segs, colors="0.6", linewidths=0.4, zorder=1, label=LEGEND_LABELS["edges"])
    )
    live = np.arange(len(P)) != graph.goal_vertex
    ax.quiver(
        P[live, 0], P[live, 1], np.cos(P[live, 2]), np.sin(P[live, 2]),
        angles="xy", scale_units="xy", scale=4.0, width=0.004, color="C0", zorder=2,
    )  # fmt: skip
    ax.plot(
        P[live, 0], P[live, 1], ".", color="C0", ms=3, zorder=2, label=LEGEND_LABELS["vertices"]
    )
    if policy is not None:
        path = graph.path(policy)
        label = LEGEND_LABELS["policy"]
        ax.plot(path[:, 0], path[:, 1], "-", color="C3", lw=2, zorder=3, label=label)
    ax.set_xlim(0, width)
    ax.set_ylim(0, height)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title is not None:
        ax.set_title(title)
    if legend:
        add_legend(ax)
    return ax
