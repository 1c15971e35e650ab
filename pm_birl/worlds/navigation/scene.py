"""2-D navigation scenes with people, relations and flows (Okal & Arras, ICRA 2016).

A :class:`Scene` is the world a robot navigates: a rectangular area ``[0, width] x
[0, height]`` (metres), a start pose ``(x, y, theta)`` and a goal point, static obstacles
(:class:`Circle` pillars and axis-aligned :class:`Rectangle` walls), and people
(:class:`People`: positions, headings, speeds), some of them *related* (pairs standing
or walking together) and some of them in *flows* (:class:`Flow`: streams of people
walking one way through a region).

A scene is a static snapshot unless it has a ``crowd`` model
(:class:`~pm_birl.worlds.navigation.crowd.SocialForceModel`): then its people move, and
:meth:`Scene.at_time` and :meth:`Scene.path_features` see them where the crowd model puts
them. People are not obstacles: the robot may pass through them, at the cost that the
social features charge.

Conventions
-----------
* Angles are in radians, counter-clockwise from the +x axis.
* Poses are rows ``(x, y, theta)``; a path is ``(T, 3)``, pose ``t`` at time ``t * dt``.
* Feature rates are ``(T, F)`` with columns in the order of ``scene.feature_names``.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import KW_ONLY, dataclass, field

import numpy as np

from pm_birl._validation import as_finite_float_array
from pm_birl.errors import WorldError
from pm_birl.worlds.navigation.crowd import SocialForceModel, crowd_trajectory
from pm_birl.worlds.navigation.features import (
    ALL_FEATURE_NAMES,
    FEATURE_NAMES,
    FeatureParameters,
    compute_rates,
    trapezoid,
)

__all__ = ["Circle", "Rectangle", "People", "Flow", "Scene"]

#: A person whose position jumps by more than this (m) between two crowd steps was moved
#: back upstream by a flow; positions are not interpolated across such a jump.
_JUMP = 1.0


def _finite_number(name: str, value, *, lower: float | None = None, strict: bool = False):
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise WorldError(f"`{name}` must be a real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise WorldError(f"`{name}` must be finite, got {value!r}")
    if lower is not None and (v <= lower if strict else v < lower):
        op = ">" if strict else ">="
        raise WorldError(f"`{name}` must be {op} {lower}, got {value!r}")
    return v


def _readonly(arr: np.ndarray) -> np.ndarray:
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
        object.__setattr__(self, "center", _readonly(c))
        object.__setattr__(
            self, "radius", _finite_number("radius", self.radius, lower=0, strict=True)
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
            object.__setattr__(self, name, _finite_number(name, getattr(self, name)))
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
        object.__setattr__(self, "positions", _readonly(pos))
        object.__setattr__(self, "headings", _readonly(head))
        object.__setattr__(self, "speeds", _readonly(speed))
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
        object.__setattr__(self, "desired_velocities", _readonly(desired))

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
        object.__setattr__(self, "direction", _readonly(d))
        object.__setattr__(self, "speed", _finite_number("speed", self.speed, lower=0.0))
        m = np.asarray(self.members)
        if m.ndim != 1 or (m.size and not np.issubdtype(m.dtype, np.integer)):
            raise WorldError(f"`members` must be a 1-D array of int person indices, got {m!r:.80}")
        object.__setattr__(self, "members", _readonly(m.astype(np.int64)))

    @property
    def density(self) -> float:
        """Members per square metre of the region (at construction)."""
        return len(self.members) / self.region.area

    @property
    def angle(self) -> float:
        """Direction as an angle (rad)."""
        return math.atan2(float(self.direction[1]), float(self.direction[0]))


@dataclass(frozen=True, eq=False)
class Scene:
    """A navigation scene: area, start, goal, obstacles, people, relations and flows.

    Validated on construction; bad input raises :class:`~pm_birl.errors.WorldError`.

    Parameters
    ----------
    area : tuple of float
        ``(width, height)`` in metres; the area is ``[0, width] x [0, height]``.
    start : array-like, shape (3,)
        ``(x, y, theta)`` of the robot's start; free (see :meth:`is_free`).
    goal : array-like, shape (2,)
        ``(x, y)`` of the goal; free.
    goal_radius : float, default 0.3
        Metres, > 0; reaching within it ends an episode.
    obstacles : tuple of Circle or Rectangle, default ()
    people : People, default no people
    relations : array-like of int, shape (R, 2), default none
        Pairs of indices of related people (walking or standing together); the two
        indices of a pair differ.
    flows : tuple of Flow, default ()
    robot_radius : float, default 0.25
        Metres, > 0.
    feature_names : tuple of str, default all of ``FEATURE_NAMES``
        The features this scene reports, in order; distinct names from
        :data:`~pm_birl.worlds.navigation.features.ALL_FEATURE_NAMES` (the paper's
        ``FEATURE_NAMES`` and ``slipstream``).
    feature_params : FeatureParameters, default FeatureParameters()
    crowd : SocialForceModel, optional
        If given, the people move (see :meth:`at_time`); the scene is static otherwise.
    time : float, default 0.0
        The scene's clock (s): the instant its people are at.
    """

    area: tuple[float, float]
    start: np.ndarray
    goal: np.ndarray
    _: KW_ONLY
    goal_radius: float = 0.3
    obstacles: tuple[Circle | Rectangle, ...] = ()
    people: People = field(default_factory=People.empty)
    relations: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    flows: tuple[Flow, ...] = ()
    robot_radius: float = 0.25
    feature_names: tuple[str, ...] = FEATURE_NAMES
    feature_params: FeatureParameters = field(default_factory=FeatureParameters)
    crowd: SocialForceModel | None = None
    time: float = 0.0
    _cache: dict = field(default_factory=dict, init=False, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        # area
        try:
            area = tuple(self.area)
        except TypeError:
            raise WorldError(
                f"`area` must be (width, height) in metres, got {self.area!r}"
            ) from None
        if len(area) != 2:
            raise WorldError(f"`area` must be (width, height) in metres, got {self.area!r}")
        area = tuple(
            _finite_number(f"area[{i}]", a, lower=0.0, strict=True) for i, a in enumerate(area)
        )
        set_(self, "area", area)
        for name in ("goal_radius", "robot_radius"):
            set_(self, name, _finite_number(name, getattr(self, name), lower=0.0, strict=True))
        set_(self, "time", _finite_number("time", self.time, lower=0.0))
        # obstacles
        obstacles = tuple(self.obstacles)
        for i, ob in enumerate(obstacles):
            if not isinstance(ob, Circle | Rectangle):
                raise WorldError(
                    f"`obstacles[{i}]` must be a Circle or a Rectangle, got {type(ob).__name__}"
                )
        set_(self, "obstacles", obstacles)
        # start and goal
        start = as_finite_float_array("start", self.start, ndim=1, error=WorldError)
        if start.shape != (3,):
            raise WorldError(f"`start` must have shape (3,) (x, y, theta), got {start.shape}")
        goal = as_finite_float_array("goal", self.goal, ndim=1, error=WorldError)
        if goal.shape != (2,):
            raise WorldError(f"`goal` must have shape (2,) (x, y), got {goal.shape}")
        for name, xy in (("start", start[:2]), ("goal", goal)):
            if not self._inside(xy[None])[0]:
                raise WorldError(
                    f"`{name}` = {xy.tolist()} is outside the area [0, {area[0]}] x [0, {area[1]}]"
                )
            clear = self._clearance(xy[None])[0]
            if clear < self.robot_radius:
                raise WorldError(
                    f"`{name}` = {xy.tolist()} is inside an obstacle or closer to one than "
                    f"robot_radius = {self.robot_radius} m (clearance {clear:.3g} m)"
                )
        set_(self, "start", _readonly(start))
        set_(self, "goal", _readonly(goal))
        # people, relations, flows
        if not isinstance(self.people, People):
            raise WorldError(f"`people` must be a People, got {type(self.people).__name__}")
        n = len(self.people)
        rel = np.asarray(self.relations)
        if rel.size == 0:
            rel = np.zeros((0, 2), dtype=np.int64)
        if rel.ndim != 2 or rel.shape[1] != 2 or not np.issubdtype(rel.dtype, np.integer):
            raise WorldError(
                f"`relations` must be an (R, 2) int array of person indices, got {rel!r:.80} "
                f"(shape {rel.shape}, dtype {rel.dtype})"
            )
        bad = (rel < 0) | (rel >= n)
        if bad.any():
            r, c = (int(v) for v in np.argwhere(bad)[0])
            raise WorldError(
                f"`relations`[{r}, {c}] = {int(rel[r, c])} refers to a missing person: "
                f"expected 0 <= index < {n}"
            )
        same = rel[:, 0] == rel[:, 1]
        if same.any():
            r = int(np.flatnonzero(same)[0])
            raise WorldError(
                f"`relations`[{r}] = {rel[r].tolist()} relates a person to themselves"
            )
        set_(self, "relations", _readonly(rel.astype(np.int64)))
        flows = tuple(self.flows)
        for f, flow in enumerate(flows):
            if not isinstance(flow, Flow):
                raise WorldError(f"`flows[{f}]` must be a Flow, got {type(flow).__name__}")
            m = flow.members
            if m.size and ((m < 0) | (m >= n)).any():
                i = int(np.flatnonzero((m < 0) | (m >= n))[0])
                raise WorldError(
                    f"`flows[{f}].members`[{i}] = {int(m[i])} refers to a missing person: "
                    f"expected 0 <= index < {n}"
                )
        set_(self, "flows", flows)
        # features
        names = self.feature_names
        if isinstance(names, str) or not isinstance(names, Sequence) or len(names) == 0:
            raise WorldError(
                f"`feature_names` must be a non-empty tuple of names from {ALL_FEATURE_NAMES}, "
                f"got {names!r}"
            )
        names = tuple(names)
        for nm in names:
            if nm not in ALL_FEATURE_NAMES:
                raise WorldError(
                    f"`feature_names` holds unknown feature {nm!r}; expected names from "
                    f"{ALL_FEATURE_NAMES}"
                )
        if len(set(names)) != len(names):
            raise WorldError(f"`feature_names` must be distinct, got {names}")
        set_(self, "feature_names", names)
        if not isinstance(self.feature_params, FeatureParameters):
            raise WorldError(
                "`feature_params` must be a FeatureParameters, got "
                f"{type(self.feature_params).__name__}"
            )
        if self.crowd is not None and not isinstance(self.crowd, SocialForceModel):
            raise WorldError(
                f"`crowd` must be a SocialForceModel or None, got {type(self.crowd).__name__}"
            )
        # derived arrays
        set_(self, "_flow_regions", np.array([fl.region.bounds for fl in flows]).reshape(-1, 4))
        set_(self, "_flow_dirs", np.array([fl.direction for fl in flows]).reshape(-1, 2))

    # ---------------------------------------------------------------- geometry
    def _inside(self, xy: np.ndarray) -> np.ndarray:
        w, h = self.area
        return (xy[:, 0] >= 0) & (xy[:, 0] <= w) & (xy[:, 1] >= 0) & (xy[:, 1] <= h)

    def _clearance(self, xy: np.ndarray) -> np.ndarray:
        out = np.full(xy.shape[0], np.inf)
        for ob in self.obstacles:
            out = np.minimum(out, ob.distance(xy))
        return out

    @property
    def moving(self) -> bool:
        """Whether the people move (the scene has a crowd model)."""
        return self.crowd is not None

    @property
    def n_features(self) -> int:
        """``F``, the number of features."""
        return len(self.feature_names)

    def is_free(self, xy: np.ndarray, *, margin: float = 0.0) -> np.ndarray:
        """Whether points are in the area and clear of obstacles.

        Parameters
        ----------
        xy : array-like, shape (N, 2)
            Points (m).
        margin : float, default 0.0
            Extra clearance (m) beyond ``robot_radius``; ``robot_radius + margin >= 0``.

        Returns
        -------
        ndarray of bool, shape (N,)
            The point lies in ``[0, width] x [0, height]`` and every obstacle is at least
            ``robot_radius + margin`` away. People are not obstacles.
        """
        pts = as_finite_float_array("xy", xy, ndim=2, error=WorldError)
        if pts.shape[1] != 2:
            raise WorldError(f"`xy` must have shape (N, 2), got {pts.shape}")
        m = _finite_number("margin", margin)
        if self.robot_radius + m < 0:
            raise WorldError(
                f"`margin` = {margin!r} makes the clearance robot_radius + margin negative"
            )
        return self._inside(pts) & (self._clearance(pts) >= self.robot_radius + m)

    def sample_free(self, n: int, *, rng: np.random.Generator | int) -> np.ndarray:
        """Uniform samples of the free space (rejection sampling).

        Parameters
        ----------
        n : int
            Number of points, >= 0.
        rng : numpy.random.Generator or int
            Random generator, or a seed for one.

        Returns
        -------
        ndarray, shape (n, 2)

        Raises
        ------
        WorldError
            If 200 rounds of ``max(2 * missing, 16)`` candidates do not give ``n`` free
            points (the free space is a tiny fraction of the area).
        """
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise WorldError(f"`n` must be an integer >= 0, got {n!r}")
        gen = _as_rng(rng)
        out = np.empty((0, 2))
        w, h = self.area
        for _ in range(200):
            if out.shape[0] >= n:
                break
            need = n - out.shape[0]
            cand = gen.uniform((0.0, 0.0), (w, h), size=(max(2 * need, 16), 2))
            out = np.concatenate([out, cand[self.is_free(cand)]])
        if out.shape[0] < n:
            raise WorldError(
                f"could not sample {n} free points: the free space of the area {self.area} is "
                "too small for robot_radius and the obstacles"
            )
        return out[:n]

    # ------------------------------------------------------------- the crowd
    def _crowd_grid(self, horizon: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cached crowd states at ``time + k * crowd.dt`` for ``k * dt`` up to ``horizon``."""
        step = self.crowd.dt
        need = math.ceil(horizon / step - 1e-9) + 1
        with self._lock:
            grid = self._cache.get("grid")
            if grid is None:
                p = self.people
                grid = (
                    p.positions[None].copy(),
                    p.velocities[None].copy(),
                    p.headings[None].copy(),
                )
            have = grid[0].shape[0]
            if have < need + 1:
                n_steps = need + 1 - have
                n = len(self.people)
                exempt = np.eye(n, dtype=bool)
                exempt[self.relations[:, 0], self.relations[:, 1]] = True
                exempt[self.relations[:, 1], self.relations[:, 0]] = True
                desired = np.array(self.people.desired_velocities)
                for fl in self.flows:
                    desired[fl.members] = fl.speed * fl.direction
                pos, vel = crowd_trajectory(
                    grid[0][-1],
                    grid[1][-1],
                    desired,
                    model=self.crowd,
                    obstacles=self.obstacles,
                    exempt=exempt,
                    step=step,
                    n_steps=n_steps,
                    flow_members=[fl.members for fl in self.flows],
                    flow_regions=self._flow_regions,
                    flow_directions=self._flow_dirs,
                )
                heads = np.empty((n_steps, n))
                prev = grid[2][-1]
                for k in range(n_steps):
                    v = vel[k + 1]
                    sp = np.hypot(v[:, 0], v[:, 1])
                    prev = np.where(sp > 1e-6, np.arctan2(v[:, 1], v[:, 0]), prev)
                    heads[k] = prev
                grid = (
                    np.concatenate([grid[0], pos[1:]]),
                    np.concatenate([grid[1], vel[1:]]),
                    np.concatenate([grid[2], heads]),
                )
                self._cache["grid"] = grid
        return grid

    def _people_at(self, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """People at ``time + offsets`` (s): positions (T, P, 2), headings, speeds (T, P)."""
        if not self.moving:
            p = self.people
            return p.positions[None], p.headings[None], p.speeds[None]
        pos_g, vel_g, head_g = self._crowd_grid(float(np.max(offsets)))
        step = self.crowd.dt
        x = offsets / step
        lo = np.minimum(np.floor(x).astype(np.int64), pos_g.shape[0] - 2)
        frac = (x - lo)[:, None, None]
        a, b = pos_g[lo], pos_g[lo + 1]
        jump = np.sum((b - a) ** 2, axis=-1, keepdims=True) > _JUMP**2
        pos = np.where(jump, np.where(frac < 0.5, a, b), (1 - frac) * a + frac * b)
        vel = (1 - frac) * vel_g[lo] + frac * vel_g[lo + 1]
        return pos, head_g[lo], np.hypot(vel[..., 0], vel[..., 1])

    def at_time(self, t: float) -> Scene:
        """The scene at absolute time ``t`` (s).

        A static scene returns itself. A moving scene returns a new scene, with clock
        ``t``, whose people are where the crowd model has moved them (their desired
        velocities kept); it raises for ``t < self.time``.

        Parameters
        ----------
        t : float
            Seconds, ``>= self.time``.

        Returns
        -------
        Scene
        """
        t = _finite_number("t", t, lower=0.0)
        if not self.moving:
            return self
        if t < self.time:
            raise WorldError(
                f"`t` = {t} is before the scene's clock time = {self.time}: a crowd cannot "
                "be run backwards"
            )
        if t == self.time:
            return self
        pos, head, speed = self._people_at(np.array([t - self.time]))
        people = People(pos[0], head[0], speed[0], self.people.desired_velocities)
        return Scene(
            self.area,
            self.start,
            self.goal,
            goal_radius=self.goal_radius,
            obstacles=self.obstacles,
            people=people,
            relations=self.relations,
            flows=self.flows,
            robot_radius=self.robot_radius,
            feature_names=self.feature_names,
            feature_params=self.feature_params,
            crowd=self.crowd,
            time=t,
        )

    # --------------------------------------------------------------- features
    def _rates(self, poses: np.ndarray, offsets: tuple[float, float, int] | None) -> np.ndarray:
        """Rates of poses (B, T, 3); ``offsets = (first, dt, T)`` for a moving crowd."""
        if offsets is None:
            pos, head, speed = self._people_at(np.zeros(1))
            pos, head, speed = pos[:1], head[:1], speed[:1]
        else:
            key = ("at", *offsets)
            hit = self._cache.get(key)
            if hit is None:
                first, h, n_t = offsets
                hit = self._people_at(first + h * np.arange(n_t))
                with self._lock:
                    if len(self._cache) > 256:  # keep the grid, drop old instants
                        for old in [k for k in self._cache if k != "grid"]:
                            del self._cache[old]
                    self._cache[key] = hit
            pos, head, speed = hit
        return compute_rates(
            poses,
            names=self.feature_names,
            goal=self.goal,
            positions=pos,
            headings=head,
            speeds=speed,
            relations=self.relations,
            flow_regions=self._flow_regions,
            flow_directions=self._flow_dirs,
            params=self.feature_params,
        )

    def feature_rates(self, poses: np.ndarray) -> np.ndarray:
        """Feature rates of robot poses against the people as they are now (``self.time``).

        Parameters
        ----------
        poses : array-like, shape (T, 3)
            ``(x, y, theta)`` rows.

        Returns
        -------
        ndarray, shape (T, F)
            Columns in the order of :attr:`feature_names`; units per second (see
            :mod:`pm_birl.worlds.navigation.features`).
        """
        arr = _check_poses("poses", poses, ndim=2)
        return self._rates(arr[None], None)[0]

    def path_features(self, path: np.ndarray, dt: float, *, t0: float | None = None) -> np.ndarray:
        """Features of a path: the rates integrated over time by the trapezoid rule.

        Pose ``t`` of the path is at time ``t0 + t * dt``; in a moving scene it is scored
        against the people at that time, in a static one against the snapshot. The
        result is ``dt * (sum_t r_t - (r_0 + r_{T-1}) / 2)``, so ``time`` is exactly
        ``(T - 1) * dt`` and a single pose has zero features.

        Parameters
        ----------
        path : array-like, shape (T, 3)
            ``(x, y, theta)`` poses, ``T >= 1``.
        dt : float
            Seconds between poses, > 0.
        t0 : float, optional
            Time of the first pose (s), ``>= self.time``; ``self.time`` by default.

        Returns
        -------
        ndarray, shape (F,)
        """
        arr = _check_poses("path", path, ndim=2)
        return self.paths_features(arr[None], dt, t0=t0)[0]

    def paths_features(
        self, paths: np.ndarray, dt: float, *, t0: float | None = None
    ) -> np.ndarray:
        """:meth:`path_features` of a batch of equally long paths at once.

        Parameters
        ----------
        paths : array-like, shape (B, T, 3)
        dt : float
            Seconds between poses, > 0.
        t0 : float, optional
            Time of the first pose of every path, ``>= self.time``.

        Returns
        -------
        ndarray, shape (B, F)
        """
        arr = _check_poses("paths", paths, ndim=3)
        if arr.shape[1] == 0:
            raise WorldError(
                f"`paths` must hold at least one pose per path, got shape {arr.shape}"
            )
        h = _finite_number("dt", dt, lower=0.0, strict=True)
        start = self.time if t0 is None else _finite_number("t0", t0, lower=0.0)
        if start < self.time:
            raise WorldError(f"`t0` = {t0} is before the scene's clock time = {self.time}")
        n_t = arr.shape[1]
        offsets = (start - self.time, h, n_t)
        rates = self._rates(arr, offsets if self.moving else None)
        return trapezoid(rates, h)


def _check_poses(name: str, value, *, ndim: int) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != ndim or arr.shape[-1] != 3:
        form = "(T, 3)" if ndim == 2 else "(B, T, 3)"
        raise WorldError(f"`{name}` must have shape {form} of (x, y, theta), got {arr.shape}")
    if not np.isfinite(arr).all():
        idx = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise WorldError(f"`{name}` must be finite, but {name}{list(idx)} = {arr[idx]}")
    return arr


def _as_rng(rng) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, int | np.integer) and not isinstance(rng, bool):
        return np.random.default_rng(int(rng))
    raise WorldError(f"`rng` must be a numpy.random.Generator or an int seed, got {rng!r}")
