"""Matplotlib drawing of a navigation :class:`~pm_birl.worlds.navigation.scene.Scene`."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from pm_birl.worlds.navigation.scene import Circle, Scene

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["personal_space_outline", "plot_scene"]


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


def plot_scene(
    scene: Scene,
    ax: Axes | None = None,
    *,
    personal_space: bool = True,
    title: str | None = None,
) -> Axes:
    """Draw a scene: area, obstacles, flows, people, relations, start and goal.

    People are dots with an arrow along their heading (length proportional to speed,
    a short tick for standing people) and, with ``personal_space``, the 1-sigma contour of
    their personal space. Related people are joined by a dashed line. Flow regions are
    shaded with an arrow along the flow. The start is a triangle pointing along its
    heading, the goal a star inside its goal radius.

    Parameters
    ----------
    scene : Scene
    ax : matplotlib.axes.Axes, optional
        Drawn on a new figure when None.
    personal_space : bool, default True
    title : str, optional

    Returns
    -------
    matplotlib.axes.Axes
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"`scene` must be a Scene, got {type(scene).__name__}")
    from matplotlib import patches

    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(6, 6))
    w, h = scene.area
    ax.add_patch(patches.Rectangle((0, 0), w, h, fill=False, edgecolor="black", lw=1.5))
    for flow in scene.flows:
        r = flow.region
        ax.add_patch(
            patches.Rectangle(
                (r.x_min, r.y_min),
                r.x_max - r.x_min,
                r.y_max - r.y_min,
                facecolor="tab:blue",
                alpha=0.12,
                edgecolor="none",
                label="flow",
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
    for ob in scene.obstacles:
        if isinstance(ob, Circle):
            ax.add_patch(patches.Circle(tuple(ob.center), ob.radius, color="dimgray"))
        else:
            ax.add_patch(
                patches.Rectangle(
                    (ob.x_min, ob.y_min), ob.x_max - ob.x_min, ob.y_max - ob.y_min, color="dimgray"
                )
            )
    people = scene.people
    pos = people.positions
    for a, b in scene.relations:
        ax.plot(pos[[a, b], 0], pos[[a, b], 1], ls="--", color="tab:purple", lw=1.5)
    if personal_space:
        for i in range(len(people)):
            outline = personal_space_outline(
                pos[i], float(people.headings[i]), float(people.speeds[i]), scene=scene
            )
            ax.add_patch(
                patches.Polygon(outline, closed=True, fill=False, edgecolor="tab:orange", lw=0.8)
            )
    if len(people):
        ax.scatter(pos[:, 0], pos[:, 1], s=40, color="tab:red", zorder=3, label="people")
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
        [sx], [sy], marker=(3, 0, np.degrees(st) - 90), s=150, color="tab:green", label="start"
    )
    ax.add_patch(
        patches.Circle(tuple(scene.goal), scene.goal_radius, fill=False, edgecolor="tab:green")
    )
    ax.scatter(
        [scene.goal[0]], [scene.goal[1]], marker="*", s=150, color="tab:green", label="goal"
    )
    ax.set_xlim(-0.2, w + 0.2)
    ax.set_ylim(-0.2, h + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title is not None:
        ax.set_title(title)
    return ax
