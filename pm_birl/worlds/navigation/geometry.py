"""The shapes and the people of a navigation scene: obstacles, people and flows.

* :class:`Circle` (a pillar) and :class:`Rectangle` (a wall, or a region): static
  obstacles, with signed distances and outward normals;
* :class:`People`: positions, headings and speeds of the people in a scene;
* :class:`Flow`: a stream of people walking one way through a region.

:class:`~pm_birl.worlds.navigation.scene.Scene` puts them together. Conventions: metres,
seconds, angles in radians counter-clockwise from the +x axis; points are rows ``(x, y)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pm_birl._validation import as_finite_float_array, check_real
from pm_birl.errors import WorldError

__all__ = ["Circle", "Rectangle", "People", "Flow"]


def readonly(arr: np.ndarray) -> np.ndarray:
    arr = np.array(arr, copy=True)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Circle:
    """A circular obstacle (a pillar).

    Parameters
    ----------
    center : array-like, shape (2,)
        ``(x, y)`` in metres.
    radius : float
        Metres, > 0.
    """

    center: np.ndarray
    radius: float

    def __post_init__(self) -> None:
        c = as_finite_float_array("center", self.center, ndim=1, error=WorldError)
        if c.shape != (2,):
            raise WorldError(f"`center` must have shape (2,) (x, y), got {c.shape}")
        object.__setattr__(self, "center", readonly(c))
        object.__setattr__(
            self,
            "radius",
            check_real("radius", self.radius, lower=0, strict=True, error=WorldError),
        )

    def distance_and_normal(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance (m, negative inside) and outward unit normal.

        Parameters
        ----------
        xy : ndarray, shape (N, 2)

        Returns
        -------
        distance : ndarray, shape (N,)
        normal : ndarray, shape (N, 2)
        """
        d = xy - self.center
        r = np.sqrt(np.sum(d * d, axis=-1))
        safe = np.where(r > 1e-12, r, 1.0)
        normal = np.where((r > 1e-12)[:, None], d / safe[:, None], np.array([1.0, 0.0]))
        return r - self.radius, normal

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """Signed distance (m, negative inside), shape ``(N,)`` for ``xy`` of shape (N, 2)."""
        d = xy - self.center
        return np.sqrt(np.sum(d * d, axis=-1)) - self.radius


@dataclass(frozen=True, eq=False)
class Rectangle:
    """An axis-aligned rectangle ``[x_min, x_max] x [y_min, y_max]`` (a wall, or a region).

    Parameters
    ----------
    x_min, y_min, x_max, y_max : float
        Metres, with ``x_min < x_max`` and ``y_min < y_max``.
    """

    x_min: float
    y_min: float
    x_max: float
    y_max: float

    def __post_init__(self) -> None:
        for name in ("x_min", "y_min", "x_max", "y_max"):
            object.__setattr__(self, name, check_real(name, getattr(self, name), error=WorldError))
        if not (self.x_min < self.x_max and self.y_min < self.y_max):
            raise WorldError(
                "a Rectangle needs x_min < x_max and y_min < y_max, got "
                f"x_min={self.x_min}, x_max={self.x_max}, y_min={self.y_min}, y_max={self.y_max}"
            )

    @property
    def bounds(self) -> np.ndarray:
        """``(x_min, y_min, x_max, y_max)``, shape (4,)."""
        return np.array([self.x_min, self.y_min, self.x_max, self.y_max])

    @property
    def area(self) -> float:
        """Area in square metres."""
        return (self.x_max - self.x_min) * (self.y_max - self.y_min)

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """Whether each point of ``xy`` (N, 2) lies in the closed rectangle, shape (N,)."""
        x, y = xy[..., 0], xy[..., 1]
        return (x >= self.x_min) & (x <= self.x_max) & (y >= self.y_min) & (y <= self.y_max)

    def distance_and_normal(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance (m, negative inside) and outward unit normal, shapes (N,), (N, 2)."""
        centre = np.array([0.5 * (self.x_min + self.x_max), 0.5 * (self.y_min + self.y_max)])
        half = np.array([0.5 * (self.x_max - self.x_min), 0.5 * (self.y_max - self.y_min)])
        rel = xy - centre
        q = np.abs(rel) - half
        outside = np.maximum(q, 0.0)
        out_len = np.sqrt(np.sum(outside * outside, axis=-1))
        inside = np.minimum(np.max(q, axis=-1), 0.0)
        sign = np.where(rel >= 0, 1.0, -1.0)
        out_normal = sign * outside / np.where(out_len > 1e-12, out_len, 1.0)[:, None]
        axis = np.argmax(q, axis=-1)
        in_normal = np.zeros_like(rel)
        in_normal[np.arange(rel.shape[0]), axis] = sign[np.arange(rel.shape[0]), axis]
        normal = np.where((out_len > 1e-12)[:, None], out_normal, in_normal)
        return out_len + inside, normal

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """Signed distance (m, negative inside), shape ``(N,)``."""
        centre = np.array([0.5 * (self.x_min + self.x_max), 0.5 * (self.y_min + self.y_max)])
        half = np.array([0.5 * (self.x_max - self.x_min), 0.5 * (self.y_max - self.y_min)])
        q = np.abs(xy - centre) - half
        outside = np.maximum(q, 0.0)
        return np.sqrt(np.sum(outside * outside, axis=-1)) + np.minimum(np.max(q, axis=-1), 0.0)


@dataclass(frozen=True, eq=False)
class People:
    """People in a scene: positions, headings and speeds.

    Parameters
    ----------
    positions : array-like, shape (P, 2)
        ``(x, y)`` of each person (m).
    headings : array-like, shape (P,)
        Direction each person faces (rad); they walk along it.
    speeds : array-like, shape (P,)
        Walking speed (m/s), >= 0; 0 for standing people.
    desired_velocities : array-like, shape (P, 2), optional
        What a crowd model steers each person toward (m/s); ``velocities`` by default.
        Scenes moved by :meth:`Scene.at_time` keep the original ones, so that a standing
        person who was pushed still wants to stand.
    """

    positions: np.ndarray
    headings: np.ndarray
    speeds: np.ndarray
    desired_velocities: np.ndarray | None = None

    def __post_init__(self) -> None:
        pos = as_finite_float_array("positions", self.positions, ndim=2, error=WorldError)
        if pos.shape[1] != 2:
            raise WorldError(f"`positions` must have shape (P, 2), got {pos.shape}")
        n = pos.shape[0]
        head = as_finite_float_array("headings", self.headings, ndim=1, error=WorldError)
        speed = as_finite_float_array("speeds", self.speeds, ndim=1, error=WorldError)
        for name, arr in (("headings", head), ("speeds", speed)):
            if arr.shape != (n,):
                raise WorldError(
                    f"`{name}` must have shape (P,) = ({n},) to match `positions`, got {arr.shape}"
                )
        if (speed < 0).any():
            i = int(np.flatnonzero(speed < 0)[0])
            raise WorldError(f"`speeds` must be >= 0 (m/s), but speeds[{i}] = {speed[i]}")
        object.__setattr__(self, "positions", readonly(pos))
        object.__setattr__(self, "headings", readonly(head))
        object.__setattr__(self, "speeds", readonly(speed))
        if self.desired_velocities is None:
            desired = self.velocities
        else:
            desired = as_finite_float_array(
                "desired_velocities", self.desired_velocities, ndim=2, error=WorldError
            )
            if desired.shape != (n, 2):
                raise WorldError(
                    f"`desired_velocities` must have shape (P, 2) = ({n}, 2), got {desired.shape}"
                )
        object.__setattr__(self, "desired_velocities", readonly(desired))

    @classmethod
    def empty(cls) -> People:
        """No people."""
        return cls(np.zeros((0, 2)), np.zeros(0), np.zeros(0))

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    @property
    def velocities(self) -> np.ndarray:
        """``speeds * (cos heading, sin heading)``, shape (P, 2), m/s."""
        return self.speeds[:, None] * np.stack([np.cos(self.headings), np.sin(self.headings)], 1)


@dataclass(frozen=True, eq=False)
class Flow:
    """A stream of people walking one way through a region.

    Parameters
    ----------
    region : Rectangle
        Where the flow runs; the ``flow_heading`` feature is non-zero only inside it.
    direction : array-like, shape (2,)
        Unit vector of the walking direction (not normalised for you).
    speed : float
        Walking speed of the stream (m/s), >= 0.
    members : array-like of int, shape (M,)
        Indices into the scene's people of those who walk in the flow. A crowd model
        steers them at ``speed * direction`` and moves those who leave the region
        downstream back upstream.
    """

    region: Rectangle
    direction: np.ndarray
    speed: float
    members: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def __post_init__(self) -> None:
        if not isinstance(self.region, Rectangle):
            raise WorldError(f"`region` must be a Rectangle, got {type(self.region).__name__}")
        d = as_finite_float_array("direction", self.direction, ndim=1, error=WorldError)
        if d.shape != (2,) or abs(float(np.hypot(d[0], d[1])) - 1.0) > 1e-6:
            raise WorldError(f"`direction` must be a unit 2-vector, got {d.tolist()}")
        object.__setattr__(self, "direction", readonly(d))
        object.__setattr__(
            self, "speed", check_real("speed", self.speed, lower=0.0, error=WorldError)
        )
        m = np.asarray(self.members)
        if m.ndim != 1 or (m.size and not np.issubdtype(m.dtype, np.integer)):
            raise WorldError(f"`members` must be a 1-D array of int person indices, got {m!r:.80}")
        object.__setattr__(self, "members", readonly(m.astype(np.int64)))

    @property
    def density(self) -> float:
        """Members per square metre of the region (at construction)."""
        return len(self.members) / self.region.area

    @property
    def angle(self) -> float:
        """Direction as an angle (rad)."""
        return math.atan2(float(self.direction[1]), float(self.direction[0]))
