"""Closed-loop runs of a policy among moving people, and expert demonstrations from them.

:func:`run_closed_loop` runs the policy of reward weights ``w`` on a
:class:`~pm_birl.worlds.navigation.timed.TimedGraph` in its continuous scene:

* **The robot** starts at the scene's start pose. At each *decision* (the start, and the
  end of every controller or wait) it replans: a
  :class:`~pm_birl.worlds.navigation.timed.Replanner` re-scores the window ahead against
  the crowd as observed now and gives ``Q*`` of the robot's timed state; the action is the
  best one (ties to the lowest slot), or drawn from the Boltzmann policy
  ``p(a) ∝ exp(rationality * Q(a))`` over the available actions. A controller is driven by
  :class:`~pm_birl.worlds.navigation.controllers.POSQController` from the robot's *actual*
  pose to the target vertex's pose, with actuation noise on every time step of ``dt``
  (``nav.dt``), until it arrives (the controller's tolerances; a controller into the goal
  stops within ``goal_radius``) or runs ``max_duration`` seconds. A wait stands still for
  one slice.
* **The people** move by the scene's social-force model, in steps of at most its ``dt``
  inside each robot step; with ``react=True`` (the default) the robot is one more person
  to them (it repels them as a person of the model's body radius would, with its own
  velocity; they do not push it), so they step aside or slow down for it.
* **The end.** The run ends when the robot is within ``goal_radius`` of the goal
  (``reached``), or at ``max_time`` seconds (``timed_out``). A *collision* is the onset of
  contact with a person, the robot's centre within ``robot_radius + person_radius`` of the
  person's: ``collisions`` counts them (a person who stays in contact counts once); the
  run goes on after one. Obstacles do not stop the robot (its controllers were checked
  clear of them without noise); ``obstacle_contacts`` counts the onsets of poses that
  are not free (``scene.is_free``: within ``robot_radius`` of an obstacle, or outside
  the area).

The safety layer
----------------
A robot's navigation stack does not rely on its cost function alone to keep off people:
the local planner has a hard collision layer. With ``safety=True`` (the default) the run
models one, the same for every policy (experts, references, learned policies), between
the learned reward and the wheels, so that the reward chooses *among safe motions*. Its
distance is ``keep = robot_radius + person_radius + safety_margin`` (centre to centre;
contact is at ``robot_radius + person_radius``, 0.25 + 0.3 = 0.55 m in the airport;
``safety_margin`` 0.1 m by default):

* **Standing people are obstacles in the plan.** The replanner
  (:func:`make_replanner`, ``Replanner(keep_clear=keep)``) charges a lethal cost
  (:data:`~pm_birl.worlds.navigation.timed.LETHAL_PENALTY`) to every controller and wait
  that comes within ``keep`` of a person who stands (no desired velocity, not in a flow),
  in every slice, so the plan goes around them, as a costmap's lethal cells make a
  planner go around obstacles. (Masking them only at the decision made the robot wait
  in front of a standing group for ever: its values still planned to pass through it a
  wait later.)
* **At each decision**, every available controller's nominal trajectory
  (``timed.trajectory``) is checked against the crowd the
  :class:`~pm_birl.worlds.navigation.timed.Replanner` has just predicted for its window
  (``Replanner.prediction``, not predicted again) over its first ``safety_horizon``
  seconds (2 s by default): :func:`predicted_clearance`, the smallest distance to a
  predicted person *ahead* of a pose, minus contact. A controller whose clearance is below
  ``safety_margin`` is masked (``Q = -inf``) before the choice (optimal or Boltzmann). A
  wait does not move the robot and is passively safe. If no action is safe (no wait
  available), the **least-bad** actions are kept: those of the largest clearance (within
  1 mm), chosen among by ``Q`` as usual. People beside and behind the robot are theirs to
  avoid (they react to it; the prediction does not model that): checking them, and
  checking whole controllers, masked every way into the airport's flow and the robots
  timed out (measured: ``docs/navigation.md``).
* **While driving**, a protective stop: at every step of ``dt``, if a person *ahead* of the
  robot (in the half-plane in front of it, in the direction it is about to drive) is, or
  would be after the step (the person at their velocity, the robot at its command),
  within ``keep`` of the robot's centre, the robot's speed is set to 0 for that step (it
  may still turn). ``stopped_seconds`` counts that time. A controller that stays stopped
  runs out of its ``max_duration`` like any that does not arrive, and the robot replans
  from the nearest vertex.

The people still move and may walk into the robot, stopped or not: collisions and
time-outs are counted as before. With ``safety=False`` the runs are exactly those without
the layer (the same random numbers, the same arrays).

The robot's vertex and timed state
----------------------------------
After a controller that arrived, the robot is at its target vertex (within the
controller's tolerance of its pose). After one that did not arrive within
``max_duration``, the robot is mapped to the **nearest vertex by position** (Euclidean, the
heading ignored; ties to the lowest index; never the goal vertex, whose region the robot
is not in): it decides among that vertex's controllers, each then driven from the actual
pose. A wait leaves it at its vertex.

The robot keeps its timed state on the graph's clock: the successor of the last
decision's state and action (``TimedGraph.successor``: target or own vertex, the action's
slices later). That clock drifts from the real one by the rounding of durations to slices
and by the noise; while the real time of a decision lies within one slice of the state's
slice (``-slice <= t - t_k < 2 slice``, the lags the timed graph itself makes along its
paths: see :mod:`pm_birl.worlds.navigation.timed`) and the vertex is the successor's, the
state is kept, otherwise it is re-synchronised to ``timed.state(vertex, t)`` and a new
*segment* begins. The decision is made at that state, with the current slice's controllers
scored from the real time. So every segment is a path of the timed graph:
:func:`closed_loop_demonstrations` turns each into one trajectory of
:class:`~pm_birl.data.Demonstrations` that the graph's transitions connect, as
:func:`~pm_birl.fitting.trajectory.fit_trajectory_birl` requires.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from pm_birl._validation import check_int, check_real, check_weights
from pm_birl.data.demonstrations import Demonstrations
from pm_birl.errors import ParameterError
from pm_birl.worlds.navigation.controllers import POSQController, wrap_angle
from pm_birl.worlds.navigation.crowd import SocialForceModel, crowd_trajectory, exempt_pairs
from pm_birl.worlds.navigation.timed import (
    DEFAULT_WINDOW,
    CrowdPrediction,
    Replanner,
    TimedGraph,
)

__all__ = [
    "DEFAULT_SAFETY_HORIZON",
    "DEFAULT_SAFETY_MARGIN",
    "ClosedLoopRun",
    "closed_loop_demonstrations",
    "make_replanner",
    "predicted_clearance",
    "run_closed_loop",
]

logger = logging.getLogger(__name__)

#: Metres kept beyond contact by the safety layer (decisions and the protective stop).
DEFAULT_SAFETY_MARGIN = 0.1
#: Seconds of each controller checked against the predicted crowd at a decision.
DEFAULT_SAFETY_HORIZON = 2.0
#: Clearances within this of the largest are equally least-bad (m).
_LEAST_BAD_TOL = 1e-3


@dataclass(frozen=True, eq=False)
class ClosedLoopRun:
    """One closed-loop run (see :mod:`pm_birl.experiments.closed_loop`).

    Attributes
    ----------
    times : ndarray, shape (T,)
        Absolute times (s), every ``dt`` from the start.
    poses : ndarray, shape (T, 3)
        The robot's poses ``(x, y, theta)``.
    people : ndarray, shape (T, P, 2)
        The people's positions.
    people_velocities : ndarray, shape (T, P, 2)
    people_headings : ndarray, shape (T, P)
    reached : bool
        The robot got within ``goal_radius`` of the goal.
    collisions : int
        Onsets of contact with a person.
    timed_out : bool
        The run stopped at ``max_time`` without reaching the goal.
    replan_seconds : ndarray, shape (n,)
        Wall-clock seconds of each decision's replanning.
    states : ndarray of int64, shape (n,)
        The timed state of each decision.
    actions : ndarray of int64, shape (n,)
        The action slot taken (``timed.wait_action`` for a wait).
    segments : ndarray of int64, shape (n,)
        The segment of each decision (a new one at each re-synchronisation of the clock).
    decision_times : ndarray, shape (n,)
        Real time (s) of each decision.
    arrived : ndarray of bool, shape (n,)
        Whether each controller arrived at its target (True for a wait, and for the last
        controller if the run ended inside the goal region or at ``max_time``: see
        ``finished``).
    finished : ndarray of bool, shape (n,)
        Whether each action ran to its end (False for the last one if the run stopped
        during it).
    obstacle_contacts : int
        Onsets of poses that are not free of obstacles (or outside the area).
    stopped_seconds : float
        Seconds of protective stops (speed set to 0 by the safety layer); 0 without it.
    masked : ndarray of int64, shape (n,)
        Available actions the safety layer masked at each decision (0 without it).
    no_safe_action : ndarray of bool, shape (n,)
        Decisions at which no action was safe, so the least-bad were kept.
    """

    times: np.ndarray
    poses: np.ndarray
    people: np.ndarray
    people_velocities: np.ndarray
    people_headings: np.ndarray
    reached: bool
    collisions: int
    timed_out: bool
    replan_seconds: np.ndarray
    states: np.ndarray
    actions: np.ndarray
    segments: np.ndarray
    decision_times: np.ndarray
    arrived: np.ndarray
    finished: np.ndarray
    obstacle_contacts: int = 0
    stopped_seconds: float = 0.0
    masked: np.ndarray | None = None
    no_safe_action: np.ndarray | None = None

    @property
    def duration(self) -> float:
        """Seconds from the start to the end of the run."""
        return float(self.times[-1] - self.times[0])

    @property
    def n_decisions(self) -> int:
        """Number of decisions (replans)."""
        return int(self.states.shape[0])

    def __repr__(self) -> str:
        end = "reached" if self.reached else ("timed out" if self.timed_out else "stopped")
        return (
            f"ClosedLoopRun({end} after {self.duration:.1f} s, {self.n_decisions} decisions, "
            f"{self.collisions} collisions, stopped {self.stopped_seconds:.1f} s)"
        )


def _check_timed(timed) -> TimedGraph:
    if not isinstance(timed, TimedGraph):
        raise ParameterError(f"`timed` must be a TimedGraph, got {type(timed).__name__}")
    return timed


def _check_rationality(rationality) -> float | None:
    if rationality is None:
        return None
    return check_real("rationality", rationality, lower=0.0, strict=True)


def _check_rng(rng) -> np.random.Generator:
    if rng is None or isinstance(rng, bool):
        raise ParameterError(f"`rng` must be a numpy Generator or an int seed, got {rng!r}")
    try:
        return np.random.default_rng(rng)
    except (TypeError, ValueError):
        raise ParameterError(
            f"`rng` must be a numpy Generator or an int seed, got {rng!r}"
        ) from None


def _check_safety(safety, safety_margin, safety_horizon) -> tuple[bool, float, float]:
    if not isinstance(safety, bool | np.bool_):
        raise ParameterError(f"`safety` must be a bool, got {safety!r}")
    margin = check_real("safety_margin", safety_margin, lower=0.0)
    horizon = check_real("safety_horizon", safety_horizon, lower=0.0, strict=True)
    return bool(safety), margin, horizon


def _contact_distance(scene) -> float:
    model = scene.crowd if scene.crowd is not None else SocialForceModel()
    return float(scene.robot_radius) + float(model.person_radius)


def _keep_clear(timed: TimedGraph, safety: bool, margin: float) -> float | None:
    return _contact_distance(timed.scene) + margin if safety else None


def make_replanner(
    timed: TimedGraph,
    weights,
    *,
    window: float = DEFAULT_WINDOW,
    safety: bool = True,
    safety_margin: float = DEFAULT_SAFETY_MARGIN,
) -> Replanner:
    """The :class:`~pm_birl.worlds.navigation.timed.Replanner` that :func:`run_closed_loop`
    makes for these settings (to reuse over runs of one weight vector).

    With ``safety`` its plan keeps ``robot_radius + person_radius + safety_margin`` from
    predicted people (``Replanner(keep_clear=...)``: a lethal cost on the controllers that
    come closer, in the window and after it).

    Parameters
    ----------
    timed : TimedGraph
    weights : array_like, shape (K,)
    window : float, default 6.0
    safety : bool, default True
    safety_margin : float, default 0.1

    Returns
    -------
    Replanner

    Raises
    ------
    ParameterError
        As :func:`run_closed_loop` for these arguments.
    """
    timed = _check_timed(timed)
    w = check_weights("weights", weights, timed.feature_names)
    safety, margin, _ = _check_safety(safety, safety_margin, DEFAULT_SAFETY_HORIZON)
    return Replanner(timed, w, window=window, keep_clear=_keep_clear(timed, safety, margin))


def predicted_clearance(
    timed: TimedGraph,
    vertex: int,
    actions,
    prediction: CrowdPrediction,
    *,
    horizon: float | None = None,
) -> np.ndarray:
    """Clearance of actions' nominal trajectories from the predicted people ahead of them.

    Pose ``j >= 1`` of action ``a``'s nominal trajectory at ``vertex``
    (``timed.trajectory(vertex, a)``, started at ``prediction.time``; only the poses of
    the first ``horizon`` seconds) is at time ``prediction.time + j * nav.dt``; it is
    compared with the people of both prediction rows around that time (the last row beyond
    the prediction) who are **ahead** of it (in the half-plane in front of its heading: the
    robot drives forward). People beside or behind the robot are theirs to avoid (they
    react to it, which the prediction does not model), and a wait, which does not move the
    robot, is passively safe: its clearance is ``+inf``.

    Parameters
    ----------
    timed : TimedGraph
    vertex : int
        The robot's vertex.
    actions : array_like of int, shape (n,)
        Available action slots of ``vertex``.
    prediction : CrowdPrediction
        The people predicted from the decision's observation
        (:attr:`~pm_birl.worlds.navigation.timed.Replanner.prediction`).
    horizon : float, optional
        Seconds of each trajectory checked, > 0; all of it by default.

    Returns
    -------
    ndarray, shape (n,)
        The smallest centre distance (m) to a predicted person ahead over each trajectory,
        minus the contact distance ``robot_radius + person_radius``; ``+inf`` where nobody
        is ahead (and for a wait).

    Raises
    ------
    ParameterError
        For a ``timed`` that is not a TimedGraph, a ``prediction`` that is not a
        CrowdPrediction or a non-positive ``horizon``.
    WorldError
        For an action that is not available at ``vertex``.
    """
    timed = _check_timed(timed)
    if not isinstance(prediction, CrowdPrediction):
        raise ParameterError(
            f"`prediction` must be a CrowdPrediction, got {type(prediction).__name__}"
        )
    n_max = None
    if horizon is not None:
        h = check_real("horizon", horizon, lower=0.0, strict=True)
        n_max = max(1, int(math.floor(h / timed.nav.dt + 1e-9)))
    acts = np.atleast_1d(np.asarray(actions, dtype=np.int64))
    out = np.full(acts.shape[0], np.inf)
    if prediction.positions.shape[1] == 0:
        return out
    contact = _contact_distance(timed.scene)
    dt = timed.nav.dt
    last = prediction.positions.shape[0] - 1
    for i, a in enumerate(acts):
        if a == timed.wait_action:
            continue
        tr = timed.trajectory(vertex, int(a))[1:][:n_max]
        if tr.shape[0] == 0:
            continue
        xy = tr[:, None, :2]
        front = np.stack([np.cos(tr[:, 2]), np.sin(tr[:, 2])], axis=-1)[:, None, :]
        x = np.arange(1, tr.shape[0] + 1) * dt / prediction.step
        lo = np.clip(np.floor(x + 1e-9).astype(np.int64), 0, last)
        for rows in (lo, np.clip(lo + 1, 0, last)):
            rel = prediction.positions[rows] - xy  # (T, P, 2)
            d = np.where(
                np.sum(rel * front, axis=-1) > 0.0, np.hypot(*rel.transpose(2, 0, 1)), np.inf
            )
            out[i] = min(out[i], float(d.min()) - contact)
    return out


def run_closed_loop(
    timed: TimedGraph,
    weights,
    *,
    rng: np.random.Generator | int,
    rationality: float | None = None,
    max_time: float | None = None,
    window: float = DEFAULT_WINDOW,
    react: bool = True,
    controller: POSQController | None = None,
    replanner: Replanner | None = None,
    safety: bool = True,
    safety_margin: float = DEFAULT_SAFETY_MARGIN,
    safety_horizon: float = DEFAULT_SAFETY_HORIZON,
) -> ClosedLoopRun:
    """Run the policy of ``weights`` closed-loop in the timed graph's moving scene.

    See :mod:`pm_birl.experiments.closed_loop` for the robot, the people, collisions and
    how the robot's vertex and timed state are kept.

    Parameters
    ----------
    timed : TimedGraph
    weights : array_like, shape (K,)
        Reward weights on ``timed.feature_names``.
    rng : Generator or int
        The only source of randomness (actuation noise, Boltzmann choices): one seed gives
        one run.
    rationality : float, optional
        ``> 0``: draw each action from the Boltzmann policy of ``Q*`` with this
        rationality. None (the default): the optimal action.
    max_time : float, optional
        Seconds before the run times out, > 0; ``timed.horizon`` by default.
    window : float, default 6.0
        Seconds re-scored at each decision (:class:`Replanner`).
    react : bool, default True
        The people react to the robot as to one more person.
    controller : POSQController, optional
        The local controller, with its noise; ``POSQController(dt=nav.dt)`` by default
        (the builder's default). Its ``dt`` must be the graph's.
    replanner : Replanner, optional
        Reuse one, made for ``weights`` and these safety settings
        (:func:`make_replanner`; its window is used); a new one by default.
    safety : bool, default True
        The safety layer (module notes): unsafe actions masked at each decision, and a
        protective stop while driving. False: the policy alone.
    safety_margin : float, default 0.1
        Metres beyond contact (``robot_radius + person_radius``) that the safety layer
        keeps, >= 0.
    safety_horizon : float, default 2.0
        Seconds of each action checked against the predicted crowd at a decision, > 0.

    Returns
    -------
    ClosedLoopRun

    Raises
    ------
    ParameterError
        For a ``timed`` that is not a TimedGraph, weights of the wrong shape, a missing
        ``rng``, a non-positive ``rationality`` or ``max_time``, a controller whose ``dt``
        is not ``nav.dt``, a replanner of another graph, other weights or other
        safety settings, a ``safety`` that is not a bool, a negative ``safety_margin`` or a
        non-positive ``safety_horizon``.
    """
    timed = _check_timed(timed)
    gen = _check_rng(rng)
    beta = _check_rationality(rationality)
    w = check_weights("weights", weights, timed.feature_names)
    safety, margin, s_horizon = _check_safety(safety, safety_margin, safety_horizon)
    if replanner is None:
        replanner = make_replanner(timed, w, window=window, safety=safety, safety_margin=margin)
    elif not isinstance(replanner, Replanner) or replanner.timed is not timed:
        raise ParameterError("`replanner` must be a Replanner of this `timed` graph")
    elif not np.array_equal(replanner.w, w):
        raise ParameterError(
            f"`replanner` plans for weights {replanner.w.tolist()}, not `weights` = {w.tolist()}"
        )
    else:
        keep = _keep_clear(timed, safety, margin)
        have = replanner.keep_clear
        if (have is None) != (keep is None) or (keep is not None and not math.isclose(have, keep)):
            raise ParameterError(
                f"`replanner` keeps clear {have!r} m, not the {keep!r} m of safety = {safety} "
                f"and safety_margin = {margin} (make it with make_replanner)"
            )
    horizon = timed.horizon if max_time is None else max_time
    horizon = check_real("max_time", horizon, lower=0.0, strict=True)
    if not isinstance(react, bool | np.bool_):
        raise ParameterError(f"`react` must be a bool, got {react!r}")
    if controller is None:
        controller = POSQController(dt=timed.nav.dt)
    if not isinstance(controller, POSQController):
        raise ParameterError(
            f"`controller` must be a POSQController, got {type(controller).__name__}"
        )
    if not math.isclose(controller.dt, timed.nav.dt):
        raise ParameterError(
            f"`controller.dt` = {controller.dt} s must be the graph's time step nav.dt = "
            f"{timed.nav.dt} s"
        )
    run = _Run(timed, replanner, gen, beta, horizon, bool(react), controller)
    run.safety, run.margin, run.safety_horizon = safety, margin, s_horizon
    return run.run()


class _Run:
    """The state of one closed-loop run while it runs."""

    def __init__(self, timed, replanner, gen, beta, max_time, react, controller):
        self.timed, self.rp, self.gen, self.beta = timed, replanner, gen, beta
        self.c = controller
        self.safety, self.margin, self.safety_horizon = False, 0.0, DEFAULT_SAFETY_HORIZON
        self.stopped_steps = 0
        scene = timed.scene
        self.scene = scene
        self.dt = controller.dt
        self.t_end = timed.t_origin + max_time
        model = scene.crowd
        self.model = model
        people = scene.people
        P = len(people)
        self.P = P
        self.react = react
        desired = np.array(people.desired_velocities, dtype=np.float64)
        for fl in scene.flows:
            desired[fl.members] = fl.speed * fl.direction
        self.desired = desired
        n = P + 1 if react else P
        self.exempt = exempt_pairs(n, np.asarray(scene.relations, dtype=np.int64))
        self.flow_kw = dict(
            flow_members=[fl.members for fl in scene.flows],
            flow_regions=np.array([fl.region.bounds for fl in scene.flows]).reshape(-1, 4),
            flow_directions=np.array([fl.direction for fl in scene.flows]).reshape(-1, 2),
        )
        self.contact = _contact_distance(scene)
        self.goal = np.asarray(scene.goal, dtype=np.float64)
        self.goal_radius = float(scene.goal_radius)
        self.vpos = timed.nav.poses
        # the record
        self.t = timed.t_origin
        self.pose = np.array(scene.start, dtype=np.float64)
        self.pose[2] = wrap_angle(self.pose[2])
        self.ppos = np.array(people.positions, dtype=np.float64)
        self.pvel = np.array(people.velocities, dtype=np.float64)
        self.phead = np.array(people.headings, dtype=np.float64)
        self.rec = {"t": [self.t], "pose": [self.pose.copy()], "pos": [self.ppos.copy()],
                    "vel": [self.pvel.copy()], "head": [self.phead.copy()]}  # fmt: skip
        self.in_contact = self._contacts()
        self.collisions = 0
        self.reached = self._in_goal()

    # --- the world, one robot step at a time --------------------------------------------
    def _contacts(self) -> np.ndarray:
        if self.P == 0:
            return np.zeros(0, dtype=bool)
        d = np.hypot(*(self.ppos - self.pose[:2]).T)
        return d < self.contact

    def _in_goal(self) -> bool:
        return bool(np.hypot(*(self.pose[:2] - self.goal)) <= self.goal_radius)

    def _step(self, v: float, omega: float) -> None:
        """Move the robot by commands ``(v, omega)`` and the people, for ``dt`` seconds."""
        dt = self.dt
        robot_vel = np.array([v * math.cos(self.pose[2]), v * math.sin(self.pose[2])])
        mid = self.pose[2] + 0.5 * omega * dt
        self.pose[0] += v * math.cos(mid) * dt
        self.pose[1] += v * math.sin(mid) * dt
        self.pose[2] = float(wrap_angle(np.array([self.pose[2] + omega * dt]))[0])
        if self.model is not None and self.P:
            n_sub = max(1, math.ceil(dt / self.model.dt - 1e-9))
            pos, vel, want = self.ppos, self.pvel, self.desired
            if self.react:
                pos = np.vstack([pos, self.rec["pose"][-1][None, :2]])
                vel = np.vstack([vel, robot_vel[None]])
                want = np.vstack([want, robot_vel[None]])
            P_, V_ = crowd_trajectory(
                pos, vel, want, step=dt / n_sub, n_steps=n_sub, model=self.model,
                obstacles=self.scene.obstacles, exempt=self.exempt, **self.flow_kw,
            )  # fmt: skip
            self.ppos, self.pvel = P_[-1, : self.P].copy(), V_[-1, : self.P].copy()
            moving = np.hypot(self.pvel[:, 0], self.pvel[:, 1]) > 1e-6
            self.phead = np.where(moving, np.arctan2(self.pvel[:, 1], self.pvel[:, 0]), self.phead)
        self.t += dt
        rec = self.rec
        rec["t"].append(self.t)
        rec["pose"].append(self.pose.copy())
        rec["pos"].append(self.ppos.copy())
        rec["vel"].append(self.pvel.copy())
        rec["head"].append(self.phead.copy())
        now = self._contacts()
        self.collisions += int(np.sum(now & ~self.in_contact))
        self.in_contact = now
        self.reached = self._in_goal()

    def _over(self) -> bool:
        return self.reached or self.t >= self.t_end - 1e-9

    # --- actions -------------------------------------------------------------------------
    def _drive(self, target_vertex: int) -> tuple[bool, bool]:
        """Drive the controller to ``target_vertex``; (arrived, finished)."""
        c = self.c
        target = self.vpos[target_vertex][None]
        into_goal = target_vertex == self.timed.nav.goal_vertex
        head_tol = math.pi if into_goal else c.heading_tolerance
        for _ in range(c.n_steps):
            if self._over():
                return self.reached, False
            v, omega, arrived = c.commands(self.pose[None], target, heading_tolerance=head_tol)
            if arrived[0] or (into_goal and self.reached):
                return True, True
            eps = self.gen.standard_normal(2)
            v_cmd = float(v[0] + c.noise_v * eps[0])
            if self.safety and self._blocked(v_cmd):
                v_cmd = 0.0
                self.stopped_steps += 1
            self._step(v_cmd, float(omega[0] + c.noise_omega * eps[1]))
        if self._over() and not self.reached:
            return False, False
        _, _, arrived = c.commands(self.pose[None], target, heading_tolerance=head_tol)
        return bool(arrived[0]) or (into_goal and self.reached), True

    def _blocked(self, v: float) -> bool:
        """The protective stop: a person ahead within contact + margin, now or after a step
        at speed ``v``."""
        if self.P == 0 or v == 0.0:
            return False
        c, s_ = math.cos(self.pose[2]), math.sin(self.pose[2])
        ahead_dir = np.array([c, s_]) * math.copysign(1.0, v)
        rel = self.ppos - self.pose[:2]
        ahead = rel @ ahead_dir > 0.0
        if not ahead.any():
            return False
        robot_next = self.pose[:2] + v * self.dt * np.array([c, s_])
        d_now = np.hypot(rel[:, 0], rel[:, 1])
        nxt = self.ppos + self.dt * self.pvel - robot_next
        d_next = np.hypot(nxt[:, 0], nxt[:, 1])
        return bool(np.any(ahead & (np.minimum(d_now, d_next) < self.contact + self.margin)))

    def _wait(self) -> bool:
        n = max(1, int(round(self.timed.wait_slices * self.timed.slice / self.dt)))
        for _ in range(n):
            if self._over():
                return False
            self._step(0.0, 0.0)
        return True

    def _nearest_vertex(self) -> int:
        d = np.hypot(*(self.vpos[:, :2] - self.pose[:2]).T)
        d[self.timed.nav.goal_vertex] = np.inf
        return int(np.argmin(d))

    def _mask(self, q: np.ndarray, vertex: int) -> tuple[np.ndarray, int, bool]:
        """The safety layer's decision mask: (q with unsafe actions at -inf, masked, none
        safe)."""
        pred = self.rp.prediction
        avail = np.flatnonzero(np.isfinite(q))
        if pred is None or avail.size == 0:
            return q, 0, False
        clear = predicted_clearance(self.timed, vertex, avail, pred, horizon=self.safety_horizon)
        safe = clear >= self.margin
        none_safe = not safe.any()
        if none_safe:
            safe = clear >= clear.max() - _LEAST_BAD_TOL
        out = q.copy()
        out[avail[~safe]] = -np.inf
        return out, int(np.sum(~safe)), none_safe

    def _choose(self, q: np.ndarray) -> int:
        ok = np.isfinite(q)
        if self.beta is None:
            return int(np.flatnonzero(ok & (q >= q[ok].max()))[0])
        z = np.where(ok, self.beta * (q - q[ok].max()), -np.inf)
        p = np.exp(z)
        p /= p.sum()
        return int(self.gen.choice(q.size, p=p))

    # --- the loop ------------------------------------------------------------------------
    def run(self) -> ClosedLoopRun:
        timed = self.timed
        S_nav = timed.n_vertices
        width = timed.slice
        K = timed.n_slices
        vertex = timed.nav.start_vertex
        state = timed.state(vertex, self.t)
        segment = 0
        out = {k: [] for k in ("s", "a", "seg", "t", "arr", "fin", "sec", "mask", "none")}
        while not self._over():
            # the decision at the robot's timed state
            q = self.rp.q(
                vertex, self.t, self.ppos, self.pvel, headings=self.phead,
                at_slice=state // S_nav,
            )  # fmt: skip
            seconds = self.rp.timings.get("total", np.nan)
            n_masked, none_safe = 0, False
            if self.safety:
                tic = time.perf_counter()
                q, n_masked, none_safe = self._mask(q, vertex)
                seconds += time.perf_counter() - tic
            a = self._choose(q)
            out["s"].append(state)
            out["a"].append(a)
            out["seg"].append(segment)
            out["t"].append(self.t)
            out["sec"].append(seconds)
            out["mask"].append(n_masked)
            out["none"].append(none_safe)
            if a == timed.wait_action:
                finished = self._wait()
                arrived, nxt_vertex = True, vertex
            else:
                target = int(timed.nav.targets[vertex, a])
                arrived, finished = self._drive(target)
                nxt_vertex = target if arrived else self._nearest_vertex()
            out["arr"].append(arrived)
            out["fin"].append(finished)
            if self._over():
                break
            # the next timed state: the graph's successor while it agrees with the world
            nxt = timed.successor(state, a, arrived=arrived)
            kk = nxt // S_nav
            drift = self.t - timed.time_of_slice(kk)
            in_step = -width <= drift < 2.0 * width or (
                kk == K - 1 and timed.slice_of(self.t) == K - 1
            )
            if nxt % S_nav == nxt_vertex and in_step:
                state = nxt
            else:
                state = timed.state(nxt_vertex, self.t)
                segment += 1
            vertex = nxt_vertex
        rec = self.rec
        T = len(rec["t"])
        return ClosedLoopRun(
            times=np.array(rec["t"]),
            poses=np.array(rec["pose"]),
            people=np.array(rec["pos"]).reshape(T, self.P, 2),
            people_velocities=np.array(rec["vel"]).reshape(T, self.P, 2),
            people_headings=np.array(rec["head"]).reshape(T, self.P),
            reached=bool(self.reached),
            collisions=int(self.collisions),
            timed_out=bool(not self.reached),
            replan_seconds=np.array(out["sec"], dtype=np.float64),
            states=np.array(out["s"], dtype=np.int64),
            actions=np.array(out["a"], dtype=np.int64),
            segments=np.array(out["seg"], dtype=np.int64),
            decision_times=np.array(out["t"], dtype=np.float64),
            arrived=np.array(out["arr"], dtype=bool),
            finished=np.array(out["fin"], dtype=bool),
            obstacle_contacts=_onsets(~self.scene.is_free(np.array(rec["pose"])[:, :2])),
            stopped_seconds=float(self.stopped_steps * self.dt),
            masked=np.array(out["mask"], dtype=np.int64),
            no_safe_action=np.array(out["none"], dtype=bool),
        )


def _onsets(flags: np.ndarray) -> int:
    """Number of False -> True switches of ``flags`` (T,), a True start counting one."""
    f = np.asarray(flags, dtype=bool)
    return int(f[:1].sum() + np.sum(f[1:] & ~f[:-1]))


def closed_loop_demonstrations(
    timed: TimedGraph,
    weights,
    n: int,
    *,
    rng: np.random.Generator | int,
    rationality: float | None = None,
    max_time: float | None = None,
    window: float = DEFAULT_WINDOW,
    react: bool = True,
    controller: POSQController | None = None,
    return_runs: bool = False,
    safety: bool = True,
    safety_margin: float = DEFAULT_SAFETY_MARGIN,
    safety_horizon: float = DEFAULT_SAFETY_HORIZON,
):
    """Expert demonstrations on the timed graph from ``n`` closed-loop runs of ``weights``.

    Each run's decisions become state-action pairs of timed states; each of its segments
    (see :mod:`pm_birl.experiments.closed_loop`) is one trajectory, connected by the timed
    graph's transitions (validated with its edges against ``timed.world``).

    Parameters
    ----------
    timed : TimedGraph
    weights : array_like, shape (K,)
        The expert's reward weights.
    n : int
        Runs, >= 1.
    rng : Generator or int
        Drives every run (one after another).
    rationality : float, optional
        The expert's Boltzmann rationality; None: optimal.
    max_time, window, react, controller
        As for :func:`run_closed_loop`.
    return_runs : bool, default False
        Also return the runs.
    safety, safety_margin, safety_horizon
        The safety layer, as for :func:`run_closed_loop` (on by default: the expert
        drives with the same layer as the policies it is compared with).

    Returns
    -------
    Demonstrations
        Or ``(Demonstrations, list of ClosedLoopRun)`` with ``return_runs=True``.

    Raises
    ------
    ParameterError
        As :func:`run_closed_loop`, and for ``n`` not an int >= 1.
    """
    timed = _check_timed(timed)
    n = check_int("n", n, lower=1)
    gen = _check_rng(rng)
    w = check_weights("weights", weights, timed.feature_names)
    rp = make_replanner(timed, w, window=window, safety=safety, safety_margin=safety_margin)
    runs, states, actions, ids = [], [], [], []
    next_id = 0
    for _ in range(n):
        run = run_closed_loop(
            timed, w, rng=gen, rationality=rationality, max_time=max_time, react=react,
            controller=controller, replanner=rp, safety=safety, safety_margin=safety_margin,
            safety_horizon=safety_horizon,
        )  # fmt: skip
        runs.append(run)
        if run.n_decisions == 0:
            continue
        states.append(run.states)
        actions.append(run.actions)
        ids.append(next_id + run.segments)
        next_id += int(run.segments.max()) + 1
    if not states:
        raise ParameterError(
            "no closed-loop run made a decision (every run started inside the goal region)"
        )
    demos = Demonstrations(np.concatenate(states), np.concatenate(actions), np.concatenate(ids))
    demos.check(timed.world)
    logger.info(
        "closed-loop demonstrations: %d runs, %d reached, %d pairs in %d trajectories",
        n, sum(r.reached for r in runs), len(demos), demos.n_trajectories,
    )  # fmt: skip
    return (demos, runs) if return_runs else demos
