"""Local steering controllers of a differential-drive robot, simulated in batches.

A differential-drive (unicycle) robot has pose ``(x, y, theta)`` (metres, metres, radians,
``theta`` measured counter-clockwise from the x axis) and is driven by a forward speed
``v`` and a turn rate ``omega``; it cannot move sideways:

.. math:: \\dot x = v \\cos\\theta, \\quad \\dot y = v \\sin\\theta, \\quad \\dot\\theta = \\omega.

:class:`POSQController` steers it from a start pose to a target pose with a POSQ-style
law (Palmieri & Arras 2014, after Astolfi's polar-coordinate controller). Every edge of a
navigation controller graph is one such controller: :meth:`POSQController.evaluate_edges`
simulates it once without noise (the edge's nominal trajectory, duration and features) and
``n_rollouts`` times under actuation noise (the edge's success probability). The
simulation is vectorised with NumPy over all edges and rollouts at once, one time step at
a time, so thousands of edges cost one batched loop over time.

Control law
-----------
With ``dx, dy`` the target position minus the robot's, the polar coordinates of the
target are

* ``rho = hypot(dx, dy)``, the distance (m);
* ``alpha = wrap(atan2(dy, dx) - theta)``, the bearing of the target in the robot frame;
* ``phi = wrap(theta_target - theta)``, the heading error;
* ``beta = wrap(phi - alpha)``, the target heading seen from the line of sight,

with ``wrap`` mapping angles to ``[-pi, pi)``. Far from the target
(``rho > position_tolerance``) the commands are

.. math::

    v = v_{max} \\tanh(k_\\rho \\rho / v_{max}) \\max(\\cos\\alpha, 0), \\qquad
    \\omega = \\mathrm{clip}(k_\\alpha \\alpha - k_\\phi \\beta, -\\omega_{max}, \\omega_{max}).

The ``tanh`` makes the speed smooth and bounded by ``v_max`` (slope ``k_rho`` near the
target, as in POSQ); the factor ``max(cos alpha, 0)`` turns the robot on the spot rather
than drive it away when the target lies behind it (this controller only drives forward).
Linearised, the law is Astolfi's, which is locally exponentially stable for
``k_rho > 0``, ``k_phi > 0`` and ``k_alpha > k_rho``; these are checked. Within
``position_tolerance`` of the target the robot stops (``v = 0``) and turns on the spot,
``omega = clip(k_alpha * phi)``. It has *arrived* once ``rho <= position_tolerance`` and
``|phi| <= heading_tolerance``.

Simulation and noise
--------------------
Poses are integrated with time step ``dt`` by the midpoint rule in the heading
(``theta_mid = theta + omega dt / 2``). Under noise the *executed* commands are the
saturated commands plus independent Gaussian actuation errors,
``v + noise_v * e1`` and ``omega + noise_omega * e2`` (``e1, e2 ~ N(0, 1)``, drawn every
step from the given ``rng``). A rollout *succeeds* if it arrives within ``max_duration``
seconds and every pose up to its arrival is free, ``scene.is_free(xy)`` (a scene keeps
the robot's radius clear of obstacles in ``is_free``). After arrival (or at
``max_duration``) a rollout's pose is held fixed.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from pm_birl._validation import as_finite_float_array, check_int, check_real
from pm_birl.errors import ParameterError

__all__ = ["POSQController", "Rollouts", "EdgeEvaluation", "wrap_angle"]

logger = logging.getLogger(__name__)

#: Largest number of rollouts simulated in one NumPy batch (bounds the memory of a batch to
#: about ``_BATCH * (max_duration / dt) * 24`` bytes).
_BATCH = 8192


def wrap_angle(angle):
    """Map angles (radians, any shape) to ``[-pi, pi)``."""
    return np.mod(np.asarray(angle, dtype=np.float64) + np.pi, 2.0 * np.pi) - np.pi


@dataclass(frozen=True)
class Rollouts:
    """Simulated controller runs.

    Attributes
    ----------
    poses : ndarray, shape (B, N + 1, 3)
        ``poses[b, t]`` is the pose ``(x, y, theta)`` of run ``b`` at time ``t * dt``;
        ``N = ceil(max_duration / dt)``. After a run arrives its pose is held fixed.
    arrived : ndarray of bool, shape (B,)
        Whether run ``b`` reached its target pose within ``max_duration``.
    n_steps : ndarray of int64, shape (B,)
        Steps until arrival (``N`` for runs that did not arrive); run ``b``'s trajectory is
        ``poses[b, : n_steps[b] + 1]`` and its duration ``n_steps[b] * dt``.
    """

    poses: np.ndarray
    arrived: np.ndarray
    n_steps: np.ndarray


@dataclass(frozen=True)
class EdgeEvaluation:
    """Nominal and noisy simulation of ``E`` candidate edges.

    Attributes
    ----------
    success : ndarray of bool, shape (E,)
        The noiseless (nominal) run arrived and stayed collision-free.
    probability : ndarray, shape (E,)
        Fraction of the ``n_rollouts`` noisy runs that succeeded.
    duration : ndarray, shape (E,)
        Duration of the nominal run (s); ``max_duration`` where it did not arrive.
    trajectories : list of ndarray, each of shape (T_e, 3)
        Nominal trajectory of edge ``e``, poses ``(x, y, theta)`` every ``dt`` from the
        start pose to the arrival pose (``T_e = n_steps + 1``).
    features : ndarray, shape (E, F)
        ``scene.path_features(trajectories[e], dt)`` for successful edges; NaN where
        ``success`` is False (those edges are not controllers and are not kept).
    """

    success: np.ndarray
    probability: np.ndarray
    duration: np.ndarray
    trajectories: list
    features: np.ndarray


@dataclass(frozen=True)
class POSQController:
    """POSQ-style steering of a differential-drive robot between two poses.

    See :mod:`pm_birl.worlds.navigation.controllers` for the control law, the integration
    and the noise model.

    Parameters
    ----------
    k_rho : float, default 1.0
        Distance gain (1/s): the speed near the target is ``k_rho * rho``.
    k_alpha : float, default 3.0
        Bearing gain (1/s); must exceed ``k_rho``.
    k_phi : float, default 1.0
        Heading gain (1/s), the ``-k_beta`` of Astolfi's law.
    v_max : float, default 0.8
        Largest forward speed (m/s).
    omega_max : float, default 1.5
        Largest turn rate (rad/s).
    dt : float, default 0.1
        Simulation time step (s).
    position_tolerance : float, default 0.1
        Arrival radius around the target position (m).
    heading_tolerance : float, default 0.5
        Largest heading error on arrival (rad), in ``(0, pi]``; ``pi`` ignores the heading.
    max_duration : float, default 10.0
        A run that has not arrived after this many seconds fails; at least ``dt``.
    noise_v : float, default 0.05
        Standard deviation of the actuation error on ``v`` (m/s), ``>= 0``.
    noise_omega : float, default 0.1
        Standard deviation of the actuation error on ``omega`` (rad/s), ``>= 0``.
    n_rollouts : int, default 20
        Noisy runs per edge used to estimate its success probability, ``>= 1``.

    Raises
    ------
    ParameterError
        For a gain, speed, time step, tolerance or duration that is not finite and > 0, a
        noise level < 0, ``k_alpha <= k_rho``, ``heading_tolerance > pi``,
        ``max_duration < dt`` or ``n_rollouts`` not an int >= 1.
    """

    k_rho: float = 1.0
    k_alpha: float = 3.0
    k_phi: float = 1.0
    v_max: float = 0.8
    omega_max: float = 1.5
    dt: float = 0.1
    position_tolerance: float = 0.1
    heading_tolerance: float = 0.5
    max_duration: float = 10.0
    noise_v: float = 0.05
    noise_omega: float = 0.1
    n_rollouts: int = 20

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        for name in (
            "k_rho", "k_alpha", "k_phi", "v_max", "omega_max", "dt",
            "position_tolerance", "heading_tolerance", "max_duration",
        ):  # fmt: skip
            set_(self, name, check_real(name, getattr(self, name), lower=0, strict=True))
        for name in ("noise_v", "noise_omega"):
            set_(self, name, check_real(name, getattr(self, name), lower=0))
        if self.k_alpha <= self.k_rho:
            raise ParameterError(
                f"`k_alpha` = {self.k_alpha!r} must exceed `k_rho` = {self.k_rho!r} for the "
                "steering law to be stable (k_rho > 0, k_phi > 0, k_alpha > k_rho)"
            )
        if self.heading_tolerance > math.pi:
            raise ParameterError(
                f"`heading_tolerance` must lie in (0, pi] radians, got {self.heading_tolerance!r}"
            )
        if self.max_duration < self.dt:
            raise ParameterError(
                f"`max_duration` = {self.max_duration!r} s must be at least `dt` = {self.dt!r} s"
            )
        set_(self, "n_rollouts", check_int("n_rollouts", self.n_rollouts, lower=1))

    @property
    def n_steps(self) -> int:
        """Largest number of time steps of a run, ``N = ceil(max_duration / dt)``."""
        return max(1, math.ceil(self.max_duration / self.dt - 1e-9))

    # --- the control law ----------------------------------------------------------------
    def commands(
        self, poses: np.ndarray, targets: np.ndarray, *, heading_tolerance=None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Saturated commands of the control law at ``B`` poses.

        Parameters
        ----------
        poses, targets : ndarray, shape (B, 3)
            Current and target poses ``(x, y, theta)``.
        heading_tolerance : ndarray, shape (B,), optional
            Per-run heading tolerance; ``self.heading_tolerance`` by default.

        Returns
        -------
        v, omega : ndarray, shape (B,)
            Forward speed (m/s) and turn rate (rad/s), within the limits.
        arrived : ndarray of bool, shape (B,)
            ``rho <= position_tolerance`` and ``|phi| <= heading_tolerance``.
        """
        poses = _poses("poses", poses)
        targets = _poses("targets", targets)
        B = poses.shape[0]
        head = self._check_tolerance("heading_tolerance", heading_tolerance, B, math.pi)
        return self._commands(poses, targets, (np.full(B, self.position_tolerance), head))

    def _commands(self, poses, targets, tol):
        pos_tol, head_tol = tol
        dx = targets[:, 0] - poses[:, 0]
        dy = targets[:, 1] - poses[:, 1]
        theta = poses[:, 2]
        rho = np.hypot(dx, dy)
        alpha = wrap_angle(np.arctan2(dy, dx) - theta)
        phi = wrap_angle(targets[:, 2] - theta)
        beta = wrap_angle(phi - alpha)
        near = rho <= pos_tol
        v = self.v_max * np.tanh(self.k_rho * rho / self.v_max) * np.maximum(np.cos(alpha), 0.0)
        omega = np.where(near, self.k_alpha * phi, self.k_alpha * alpha - self.k_phi * beta)
        v = np.where(near, 0.0, v)
        omega = np.clip(omega, -self.omega_max, self.omega_max)
        arrived = near & (np.abs(phi) <= head_tol)
        return v, omega, arrived

    # --- simulation ---------------------------------------------------------------------
    def simulate(
        self,
        starts,
        targets,
        *,
        noisy: bool = False,
        rng: np.random.Generator | int | None = None,
        position_tolerance=None,
        heading_tolerance=None,
    ) -> Rollouts:
        """Simulate ``B`` runs of the controller at once.

        Parameters
        ----------
        starts, targets : array_like, shape (B, 3) or (3,)
            Start and target poses ``(x, y, theta)``.
        noisy : bool, default False
            Add the actuation noise (``noise_v``, ``noise_omega``) to the commands.
        rng : Generator or int, optional
            Source of the noise; required (not None) when ``noisy``.
        position_tolerance, heading_tolerance : array_like, shape (B,) or scalar, optional
            Per-run arrival tolerances; the controller's by default.

        Returns
        -------
        Rollouts

        Raises
        ------
        ParameterError
            For poses that are not finite arrays of shape ``(B, 3)`` with the same ``B``,
            non-positive tolerances, or ``noisy=True`` without ``rng``.
        """
        starts, targets = _pose_pairs(starts, targets)
        B = starts.shape[0]
        pos_tol = self._check_tolerance("position_tolerance", position_tolerance, B, np.inf)
        head_tol = self._check_tolerance("heading_tolerance", heading_tolerance, B, math.pi)
        if noisy and rng is None:
            raise ParameterError("`rng` must be a Generator or an int seed when `noisy=True`")
        gen = np.random.default_rng(rng) if noisy else None
        return self._simulate(starts, targets, (pos_tol, head_tol), gen)

    def _check_tolerance(self, name, value, B, upper):
        if value is None:
            return np.full(B, getattr(self, name))
        arr = as_finite_float_array(name, value, error=ParameterError)
        if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != B):
            raise ParameterError(f"`{name}` must be a scalar or of shape ({B},), got {arr.shape}")
        if (arr <= 0).any() or (arr > upper).any():
            bad = float(arr.ravel()[np.flatnonzero((arr.ravel() <= 0) | (arr.ravel() > upper))[0]])
            raise ParameterError(f"`{name}` must lie in (0, {upper}], got {bad!r}")
        return np.broadcast_to(arr, (B,)).astype(np.float64)

    def _simulate(self, starts, targets, tol, gen) -> Rollouts:
        B, N, dt = starts.shape[0], self.n_steps, self.dt
        poses = np.empty((B, N + 1, 3))
        poses[:, 0] = starts
        pose = starts.copy()
        pose[:, 2] = wrap_angle(pose[:, 2])
        poses[:, 0, 2] = pose[:, 2]
        arrived = np.zeros(B, dtype=bool)
        n_steps = np.full(B, N, dtype=np.int64)
        v, omega, arrived0 = self._commands(pose, targets, tol)
        arrived |= arrived0
        n_steps[arrived0] = 0
        for t in range(N):
            if arrived.all():
                poses[:, t + 1 :] = pose[:, None, :]
                break
            if gen is not None:
                eps = gen.standard_normal((2, B))
                v = v + self.noise_v * eps[0]
                omega = omega + self.noise_omega * eps[1]
            active = ~arrived
            v = np.where(active, v, 0.0)
            omega = np.where(active, omega, 0.0)
            mid = pose[:, 2] + 0.5 * omega * dt
            pose[:, 0] += v * np.cos(mid) * dt
            pose[:, 1] += v * np.sin(mid) * dt
            pose[:, 2] = wrap_angle(pose[:, 2] + omega * dt)
            poses[:, t + 1] = pose
            v, omega, now = self._commands(pose, targets, tol)
            new = now & active
            n_steps[new] = t + 1
            arrived |= new
        return Rollouts(poses=poses, arrived=arrived, n_steps=n_steps)

    def _collision_free(self, scene, runs: Rollouts) -> np.ndarray:
        """Whether every pose of each run, up to its arrival, is free in ``scene``."""
        B, T = runs.poses.shape[:2]
        valid = np.arange(T)[None, :] <= runs.n_steps[:, None]
        xy = runs.poses[..., :2][valid]
        free = np.asarray(scene.is_free(xy), dtype=bool)
        if free.shape != (xy.shape[0],):
            raise TypeError(
                f"`scene.is_free` must return a boolean array of shape ({xy.shape[0]},), got "
                f"shape {free.shape}"
            )
        hit = np.zeros((B, T), dtype=bool)
        hit[valid] = ~free
        return ~hit.any(axis=1)

    def evaluate_edges(
        self,
        scene,
        starts,
        targets,
        *,
        rng: np.random.Generator | int | None,
        position_tolerance=None,
        heading_tolerance=None,
    ) -> EdgeEvaluation:
        """Simulate ``E`` candidate edges: one nominal run and ``n_rollouts`` noisy runs each.

        Parameters
        ----------
        scene : Scene
            Anything with ``is_free(xy)``, ``feature_names`` and ``path_features(path, dt)``
            (and optionally the batched ``paths_features(paths, dt)``), such as
            :class:`pm_birl.worlds.navigation.Scene`. In a moving scene every edge is scored
            from the scene's clock (``t0 = scene.time``): a graph is time-invariant.
        starts, targets : array_like, shape (E, 3)
            Start (source vertex) and target (target vertex) poses.
        rng : Generator or int
            Source of the actuation noise.
        position_tolerance, heading_tolerance : array_like, shape (E,) or scalar, optional
            Per-edge arrival tolerances (an edge into a goal region uses the goal radius and
            ``pi``); the controller's by default.

        Returns
        -------
        EdgeEvaluation
        """
        starts, targets = _pose_pairs(starts, targets)
        if rng is None:
            raise ParameterError("`rng` must be a Generator or an int seed, got None")
        gen = np.random.default_rng(rng)
        E, R = starts.shape[0], self.n_rollouts
        pos_tol = self._check_tolerance("position_tolerance", position_tolerance, E, np.inf)
        head_tol = self._check_tolerance("heading_tolerance", heading_tolerance, E, math.pi)

        nominal = self._simulate(starts, targets, (pos_tol, head_tol), None)
        success = nominal.arrived & self._collision_free(scene, nominal)
        duration = nominal.n_steps * self.dt
        trajectories = [nominal.poses[e, : nominal.n_steps[e] + 1].copy() for e in range(E)]

        # noisy runs of the nominally successful edges only, in batches of whole edges
        probability = np.zeros(E)
        ok = np.flatnonzero(success)
        per_batch = max(1, _BATCH // R)
        for lo in range(0, ok.size, per_batch):
            idx = ok[lo : lo + per_batch]
            rep = np.repeat(idx, R)
            runs = self._simulate(starts[rep], targets[rep], (pos_tol[rep], head_tol[rep]), gen)
            good = runs.arrived & self._collision_free(scene, runs)
            probability[idx] = good.reshape(idx.size, R).mean(axis=1)

        F = len(scene.feature_names)
        features = np.full((E, F), np.nan)
        batched = getattr(scene, "paths_features", None)
        lengths = nominal.n_steps[ok]
        for T in np.unique(lengths):
            group = ok[lengths == T]
            if callable(batched):
                f = np.asarray(batched(nominal.poses[group, : T + 1], self.dt), dtype=np.float64)
            else:
                f = np.array([scene.path_features(trajectories[e], self.dt) for e in group])
            if f.shape != (group.size, F):
                raise TypeError(
                    f"`scene.path_features` must give {F} values per path (one per feature "
                    f"{tuple(scene.feature_names)}), got shape {f.shape} for {group.size} paths"
                )
            features[group] = f
        logger.debug(
            "evaluated %d edges (%d nominal successes) with %d rollouts each", E, ok.size, R
        )
        return EdgeEvaluation(
            success=success,
            probability=probability,
            duration=duration,
            trajectories=trajectories,
            features=features,
        )


def _poses(name: str, value) -> np.ndarray:
    arr = as_finite_float_array(name, value, ndim=(1, 2), error=ParameterError)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.shape[1] != 3:
        raise ParameterError(
            f"`{name}` must hold poses (x, y, theta) in an array of shape (B, 3), got "
            f"shape {arr.shape}"
        )
    return arr


def _pose_pairs(starts, targets) -> tuple[np.ndarray, np.ndarray]:
    """``starts`` and ``targets`` as pose arrays of one shape ``(B, 3)``."""
    starts, targets = _poses("starts", starts), _poses("targets", targets)
    if starts.shape != targets.shape:
        raise ParameterError(
            f"`starts` and `targets` must have the same shape (B, 3), got {starts.shape} "
            f"and {targets.shape}"
        )
    return starts, targets
