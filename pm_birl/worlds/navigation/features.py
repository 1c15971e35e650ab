"""Social navigation features of robot poses, after Okal & Arras (ICRA 2016).

Every feature is a *rate*: a function of one robot pose ``(x, y, theta)`` and the people
around it at that instant. :meth:`Scene.path_features
<pm_birl.worlds.navigation.scene.Scene.path_features>` integrates the rates over time
along a path, so a path's feature vector is in "rate units x seconds" and costs grow with
duration. In pm_birl the reward is ``R = w . phi``, so these costs enter with negative
weights (see :func:`pm_birl.worlds.navigation.presets.reference_weights`).

The features, in the order of :data:`FEATURE_NAMES` (formulas in ``docs/navigation.md``):

``relation``
    Relation disturbance, dimensionless in ``[0, 1]``: the largest over related pairs
    ``(a, b)`` of ``4 s (1 - s) exp(-d^2 / (2 sigma_r^2))``, where ``s`` is the position
    of the robot's projection on the segment from ``a`` to ``b`` (0 at ``a``, 1 at
    ``b``; the term is 0 when ``s`` is outside ``(0, 1)``) and ``d`` its distance (m) to
    the line through ``a`` and ``b``. It is 1 at the middle of the segment.
``social``
    Social disturbance, dimensionless in ``[0, 1]``: the largest over people ``i`` of
    ``exp(-(u^2 / (2 sigma_u^2) + v^2 / (2 sigma_side^2)))``, with ``(u, v)`` the robot's
    position in person ``i``'s frame (``u`` along their heading, ``v`` to their left) and
    ``sigma_u = sigma_front (1 + k speed_i)`` in front (``u >= 0``), ``sigma_rear``
    behind. The person whose personal space is most intruded is the "closest" person.
``goal_deviation``
    ``|wrap(theta - atan2(g_y - y, g_x - x))|`` in radians, in ``[0, pi]``; 0 at the goal.
``density``
    The number of people within ``density_radius`` metres of the robot.
``flow_heading``
    ``sum_f [robot in region of flow f] (1 - cos(theta - phi_f))``, with ``phi_f`` the
    direction of flow ``f``; in ``[0, 2]`` per flow, 0 outside every flow region.
``goal_distance``
    ``|g - (x, y)|`` in metres.
``time``
    1 (per second), so that its integral is the duration of the path.
``slipstream``
    Slipstream deficit, dimensionless in ``[0, 1]``: ``1 - max_i wake_i``, where
    ``wake_i = a_i max(0, cos(theta - h_i)) exp(-((u + d_w)^2 / (2 sigma_l^2) + v^2 /
    (2 sigma_w^2)))`` behind person ``i`` (``u < 0``; 0 in front), ``(u, v)`` the robot's
    position in their frame, ``h_i`` their heading and ``a_i = max(0, cos(h_i - bearing
    from x_i to the goal))`` for a walking person (speed > 0; 0 for one standing). It is 0
    in the middle of the wake of someone walking toward the goal, moving their way, and 1
    outside every wake: a *cost* of not slipstreaming, like the other features (a
    slipstreaming behaviour weighs it negatively). Not one of the paper's features, so not
    in :data:`FEATURE_NAMES` (the default of a scene); it is in :data:`ALL_FEATURE_NAMES`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pm_birl._validation import check_positive, check_real
from pm_birl.errors import PMBirlError, WorldError
from pm_birl.worlds.navigation.feature_kernels import rates_kernel, trapezoid

__all__ = [
    "FEATURE_NAMES",
    "ALL_FEATURE_NAMES",
    "FeatureParameters",
    "relation_disturbance",
    "social_disturbance",
    "goal_deviation",
    "crowd_density",
    "flow_heading",
    "goal_distance",
    "slipstream_deficit",
    "check_feature_names",
    "compute_rates",
    "compute_rates_numpy",
    "trapezoid",
]

#: The features of Okal & Arras (plus ``time``), in this canonical order: the default
#: features of a :class:`~pm_birl.worlds.navigation.scene.Scene`.
FEATURE_NAMES: tuple[str, ...] = (
    "relation",
    "social",
    "goal_deviation",
    "density",
    "flow_heading",
    "goal_distance",
    "time",
)
#: Every feature a scene can report: :data:`FEATURE_NAMES` and then ``slipstream`` (ours,
#: for the slipstreaming behaviour; see ``docs/navigation.md``).
ALL_FEATURE_NAMES: tuple[str, ...] = (*FEATURE_NAMES, "slipstream")

_CODES = {name: i for i, name in enumerate(ALL_FEATURE_NAMES)}

#: Units of each feature's rate (the path feature is this times seconds).
FEATURE_UNITS: dict[str, str] = {
    "relation": "1 (in [0, 1])",
    "social": "1 (in [0, 1])",
    "goal_deviation": "rad",
    "density": "people",
    "flow_heading": "1 (in [0, 2] per flow)",
    "goal_distance": "m",
    "time": "1 (s/s)",
    "slipstream": "1 (in [0, 1])",
}


@dataclass(frozen=True)
class FeatureParameters:
    """Shape parameters of the social features.

    Parameters
    ----------
    sigma_front : float, default 1.2
        Personal-space scale (m) in front of a standing person, along their heading.
    sigma_side : float, default 0.8
        Personal-space scale (m) to either side of a person.
    sigma_rear : float, default 0.6
        Personal-space scale (m) behind a person.
    speed_scaling : float, default 0.5
        ``k`` (s/m): the front scale of a person walking at ``speed`` m/s is
        ``sigma_front * (1 + k * speed)``. 0 turns speed scaling off.
    relation_sigma : float, default 0.5
        Distance scale (m) over which relation disturbance decays away from the segment
        joining two related people.
    density_radius : float, default 1.5
        Radius (m) within which people count toward the crowd density.
    wake_distance : float, default 1.5
        ``d_w`` (m): how far behind a walking person the middle of their wake is, along
        their heading.
    wake_length : float, default 0.75
        ``sigma_l`` (m): the wake's scale along the person's heading.
    wake_width : float, default 0.4
        ``sigma_w`` (m): the wake's scale across the person's heading (narrow).
    """

    sigma_front: float = 1.2
    sigma_side: float = 0.8
    sigma_rear: float = 0.6
    speed_scaling: float = 0.5
    relation_sigma: float = 0.5
    density_radius: float = 1.5
    wake_distance: float = 1.5
    wake_length: float = 0.75
    wake_width: float = 0.4

    def __post_init__(self) -> None:
        for name in (
            "sigma_front",
            "sigma_side",
            "sigma_rear",
            "relation_sigma",
            "density_radius",
            "wake_distance",
            "wake_length",
            "wake_width",
        ):
            object.__setattr__(
                self, name, check_positive(name, getattr(self, name), error=WorldError)
            )
        object.__setattr__(
            self,
            "speed_scaling",
            check_real("speed_scaling", self.speed_scaling, lower=0, error=WorldError),
        )


def relation_disturbance(
    xy: np.ndarray, positions: np.ndarray, relations: np.ndarray, *, sigma: float
) -> np.ndarray:
    """Relation disturbance of robot positions.

    Parameters
    ----------
    xy : ndarray, shape (..., T, 2)
        Robot positions (m).
    positions : ndarray, shape (T, P, 2) or (1, P, 2)
        People's positions at each of the ``T`` instants (or one snapshot).
    relations : ndarray of int, shape (R, 2)
        Indices of related people.
    sigma : float
        Decay distance (m) away from the segment.

    Returns
    -------
    ndarray, shape (..., T)
        ``max_r 4 s (1 - s) exp(-d^2 / (2 sigma^2))``, 0 without relations.
    """
    out_shape = xy.shape[:-1]
    if relations.shape[0] == 0:
        return np.zeros(out_shape)
    pa = positions[:, relations[:, 0], :]  # (T|1, R, 2)
    pb = positions[:, relations[:, 1], :]
    e = pb - pa
    length2 = e[..., 0] ** 2 + e[..., 1] ** 2
    ok = length2 > 1e-12
    inv_len2 = np.where(ok, 1.0 / np.where(ok, length2, 1.0), 0.0)
    rel = xy[..., :, None, :] - pa  # (..., T, R, 2)
    s = (rel[..., 0] * e[..., 0] + rel[..., 1] * e[..., 1]) * inv_len2
    cross = rel[..., 0] * e[..., 1] - rel[..., 1] * e[..., 0]
    d2 = cross * cross * inv_len2
    between = np.where((s > 0.0) & (s < 1.0), 4.0 * s * (1.0 - s), 0.0)
    return np.max(between * np.exp(-d2 / (2.0 * sigma * sigma)), axis=-1)


def _in_person_frames(xy, positions, headings) -> tuple[np.ndarray, np.ndarray]:
    """Robot positions ``xy`` (..., T, 2) in each person's frame: ``u`` along their heading,
    ``v`` to their left, each of shape (..., T, P)."""
    d = xy[..., :, None, :] - positions  # (..., T, P, 2)
    c, s = np.cos(headings), np.sin(headings)
    return d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c


def social_disturbance(
    xy: np.ndarray,
    positions: np.ndarray,
    headings: np.ndarray,
    speeds: np.ndarray,
    *,
    params: FeatureParameters,
) -> np.ndarray:
    """Social (personal-space) disturbance of robot positions.

    Parameters
    ----------
    xy : ndarray, shape (..., T, 2)
        Robot positions (m).
    positions, headings, speeds : ndarray, shapes (T, P, 2), (T, P), (T, P) or with T = 1
        People's positions (m), headings (rad) and speeds (m/s).
    params : FeatureParameters
        The personal-space scales.

    Returns
    -------
    ndarray, shape (..., T)
        The largest anisotropic Gaussian intrusion over people, 0 without people.
    """
    out_shape = xy.shape[:-1]
    if positions.shape[1] == 0:
        return np.zeros(out_shape)
    u, v = _in_person_frames(xy, positions, headings)
    front = params.sigma_front * (1.0 + params.speed_scaling * speeds)
    sig_u = np.where(u >= 0.0, front, params.sigma_rear)
    q = 0.5 * ((u / sig_u) ** 2 + (v / params.sigma_side) ** 2)
    return np.exp(-np.min(q, axis=-1))


def goal_deviation(xy: np.ndarray, theta: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """``|wrap(theta - angle to goal)|`` in radians, shape ``xy.shape[:-1]``; 0 at the goal."""
    dx = goal[0] - xy[..., 0]
    dy = goal[1] - xy[..., 1]
    diff = theta - np.arctan2(dy, dx)
    dev = np.abs(np.arctan2(np.sin(diff), np.cos(diff)))
    return np.where(dx * dx + dy * dy > 1e-18, dev, 0.0)


def crowd_density(xy: np.ndarray, positions: np.ndarray, *, radius: float) -> np.ndarray:
    """Number of people within ``radius`` metres, shape ``xy.shape[:-1]`` (float)."""
    if positions.shape[1] == 0:
        return np.zeros(xy.shape[:-1])
    d = xy[..., :, None, :] - positions
    d2 = d[..., 0] ** 2 + d[..., 1] ** 2
    return np.count_nonzero(d2 <= radius * radius, axis=-1).astype(np.float64)


def flow_heading(
    xy: np.ndarray, theta: np.ndarray, regions: np.ndarray, directions: np.ndarray
) -> np.ndarray:
    """Heading against the flows whose region holds the robot.

    Parameters
    ----------
    xy : ndarray, shape (..., T, 2)
    theta : ndarray, shape (..., T)
    regions : ndarray, shape (Fl, 4)
        ``(x_min, y_min, x_max, y_max)`` of each flow's region.
    directions : ndarray, shape (Fl, 2)
        Unit direction of each flow.

    Returns
    -------
    ndarray, shape (..., T)
        ``sum_f [xy in region f] (1 - cos(theta - phi_f))``.
    """
    if regions.shape[0] == 0:
        return np.zeros(xy.shape[:-1])
    x = xy[..., 0, None]
    y = xy[..., 1, None]
    inside = (
        (x >= regions[:, 0]) & (x <= regions[:, 2]) & (y >= regions[:, 1]) & (y <= regions[:, 3])
    )
    cos = np.cos(theta)[..., None] * directions[:, 0] + np.sin(theta)[..., None] * directions[:, 1]
    return np.sum(np.where(inside, 1.0 - cos, 0.0), axis=-1)


def goal_distance(xy: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Euclidean distance (m) to the goal, shape ``xy.shape[:-1]``."""
    return np.hypot(goal[0] - xy[..., 0], goal[1] - xy[..., 1])


def slipstream_deficit(
    xy: np.ndarray,
    theta: np.ndarray,
    positions: np.ndarray,
    headings: np.ndarray,
    speeds: np.ndarray,
    goal: np.ndarray,
    *,
    params: FeatureParameters,
) -> np.ndarray:
    """Slipstream deficit: 1 minus the best wake the robot is in (see the module notes).

    Parameters
    ----------
    xy, theta : ndarray, shapes (..., T, 2) and (..., T)
        Robot positions (m) and headings (rad).
    positions, headings, speeds : ndarray, shapes (T, P, 2), (T, P), (T, P) or with T = 1
        People's positions (m), headings (rad) and speeds (m/s); only people with speed
        > 0 have a wake.
    goal : ndarray, shape (2,)
        The robot's goal: a wake counts by how much its person walks toward it.
    params : FeatureParameters
        ``wake_distance``, ``wake_length``, ``wake_width``.

    Returns
    -------
    ndarray, shape (..., T)
        ``1 - max_i wake_i`` in ``[0, 1]``; 1 without walking people.
    """
    if positions.shape[1] == 0:
        return np.ones(xy.shape[:-1])
    u, v = _in_person_frames(xy, positions, headings)
    gx = goal[0] - positions[..., 0]
    gy = goal[1] - positions[..., 1]
    at_goal = gx * gx + gy * gy <= 1e-18
    toward = np.where(
        (speeds > 0.0) & ~at_goal, np.maximum(0.0, np.cos(headings - np.arctan2(gy, gx))), 0.0
    )
    same_way = np.maximum(0.0, np.cos(theta[..., None] - headings))
    q = 0.5 * (
        ((u + params.wake_distance) / params.wake_length) ** 2 + (v / params.wake_width) ** 2
    )
    wake = np.where(u < 0.0, toward * same_way * np.exp(-q), 0.0)
    return 1.0 - np.max(wake, axis=-1)


def check_feature_names(names, *, error: type[PMBirlError] = WorldError) -> tuple[str, ...]:
    """``names`` as a tuple of distinct names from :data:`ALL_FEATURE_NAMES`.

    Raises
    ------
    error
        For a string or an empty sequence, an unknown name or a repeated one.
    """
    if isinstance(names, str) or not isinstance(names, Sequence) or len(names) == 0:
        raise error(
            f"`feature_names` must be a non-empty tuple of names from {ALL_FEATURE_NAMES}, "
            f"got {names!r}"
        )
    names = tuple(names)
    for nm in names:
        if nm not in ALL_FEATURE_NAMES:
            raise error(
                f"`feature_names` holds unknown feature {nm!r}; expected names from "
                f"{ALL_FEATURE_NAMES}"
            )
    if len(set(names)) != len(names):
        raise error(f"`feature_names` must be distinct, got {names}")
    return names


def compute_rates(
    poses: np.ndarray,
    *,
    names: tuple[str, ...],
    goal: np.ndarray,
    positions: np.ndarray,
    headings: np.ndarray,
    speeds: np.ndarray,
    relations: np.ndarray,
    flow_regions: np.ndarray,
    flow_directions: np.ndarray,
    params: FeatureParameters,
    reference: bool = False,
) -> np.ndarray:
    """Feature rates of robot poses against people that may move with time (numba).

    One compiled pass over poses, people and features; :func:`compute_rates_numpy` is
    the NumPy reference it is tested against.

    Parameters
    ----------
    poses : ndarray, shape (B, T, 3)
        Robot poses ``(x, y, theta)``; instant ``t`` sees the people of row ``t`` of
        ``positions`` (or the single snapshot if it has one row).
    names : tuple of str
        Which features, in which order (a subset of :data:`ALL_FEATURE_NAMES`).
    goal : ndarray, shape (2,)
    positions : ndarray, shape (T, P, 2) or (1, P, 2)
    headings, speeds : ndarray, shape (T, P) or (1, P)
    relations : ndarray of int, shape (R, 2)
    flow_regions : ndarray, shape (Fl, 4)
    flow_directions : ndarray, shape (Fl, 2)
    params : FeatureParameters
    reference : bool, default False
        Evaluate with the NumPy reference (:func:`compute_rates_numpy`) instead.

    Returns
    -------
    ndarray, shape (B, T, F)
        ``F = len(names)``, columns in the order of ``names``.
    """
    if reference:
        people = (positions, headings, speeds, relations, flow_regions, flow_directions)
        return _rates_numpy(poses, names, goal, *people, params)
    codes = np.array([_CODES[n] for n in names], dtype=np.int64)
    f8 = np.float64
    return rates_kernel(
        np.ascontiguousarray(poses, dtype=f8),
        codes,
        np.ascontiguousarray(goal, dtype=f8),
        np.ascontiguousarray(positions, dtype=f8),
        np.ascontiguousarray(headings, dtype=f8),
        np.ascontiguousarray(speeds, dtype=f8),
        np.ascontiguousarray(relations, dtype=np.int64),
        np.ascontiguousarray(flow_regions, dtype=f8),
        np.ascontiguousarray(flow_directions, dtype=f8),
        params.sigma_front,
        params.sigma_side,
        params.sigma_rear,
        params.speed_scaling,
        params.relation_sigma,
        params.density_radius,
        params.wake_distance,
        params.wake_length,
        params.wake_width,
    )


def compute_rates_numpy(poses: np.ndarray, **inputs) -> np.ndarray:
    """NumPy reference of :func:`compute_rates`: the same rates, one feature at a time.

    Takes the keyword arguments of :func:`compute_rates`; ``poses`` may have any leading
    shape ``(..., T, 3)`` and the result is ``(..., T, F)``.
    """
    return compute_rates(poses, **inputs, reference=True)


def _rates_numpy(
    poses,
    names,
    goal,
    positions,
    headings,
    speeds,
    relations,
    flow_regions,
    flow_directions,
    params,
):
    xy = poses[..., :2]
    theta = poses[..., 2]
    cols = []
    for name in names:
        if name == "relation":
            col = relation_disturbance(xy, positions, relations, sigma=params.relation_sigma)
        elif name == "social":
            col = social_disturbance(xy, positions, headings, speeds, params=params)
        elif name == "goal_deviation":
            col = goal_deviation(xy, theta, goal)
        elif name == "density":
            col = crowd_density(xy, positions, radius=params.density_radius)
        elif name == "flow_heading":
            col = flow_heading(xy, theta, flow_regions, flow_directions)
        elif name == "goal_distance":
            col = goal_distance(xy, goal)
        elif name == "time":
            col = np.ones(xy.shape[:-1])
        elif name == "slipstream":
            col = slipstream_deficit(xy, theta, positions, headings, speeds, goal, params=params)
        else:  # validated by Scene; kept for direct callers
            raise WorldError(
                f"`names` holds unknown feature {name!r}; expected {ALL_FEATURE_NAMES}"
            )
        cols.append(col)
    return np.stack(cols, axis=-1)
