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

import dataclasses
import math
import threading
from dataclasses import KW_ONLY, dataclass, field

import numpy as np

from pm_birl._validation import as_finite_float_array, check_int, check_real, is_int
from pm_birl.errors import WorldError
from pm_birl.worlds.navigation.crowd import (
    SocialForceModel,
    crowd_trajectory,
    exempt_pairs,
    headings_of,
)
from pm_birl.worlds.navigation.features import (
    FEATURE_NAMES,
    FeatureParameters,
    check_feature_names,
    compute_rates,
    trapezoid,
)
from pm_birl.worlds.navigation.geometry import Circle, Flow, People, Rectangle, readonly

__all__ = ["Circle", "Rectangle", "People", "Flow", "Scene"]

#: A person whose position jumps by more than this (m) between two crowd steps was moved
#: back upstream by a flow; positions are not interpolated across such a jump.
_JUMP = 1.0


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
            check_real(f"area[{i}]", a, lower=0.0, strict=True, error=WorldError)
            for i, a in enumerate(area)
        )
        set_(self, "area", area)
        for name in ("goal_radius", "robot_radius"):
            set_(
                self,
                name,
                check_real(name, getattr(self, name), lower=0.0, strict=True, error=WorldError),
            )
        set_(self, "time", check_real("time", self.time, lower=0.0, error=WorldError))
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
        set_(self, "start", readonly(start))
        set_(self, "goal", readonly(goal))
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
        set_(self, "relations", readonly(rel.astype(np.int64)))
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
        set_(self, "feature_names", check_feature_names(self.feature_names, error=WorldError))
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
        m = check_real("margin", margin, error=WorldError)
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
        n = check_int("n", n, lower=0, error=WorldError)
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
                desired = np.array(self.people.desired_velocities)
                for fl in self.flows:
                    desired[fl.members] = fl.speed * fl.direction
                pos, vel = crowd_trajectory(
                    grid[0][-1],
                    grid[1][-1],
                    desired,
                    model=self.crowd,
                    obstacles=self.obstacles,
                    exempt=exempt_pairs(len(self.people), self.relations),
                    step=step,
                    n_steps=n_steps,
                    flow_members=[fl.members for fl in self.flows],
                    flow_regions=self._flow_regions,
                    flow_directions=self._flow_dirs,
                )
                heads = headings_of(vel[1:], grid[2][-1])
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
        # headings do not interpolate (they wrap): the nearest grid instant's, so that an
        # offset a rounding error short of a grid instant (5.9999 steps) takes that instant
        nearest = lo + (frac[:, 0, 0] >= 0.5)
        return pos, head_g[nearest], np.hypot(vel[..., 0], vel[..., 1])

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
        t = check_real("t", t, lower=0.0, error=WorldError)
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
        return dataclasses.replace(self, people=people, time=t)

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
        h = check_real("dt", dt, lower=0.0, strict=True, error=WorldError)
        start = self.time if t0 is None else check_real("t0", t0, lower=0.0, error=WorldError)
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
    if is_int(rng):
        return np.random.default_rng(int(rng))
    raise WorldError(f"`rng` must be a numpy.random.Generator or an int seed, got {rng!r}")
