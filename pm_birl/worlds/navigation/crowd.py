"""A vectorised Helbing social-force crowd model for moving scenes.

Each person ``i`` has a position ``x_i``, a velocity ``v_i`` and a desired velocity
``v0_i`` (its walking speed along its heading, or the velocity of the flow it belongs
to). Their acceleration is (Helbing & Molnar 1995; Helbing, Farkas & Vicsek 2000)::

    dv_i/dt = (v0_i - v_i) / tau
              + sum_{j != i, not related} A exp((2 r - d_ij) / B) n_ij w(phi_ij)
              + sum_obstacles A_o exp((r - d_io) / B_o) n_io

with ``d_ij`` the distance between centres, ``n_ij`` the unit vector from ``j`` to
``i``, ``w(phi) = lam + (1 - lam) (1 + cos phi) / 2`` the anisotropy (``phi_ij`` the angle
between ``i``'s direction of motion and ``-n_ij``: people react more to what is in front
of them), ``d_io`` and ``n_io`` the distance to and outward normal of an obstacle. People
in a relation do not repel each other (they keep standing or walking together). The
speed is capped at ``max_speed_factor * |v0_i|`` (Helbing's ``v_max``; a standing person
with ``v0 = 0`` is still allowed ``min_speed_cap`` so that others can push them aside).
Flow members pushed out of their flow's region steer back to it (``lane_gain``).

Integration is semi-implicit Euler with steps of at most ``dt`` seconds. Members of a
flow that leave its region downstream re-enter it upstream (shifted back by the region's
extent along the flow direction), so a flow is a steady stream.

We wrote this model ourselves rather than adopt ``pysocialforce`` (last release 1.1.2,
2020): importing it sets the *root* logger to DEBUG, adds a handler to it and creates a
``file.log`` in the working directory, which a library must not do. ``pyrvo`` (ORCA)
installs, but pulls in a full simulator (``ir-sim``, shapely, loguru, imageio, pyyaml) and
models collision avoidance, not personal-space forces. See ``docs/navigation.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from pm_birl._validation import check_int, check_positive, check_probability, check_real
from pm_birl.errors import WorldError

__all__ = [
    "SocialForceModel",
    "social_force_step",
    "crowd_trajectory",
    "simulate_crowd",
    "exempt_pairs",
    "headings_of",
]


class _Obstacle(Protocol):
    def distance_and_normal(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


@dataclass(frozen=True)
class SocialForceModel:
    """Parameters of the social-force model (SI units).

    Parameters
    ----------
    tau : float, default 0.5
        Relaxation time (s) toward the desired velocity.
    strength : float, default 2.1
        ``A`` (m/s^2), person-person repulsion strength.
    range_ : float, default 0.3
        ``B`` (m), person-person repulsion range.
    anisotropy : float, default 0.35
        ``lam`` in ``[0, 1]``; 1 is isotropic.
    person_radius : float, default 0.3
        ``r`` (m), the radius of a person's body.
    obstacle_strength : float, default 10.0
        ``A_o`` (m/s^2).
    obstacle_range : float, default 0.2
        ``B_o`` (m).
    max_speed_factor : float, default 1.3
        Speed cap as a multiple of the desired speed.
    min_speed_cap : float, default 0.5
        Lowest speed cap (m/s), for people with a small desired speed.
    dt : float, default 0.05
        Largest integration step (s).
    lane_gain : float, default 1.0
        ``k`` (1/s): a flow member outside its flow's region adds ``k (q - x)`` to its
        desired velocity, ``q`` the nearest point of the region, so that pushed-out
        members drift back into their stream.
    """

    tau: float = 0.5
    strength: float = 2.1
    range_: float = 0.3
    anisotropy: float = 0.35
    person_radius: float = 0.3
    obstacle_strength: float = 10.0
    obstacle_range: float = 0.2
    max_speed_factor: float = 1.3
    min_speed_cap: float = 0.5
    dt: float = 0.05
    lane_gain: float = 1.0

    def __post_init__(self) -> None:
        for name in (
            "tau",
            "strength",
            "range_",
            "person_radius",
            "obstacle_strength",
            "obstacle_range",
            "max_speed_factor",
            "min_speed_cap",
            "dt",
            "lane_gain",
        ):
            object.__setattr__(
                self, name, check_positive(name, getattr(self, name), error=WorldError)
            )
        object.__setattr__(
            self, "anisotropy", check_probability("anisotropy", self.anisotropy, error=WorldError)
        )


def social_force_step(
    positions: np.ndarray,
    velocities: np.ndarray,
    desired: np.ndarray,
    *,
    model: SocialForceModel,
    obstacles: Sequence[_Obstacle],
    exempt: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """One semi-implicit Euler step of the social-force model.

    Parameters
    ----------
    positions, velocities, desired : ndarray, shape (P, 2)
        Positions (m), velocities and desired velocities (m/s).
    model : SocialForceModel
    obstacles : sequence of obstacles
        Objects with ``distance_and_normal(xy) -> (d (P,), n (P, 2))``.
    exempt : ndarray of bool, shape (P, P)
        ``exempt[i, j]`` turns off the repulsion between ``i`` and ``j`` (related people,
        and the diagonal).
    dt : float
        Step (s).

    Returns
    -------
    positions, velocities : ndarray, shape (P, 2)
    """
    acc = (desired - velocities) / model.tau
    n_people = positions.shape[0]
    if n_people > 1:
        diff = positions[:, None, :] - positions[None, :, :]  # from j to i
        dist = np.sqrt(np.sum(diff * diff, axis=-1))
        safe = np.where(exempt | (dist < 1e-12), np.inf, dist)
        normal = diff / np.where(np.isfinite(safe), safe, 1.0)[..., None]
        mag = model.strength * np.exp((2.0 * model.person_radius - safe) / model.range_)
        speed = np.sqrt(np.sum(velocities * velocities, axis=-1))
        e = velocities / np.where(speed > 1e-9, speed, 1.0)[:, None]
        cos_phi = -np.sum(e[:, None, :] * normal, axis=-1)
        lam = model.anisotropy
        weight = lam + (1.0 - lam) * 0.5 * (1.0 + cos_phi)
        acc = acc + np.sum((mag * weight)[..., None] * normal, axis=1)
    for obstacle in obstacles:
        d, n = obstacle.distance_and_normal(positions)
        mag = model.obstacle_strength * np.exp((model.person_radius - d) / model.obstacle_range)
        acc = acc + mag[:, None] * n
    vel = velocities + dt * acc
    cap = np.maximum(
        model.max_speed_factor * np.sqrt(np.sum(desired * desired, axis=-1)), model.min_speed_cap
    )
    speed = np.sqrt(np.sum(vel * vel, axis=-1))
    vel = vel * np.where(speed > cap, cap / np.where(speed > 0, speed, 1.0), 1.0)[:, None]
    return positions + dt * vel, vel


def _flow_extents(flow_regions, flow_directions, n_flows):
    extents = []
    for f in range(n_flows):
        r = flow_regions[f]
        corners = np.array([[r[0], r[1]], [r[0], r[3]], [r[2], r[1]], [r[2], r[3]]])
        proj = corners @ flow_directions[f]
        extents.append((float(proj.min()), float(proj.max())))
    return extents


def crowd_trajectory(
    positions: np.ndarray,
    velocities: np.ndarray,
    desired: np.ndarray,
    *,
    step: float,
    n_steps: int,
    model: SocialForceModel,
    obstacles: Sequence[_Obstacle],
    exempt: np.ndarray,
    flow_members: Sequence[np.ndarray] = (),
    flow_regions: np.ndarray | None = None,
    flow_directions: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """States of the crowd at ``n_steps + 1`` instants ``0, step, ..., n_steps * step``.

    Parameters
    ----------
    positions, velocities, desired : ndarray, shape (P, 2)
        Initial positions (m), velocities and desired velocities (m/s).
    step : float
        Integration step (s), > 0.
    n_steps : int
        Number of steps, >= 0.
    model, obstacles, exempt
        As for :func:`social_force_step` (``exempt``: pairs that do not repel each other).
    flow_members : sequence of int arrays
        Indices of the people in each flow; they re-enter their flow region upstream.
    flow_regions : ndarray, shape (Fl, 4), optional
        ``(x_min, y_min, x_max, y_max)`` of each flow.
    flow_directions : ndarray, shape (Fl, 2), optional
        Unit direction of each flow.

    Returns
    -------
    positions, velocities : ndarray, shape (n_steps + 1, P, 2)
        Row 0 is the initial state.
    """
    step = check_real("step", step, lower=0, strict=True, error=WorldError)  # seconds
    n_steps = check_int("n_steps", n_steps, lower=0, error=WorldError)
    n_people = positions.shape[0]
    out_pos = np.empty((n_steps + 1, n_people, 2))
    out_vel = np.empty((n_steps + 1, n_people, 2))
    pos = np.array(positions, dtype=np.float64)
    vel = np.array(velocities, dtype=np.float64)
    out_pos[0], out_vel[0] = pos, vel
    extents = _flow_extents(flow_regions, flow_directions, len(flow_members))
    base = np.array(desired, dtype=np.float64)
    for k in range(1, n_steps + 1):
        if n_people:
            want = base
            if flow_members:
                want = base.copy()
                for f, members in enumerate(flow_members):
                    r = flow_regions[f]
                    x = pos[members]
                    q = np.clip(x, r[:2], r[2:])
                    want[members] += model.lane_gain * (q - x)
            pos, vel = social_force_step(
                pos, vel, want, model=model, obstacles=obstacles, exempt=exempt, dt=step
            )
            for f, members in enumerate(flow_members):
                if members.size == 0:
                    continue
                lo, hi = extents[f]
                past = pos[members] @ flow_directions[f] > hi
                if past.any():
                    pos[members[past]] -= (hi - lo) * flow_directions[f]
        out_pos[k], out_vel[k] = pos, vel
    return out_pos, out_vel


def simulate_crowd(
    positions: np.ndarray,
    velocities: np.ndarray,
    desired: np.ndarray,
    *,
    duration: float,
    model: SocialForceModel,
    **kwargs: Any,
) -> tuple[np.ndarray, np.ndarray]:
    """Run the model for ``duration`` seconds and return the final state.

    The duration is split into ``ceil(duration / model.dt)`` equal steps; ``kwargs`` are
    the other keyword arguments of :func:`crowd_trajectory` (``obstacles``, ``exempt`` and
    the flows).

    Returns
    -------
    positions, velocities : ndarray, shape (P, 2)
    """
    duration = check_real("duration", duration, lower=0, error=WorldError)  # seconds
    if duration == 0:
        return np.array(positions, dtype=np.float64), np.array(velocities, dtype=np.float64)
    n_steps = max(1, math.ceil(duration / model.dt - 1e-9))
    pos, vel = crowd_trajectory(
        positions,
        velocities,
        desired,
        model=model,
        step=duration / n_steps,
        n_steps=n_steps,
        **kwargs,
    )
    return pos[-1], vel[-1]


def exempt_pairs(n_people: int, relations: np.ndarray) -> np.ndarray:
    """Pairs that do not repel each other: everyone with themselves and related people.

    Parameters
    ----------
    n_people : int
    relations : ndarray of int, shape (R, 2)
        Pairs of related people.

    Returns
    -------
    ndarray of bool, shape (P, P)
        Symmetric, True on the diagonal.
    """
    exempt = np.eye(n_people, dtype=bool)
    exempt[relations[:, 0], relations[:, 1]] = True
    exempt[relations[:, 1], relations[:, 0]] = True
    return exempt


def headings_of(velocities: np.ndarray, initial: np.ndarray) -> np.ndarray:
    """The direction each person walks at each instant, kept while they stand still.

    Parameters
    ----------
    velocities : ndarray, shape (T, P, 2)
    initial : ndarray, shape (P,)
        Headings (rad) before the first instant.

    Returns
    -------
    ndarray, shape (T, P)
        ``atan2(v_y, v_x)`` where the speed exceeds 1e-6 m/s, else the previous heading.
    """
    heads = np.empty(velocities.shape[:2])
    prev = initial
    for k, v in enumerate(velocities):
        prev = np.where(np.hypot(v[:, 0], v[:, 1]) > 1e-6, np.arctan2(v[:, 1], v[:, 0]), prev)
        heads[k] = prev
    return heads
