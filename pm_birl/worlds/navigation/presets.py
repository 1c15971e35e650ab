"""Ready-made navigation scenes and the reference weights of Okal & Arras (ICRA 2016).

Every preset is a 10 m x 10 m area and takes an explicit ``rng`` (a
:class:`numpy.random.Generator` or an int seed); the same seed gives the same scene.

* :func:`lobby`: related pairs standing and talking, a few single people, two pillars;
  the robot crosses from left to right. Features: relation, social, goal deviation, time.
* :func:`corridor`: a 5 m wide corridor between two walls, with a flow of people walking
  along its lower lane; the robot starts in the upper lane and its goal is in the flow.
  Features: density, flow heading, goal distance, time. Moving by default.
* :func:`airport`: a hall with pillars, related pairs in its lower half and a flow across
  its upper half; the goal is in the flow. The paper's features (``FEATURE_NAMES``).
  Moving by default.
* :func:`street`: a column of people walking toward the goal in a lane beside the direct
  line, and people standing about the middle; for slipstreaming. Features: social,
  slipstream, goal deviation, time. Static by default.

:func:`reference_weights` gives the learned weights of the paper for the polite,
sociable, rude, merge and no-merge behaviours as pm_birl reward weights (negated costs).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from pm_birl._validation import check_int, check_real
from pm_birl.errors import ParameterError, WorldError
from pm_birl.worlds.navigation.crowd import SocialForceModel
from pm_birl.worlds.navigation.features import (
    ALL_FEATURE_NAMES,
    FEATURE_NAMES,
    check_feature_names,
)
from pm_birl.worlds.navigation.scene import Circle, Flow, People, Rectangle, Scene, _as_rng

__all__ = [
    "REFERENCE_COSTS",
    "reference_weights",
    "lobby",
    "corridor",
    "airport",
    "street",
    "busy_airport",
    "airport_counts",
]

#: The paper's learned cost weights per behaviour, by feature (positive = cost).
REFERENCE_COSTS: dict[str, dict[str, float]] = {
    "polite": {"relation": 2.0, "social": 1.35, "goal_deviation": 0.002},
    "sociable": {"relation": 1.0, "social": 0.25, "goal_deviation": 0.5},
    "rude": {"relation": 0.0, "social": 0.0, "goal_deviation": 0.5},
    "merge": {"density": 0.0001, "flow_heading": 12.75, "goal_distance": 0.0023},
    "no_merge": {"density": 0.0, "flow_heading": 0.0, "goal_distance": 0.02},
}

_SOCIAL = ("relation", "social", "goal_deviation", "time")
_FLOW = ("density", "flow_heading", "goal_distance", "time")
_STREET = ("social", "slipstream", "goal_deviation", "time")
#: Clearance (m) kept between placed people and the start or the goal.
_KEEP_CLEAR = 1.0


def reference_weights(behaviour: str, *, feature_names: Sequence[str] | None = None) -> np.ndarray:
    """The paper's weights for a behaviour, as reward weights ``w`` with ``R = w · phi``.

    Costs enter negated: polite is ``w = -[2.0, 1.35, 0.002]`` on
    ``[relation, social, goal_deviation]``.

    Parameters
    ----------
    behaviour : {"polite", "sociable", "rude", "merge", "no_merge"}
    feature_names : sequence of str, optional
        Order the weights by these names (any of ``ALL_FEATURE_NAMES``); features the
        behaviour does not weigh get 0. By default the behaviour's three features.

    Returns
    -------
    ndarray, shape (F,)
    """
    if behaviour not in REFERENCE_COSTS:
        raise ParameterError(
            f"`behaviour` must be one of {sorted(REFERENCE_COSTS)}, got {behaviour!r}"
        )
    costs = REFERENCE_COSTS[behaviour]
    names = tuple(costs) if feature_names is None else tuple(feature_names)
    return weights_from_costs(behaviour, costs, names)


def weights_from_costs(
    behaviour: str, costs: dict[str, float], feature_names: Sequence[str]
) -> np.ndarray:
    """Reward weights ``w = -costs`` in the order of ``feature_names`` (0 where unweighed).

    Raises
    ------
    ParameterError
        If a name is not a feature (:data:`~pm_birl.worlds.navigation.features.ALL_FEATURE_NAMES`)
        or ``feature_names`` lacks a feature that ``behaviour`` weighs.
    """
    names = check_feature_names(feature_names, error=ParameterError)
    missing = [nm for nm, c in costs.items() if c != 0 and nm not in names]
    if missing:
        raise ParameterError(
            f"`feature_names` = {names} lacks {missing}, which behaviour {behaviour!r} weighs"
        )
    return np.array([-costs.get(nm, 0.0) for nm in names])


def _place(
    rng: np.random.Generator,
    n: int,
    box: tuple[float, float, float, float],
    *,
    ok: Callable[[np.ndarray], bool],
    placed: list[np.ndarray],
    min_sep: float,
    what: str,
) -> list[np.ndarray]:
    out = []
    for k in range(n):
        for _ in range(2000):
            p = rng.uniform(box[:2], box[2:])
            if ok(p) and all(np.hypot(*(p - q)) >= min_sep for q in placed + out):
                out.append(p)
                break
        else:
            raise WorldError(
                f"could not place {what} {k} of {n} in the box {box} with {min_sep} m between "
                "people: ask for fewer"
            )
    return out


def _pairs(rng, n_groups, box, ok, placed, *, what="group"):
    """Pairs of people standing 0.9-1.3 m apart, facing each other."""
    positions, headings = [], []
    relations = []
    for g in range(n_groups):
        for _ in range(2000):
            (centre,) = _place(rng, 1, box, ok=ok, placed=placed, min_sep=1.6, what=what)
            gap = rng.uniform(0.9, 1.3)
            ang = rng.uniform(-math.pi, math.pi)
            off = 0.5 * gap * np.array([math.cos(ang), math.sin(ang)])
            a, b = centre - off, centre + off
            if ok(a) and ok(b) and all(np.hypot(*(p - q)) >= 1.2 for p in (a, b) for q in placed):
                break
        else:
            raise WorldError(f"could not place {what} {g} of {n_groups}: ask for fewer")
        base = len(placed)
        placed.extend([a, b])
        positions.extend([a, b])
        headings.extend([ang, ang + math.pi])
        relations.append([base, base + 1])
    return positions, headings, relations


def _clear_of(scene_free: Callable[[np.ndarray], bool], points: Sequence[np.ndarray]):
    def ok(p: np.ndarray) -> bool:
        return scene_free(p) and all(np.hypot(*(p - q)) >= _KEEP_CLEAR for q in points)

    return ok


def _free_fn(area, obstacles, clearance):
    def free(p: np.ndarray) -> bool:
        if not (
            clearance <= p[0] <= area[0] - clearance and clearance <= p[1] <= area[1] - clearance
        ):
            return False
        return all(ob.distance(p[None])[0] >= clearance for ob in obstacles)

    return free


def _strollers(rng, n, box, *, ok, placed):
    """``n`` single people in ``box``, standing or strolling: positions, headings, speeds."""
    pos = _place(rng, n, box, ok=ok, placed=placed, min_sep=0.8, what="single person")
    heads = list(rng.uniform(-math.pi, math.pi, size=n))
    return pos, heads, list(rng.uniform(0.0, 0.8, size=n))


def _scene(area, start, goal, people, *, names, moving, obstacles=(), relations=(), flows=()):
    """The preset's Scene of ``people = (positions, headings, speeds)`` lists."""
    pos, head, speeds = people
    return Scene(
        area,
        start,
        goal,
        obstacles=obstacles,
        people=People(np.array(pos).reshape(-1, 2), np.array(head), np.array(speeds)),
        relations=np.array(relations, dtype=np.int64).reshape(-1, 2),
        flows=flows,
        feature_names=names,
        crowd=SocialForceModel() if moving else None,
    )


def lobby(
    *,
    rng: np.random.Generator | int,
    n_groups: int = 3,
    n_singles: int = 3,
    moving: bool = False,
) -> Scene:
    """A 10 m x 10 m lobby with related pairs standing and talking.

    The robot starts at ``(1, 5)`` facing +x; the goal is ``(9, 5)``. Two pillars
    (radius 0.4 m) stand at ``(5, 8.5)`` and ``(5, 1.5)``. Each group is a related pair
    0.9-1.3 m apart, facing each other, standing (speed 0), its centre drawn uniformly in
    ``[2.5, 7.5] x [2, 8]``; single people stand or stroll (speed uniform in
    ``[0, 0.8]`` m/s, random heading) anywhere in the hall. People keep 1 m from the start
    and the goal.

    Parameters
    ----------
    rng : numpy.random.Generator or int
    n_groups : int, default 3
    n_singles : int, default 3
    moving : bool, default False
        Move the people with the default :class:`SocialForceModel`.

    Returns
    -------
    Scene
        ``feature_names = ("relation", "social", "goal_deviation", "time")``.
    """
    gen = _as_rng(rng)
    n_groups = check_int("n_groups", n_groups, lower=0)
    n_singles = check_int("n_singles", n_singles, lower=0)
    area = (10.0, 10.0)
    start = np.array([1.0, 5.0, 0.0])
    goal = np.array([9.0, 5.0])
    obstacles = (Circle([5.0, 8.5], 0.4), Circle([5.0, 1.5], 0.4))
    ok = _clear_of(_free_fn(area, obstacles, 0.35), [start[:2], goal])
    placed: list[np.ndarray] = []
    pos, head, rel = _pairs(gen, n_groups, (2.5, 2.0, 7.5, 8.0), ok, placed)
    singles = _strollers(gen, n_singles, (0.0, 0.0, 10.0, 10.0), ok=ok, placed=placed)
    people = (pos + singles[0], head + singles[1], [0.0] * len(pos) + singles[2])
    return _scene(
        area, start, goal, people, names=_SOCIAL, moving=moving, obstacles=obstacles, relations=rel
    )


def corridor(
    *,
    rng: np.random.Generator | int,
    n_people: int = 10,
    flow_speed: float = 1.2,
    moving: bool = True,
) -> Scene:
    """A 10 m x 10 m area holding a corridor with a flow of people walking in +x.

    Walls fill ``y < 2.5`` and ``y > 7.5``; the flow runs along the lower lane
    ``[0, 10] x [2.5, 5]`` at ``flow_speed`` m/s, its members drawn uniformly in the
    lane (0.35 m from the wall, 0.8 m apart). The robot starts in the upper lane at
    ``(1, 6.5)`` facing +x; the goal, ``(9, 3.75)``, is in the flow, so reaching it means
    merging.

    Parameters
    ----------
    rng : numpy.random.Generator or int
    n_people : int, default 10
    flow_speed : float, default 1.2
        m/s, >= 0.
    moving : bool, default True
        Move the people with the default :class:`SocialForceModel` (flow members that
        leave the lane at x = 10 re-enter at x = 0).

    Returns
    -------
    Scene
        ``feature_names = ("density", "flow_heading", "goal_distance", "time")``.
    """
    gen = _as_rng(rng)
    n_people = check_int("n_people", n_people, lower=0)
    area = (10.0, 10.0)
    obstacles = (Rectangle(0.0, 0.0, 10.0, 2.5), Rectangle(0.0, 7.5, 10.0, 10.0))
    start = np.array([1.0, 6.5, 0.0])
    goal = np.array([9.0, 3.75])
    lane = Rectangle(0.0, 2.5, 10.0, 5.0)
    ok = _free_fn(area, obstacles, 0.35)
    pos = _place(
        gen, n_people, (0.0, 2.5, 10.0, 5.0), ok=ok, placed=[], min_sep=0.8, what="flow member"
    )
    flow = Flow(lane, [1.0, 0.0], flow_speed, np.arange(n_people))
    people = (pos, [0.0] * n_people, [flow.speed] * n_people)
    return _scene(
        area, start, goal, people, names=_FLOW, moving=moving, obstacles=obstacles, flows=(flow,)
    )


def airport(
    *,
    rng: np.random.Generator | int,
    n_groups: int = 2,
    n_flow: int = 8,
    n_singles: int = 2,
    flow_speed: float = 1.0,
    moving: bool = True,
) -> Scene:
    """A 10 m x 10 m airport hall mixing standing groups and a flow.

    Pillars (radius 0.4 m) at ``(3, 5)`` and ``(7, 5)``. The flow crosses the upper
    half, ``[0, 10] x [6, 8.5]``, in +x at ``flow_speed`` m/s; related pairs stand in
    ``[2, 8] x [1.5, 4.5]`` (as in :func:`lobby`); single people stroll anywhere below
    the flow. The robot starts at ``(0.8, 2.5)`` facing +x; the goal is ``(9.2, 7.25)``,
    in the flow.

    Parameters
    ----------
    rng : numpy.random.Generator or int
    n_groups, n_flow, n_singles : int
        Related pairs, flow members and single people.
    flow_speed : float, default 1.0
        m/s, >= 0.
    moving : bool, default True

    Returns
    -------
    Scene
        All of ``FEATURE_NAMES``.
    """
    gen = _as_rng(rng)
    n_groups = check_int("n_groups", n_groups, lower=0)
    n_flow = check_int("n_flow", n_flow, lower=0)
    n_singles = check_int("n_singles", n_singles, lower=0)
    area = (10.0, 10.0)
    obstacles = (Circle([3.0, 5.0], 0.4), Circle([7.0, 5.0], 0.4))
    start = np.array([0.8, 2.5, 0.0])
    goal = np.array([9.2, 7.25])
    ok = _clear_of(_free_fn(area, obstacles, 0.35), [start[:2], goal])
    placed: list[np.ndarray] = []
    pos, head, rel = _pairs(gen, n_groups, (2.0, 1.5, 8.0, 4.5), ok, placed)
    speeds = [0.0] * len(pos)
    flow_pos = _place(
        gen,
        n_flow,
        (0.0, 6.0, 10.0, 8.5),
        ok=_free_fn(area, obstacles, 0.35),
        placed=placed,
        min_sep=0.8,
        what="flow member",
    )
    first_flow = len(pos)
    placed.extend(flow_pos)
    pos += flow_pos
    head += [0.0] * n_flow
    speeds += [float(flow_speed)] * n_flow
    singles = _strollers(gen, n_singles, (0.0, 0.0, 10.0, 5.5), ok=ok, placed=placed)
    people = (pos + singles[0], head + singles[1], speeds + singles[2])
    flow = Flow(
        Rectangle(0.0, 6.0, 10.0, 8.5),
        [1.0, 0.0],
        flow_speed,
        np.arange(first_flow, first_flow + n_flow),
    )
    return _scene(
        area,
        start,
        goal,
        people,
        names=FEATURE_NAMES,  # the paper's features, without slipstream
        moving=moving,
        obstacles=obstacles,
        relations=rel,
        flows=(flow,),
    )


def street(
    *,
    rng: np.random.Generator | int,
    n_walkers: int = 3,
    n_standing: int = 4,
    walker_speed: float = 1.0,
    moving: bool = False,
) -> Scene:
    """A 10 m x 10 m street with a column of people walking toward the goal.

    The robot starts at ``(1, 5)`` facing +x; the goal is ``(9, 5)``. The walkers walk in
    +x at ``walker_speed`` m/s in a lane above the direct line: walker ``j`` stands at
    ``x = 3 + 2 j`` (+- 0.2 m) and ``y`` uniform in ``[6.3, 6.9]``, so each one's wake
    (``features.slipstream_deficit``, 1.5 m behind by default) lies between them and the
    one before: following the column is a detour from the straight line. ``n_standing``
    people stand (speed 0, random heading) in ``[3, 7] x [3, 5.8]``, at least 0.8 m apart
    and 1 m from the start and the goal. There are no obstacles.

    Static by default: the slipstream is scored against the walkers' positions and
    headings in the snapshot (a static controller graph and its metrics then see the same
    people); ``moving=True`` moves everyone with the default :class:`SocialForceModel`.

    Parameters
    ----------
    rng : numpy.random.Generator or int
    n_walkers : int, default 3
        Walkers in the column, at most 3 (the lane ends at x = 9).
    n_standing : int, default 4
    walker_speed : float, default 1.0
        m/s, > 0 (a standing person has no wake).
    moving : bool, default False

    Returns
    -------
    Scene
        ``feature_names = ("social", "slipstream", "goal_deviation", "time")``; people
        ``0 .. n_walkers - 1`` are the walkers.
    """
    gen = _as_rng(rng)
    n_walkers = check_int("n_walkers", n_walkers, lower=0)
    n_standing = check_int("n_standing", n_standing, lower=0)
    if n_walkers > 3:
        raise ParameterError(f"`n_walkers` must be at most 3 (the lane's length), got {n_walkers}")
    walker_speed = check_real("walker_speed", walker_speed, lower=0, strict=True)
    area = (10.0, 10.0)
    start = np.array([1.0, 5.0, 0.0])
    goal = np.array([9.0, 5.0])
    walkers = [
        np.array([3.0 + 2.0 * j + gen.uniform(-0.2, 0.2), gen.uniform(6.3, 6.9)])
        for j in range(n_walkers)
    ]
    ok = _clear_of(_free_fn(area, (), 0.35), [start[:2], goal])
    placed = list(walkers)
    standing = _place(
        gen,
        n_standing,
        (3.0, 3.0, 7.0, 5.8),
        ok=ok,
        placed=placed,
        min_sep=0.8,
        what="standing person",
    )
    pos = walkers + standing
    head = [0.0] * n_walkers + list(gen.uniform(-math.pi, math.pi, size=n_standing))
    speeds = [float(walker_speed)] * n_walkers + [0.0] * n_standing
    return _scene(area, start, goal, (pos, head, speeds), names=_STREET, moving=moving)


#: The busy airport's start pose and goal: the goal lies in the flow lane.
_BUSY_START = (0.8, 2.5, 0.0)
_BUSY_GOAL = (9.2, 7.25)
#: The busy airport's flow lane (x_min, y_min, x_max, y_max), walking in +x.
_BUSY_LANE = (0.0, 6.0, 10.0, 8.5)
#: Walkers toward the goal: their column's offset (m) to the right of the straight line
#: from the start to the goal, the first walker's distance along it and the spacing (m).
_WALKER_OFFSET, _WALKER_FIRST, _WALKER_GAP = 2.0, 1.5, 1.8
#: Most walkers toward the goal (the column must end short of the goal).
MAX_AIRPORT_WALKERS = 4


def _group_sizes(n_groups: int) -> list[int]:
    """Pairs and threes alternately: 2, 3, 2, 3, ..."""
    return [2 + g % 2 for g in range(n_groups)]


def airport_counts(n_people: int) -> dict[str, int]:
    """How :func:`busy_airport` splits ``n_people`` among groups, flow, walkers and singles.

    About a third of the people are in groups (pairs and threes, alternately), a third in
    the flow, ``min(4, n_people // 7)`` walk toward the goal, and the rest are single
    people: 30 people are 4 groups (10 people), 10 in the flow, 4 walkers and 6 singles.

    Parameters
    ----------
    n_people : int
        >= 2 (the crossing pair).

    Returns
    -------
    dict
        ``n_groups``, ``n_singles``, ``n_flow``, ``n_walkers``, summing (with the group
        sizes) to ``n_people``.

    Raises
    ------
    WorldError
        For ``n_people`` that is not an integer >= 2.
    """
    n = check_int("n_people", n_people, lower=2, error=WorldError)
    n_walkers = min(MAX_AIRPORT_WALKERS, n // 7)
    n_groups = 0
    while sum(_group_sizes(n_groups + 1)) <= max(2, n // 3):
        n_groups += 1
    n_flow = n // 3
    n_singles = n - sum(_group_sizes(n_groups)) - n_flow - n_walkers
    return {"n_groups": n_groups, "n_singles": n_singles, "n_flow": n_flow, "n_walkers": n_walkers}


def _group_at(centre, size, rng, *, walking: bool):
    """Positions and headings of a group of ``size`` (2 or 3) around ``centre``.

    Standing: a pair 0.9-1.3 m apart facing each other, a three on a circle of radius
    0.6-0.75 m facing its centre. Walking: side by side across a common heading, 0.8-1.1 m
    apart.
    """
    if walking:
        head = math.pi + rng.uniform(-0.5, 0.5)  # arriving passengers walk toward -x
        gap = rng.uniform(0.8, 1.1)
        side = np.array([-math.sin(head), math.cos(head)])
        offs = (np.arange(size) - (size - 1) / 2) * gap
        return [centre + o * side for o in offs], [head] * size
    ang = rng.uniform(-math.pi, math.pi)
    if size == 2:
        gap = rng.uniform(0.9, 1.3)
        off = 0.5 * gap * np.array([math.cos(ang), math.sin(ang)])
        return [centre - off, centre + off], [ang, ang + math.pi]
    radius = rng.uniform(0.6, 0.75)
    angles = ang + 2 * math.pi * np.arange(size) / size
    pos = [centre + radius * np.array([math.cos(a), math.sin(a)]) for a in angles]
    return pos, [a + math.pi for a in angles]


def busy_airport(
    *,
    rng: np.random.Generator | int,
    n_groups: int | None = None,
    n_singles: int | None = None,
    n_flow: int | None = None,
    n_walkers: int | None = None,
    n_people: int | None = None,
    walking_groups: int | None = None,
    crossing_group: bool = True,
    flow_speed: float = 0.9,
    walker_speed: float = 0.4,
    moving: bool = True,
) -> Scene:
    """A 10 m x 10 m busy airport hall: groups, single people, a flow and walkers to the gate.

    The robot starts at ``(0.8, 2.5)`` facing +x; the goal, ``(9.2, 7.25)``, is in a flow
    lane ``[0, 10] x [6, 8.5]`` whose ``n_flow`` members walk in +x at ``flow_speed``
    (joining the stream early and walking with it is *merging*). Below the lane:

    * ``n_groups`` related groups, pairs and threes alternately (every two members of a
      group are related). Group 0 (``crossing_group``) is a pair standing across the
      straight line from the start to the goal, 45% of the way along it, 1.2 m apart and
      facing each other, so that going straight means cutting through it. The others
      stand (a pair 0.9-1.3 m apart facing each other, a three on a circle facing its
      centre) with centres uniform in ``[1.5, 8.5] x [0.8, 5.2]``, except the last
      ``walking_groups``, which walk side by side toward -x (heading ``pi`` +- 0.5 rad)
      at 0.5 m/s.
    * ``n_walkers`` (at most 4) people walking toward the goal at ``walker_speed``, in a
      column 2 m to the right of the straight line (walker ``j`` at ``1.5 + 1.8 j`` m
      along it, +- 0.15 m), heading along it (within 45 degrees of the direction to the
      goal, so their wakes count for the ``slipstream`` feature): following in their
      wakes is *slipstreaming*, a detour from the straight line. The column passes the
      crossing group 1.4 m away, so that its push leaves the group standing.
    * ``n_singles`` single people standing or strolling (speed uniform in ``[0, 0.8]``
      m/s, random heading) anywhere in ``[0, 10] x [0, 5.5]``.

    People other than flow members keep 1 m from the start and the goal; nobody is
    within 1 m of the start. There are no obstacles. ``n_people`` sets every count at
    once (:func:`airport_counts`): ``n_people=30`` is the replanning benchmark's scene.

    Parameters
    ----------
    rng : numpy.random.Generator or int
    n_groups, n_singles, n_flow, n_walkers : int, optional
        Defaults 3, 3, 8, 3 (21 people: the groups are a pair, a three and a pair).
    n_people : int, optional
        The total number of people, split by :func:`airport_counts`; then none of the
        four counts may be given.
    walking_groups : int, optional
        How many of the groups (the last ones, never the crossing group) walk; by default
        one where a group other than the crossing group exists, else none (so that every
        ``n_people`` >= 2 gives a scene).
    crossing_group : bool, default True
    flow_speed : float, default 0.9
        m/s, >= 0.
    walker_speed : float, default 0.4
        m/s, > 0 (people walking slowly with luggage); below the speed at which a robot
        on a controller graph crosses the hall (0.45-0.5 m/s on average, under its top
        speed 0.8 m/s), so that it can catch up and keep up in a wake (at 0.5 m/s the
        timed optimal slipstream path of 2 seeds in 5 met no wake).
    moving : bool, default True
        Move the people with the default :class:`SocialForceModel`.

    Returns
    -------
    Scene
        All of ``ALL_FEATURE_NAMES`` (``slipstream`` included). People are ordered:
        groups (group 0 first), flow members, walkers, singles; the scene's relations
        join the members of each group and its one flow lists the flow members.

    Raises
    ------
    WorldError
        For a count that is not an integer >= 0 (``n_walkers`` at most 4), ``n_people``
        given with a count, more walking groups than groups that can walk, a bad speed or
        flag, or people that do not fit (ask for fewer).
    """
    gen = _as_rng(rng)
    counts = {"n_groups": n_groups, "n_singles": n_singles, "n_flow": n_flow}
    counts["n_walkers"] = n_walkers
    if n_people is not None:
        given = [k for k, v in counts.items() if v is not None]
        if given:
            raise WorldError(
                f"`n_people` = {n_people!r} sets every count, so {given} must not be given too"
            )
        counts = airport_counts(n_people)
    defaults = {"n_groups": 3, "n_singles": 3, "n_flow": 8, "n_walkers": 3}
    counts = {
        k: check_int(k, defaults[k] if v is None else v, lower=0, error=WorldError)
        for k, v in counts.items()
    }
    if counts["n_walkers"] > MAX_AIRPORT_WALKERS:
        raise WorldError(
            f"`n_walkers` must be at most {MAX_AIRPORT_WALKERS} (the column ends short of the "
            f"goal), got {counts['n_walkers']}"
        )
    for name, flag in (("moving", moving), ("crossing_group", crossing_group)):
        if not isinstance(flag, bool):
            raise WorldError(f"`{name}` must be True or False, got {flag!r}")
    can_walk = counts["n_groups"] - int(crossing_group and counts["n_groups"] > 0)
    if walking_groups is None:
        walking_groups = min(1, can_walk)
    walking_groups = check_int("walking_groups", walking_groups, lower=0, error=WorldError)
    if walking_groups > can_walk:
        raise WorldError(
            f"`walking_groups` = {walking_groups} exceeds the {can_walk} groups that can walk "
            f"(n_groups = {counts['n_groups']}, the crossing group stands)"
        )
    flow_speed = check_real("flow_speed", flow_speed, lower=0, error=WorldError)
    walker_speed = check_real("walker_speed", walker_speed, lower=0, strict=True, error=WorldError)
    area = (10.0, 10.0)
    start = np.array(_BUSY_START)
    goal = np.array(_BUSY_GOAL)
    line = goal - start[:2]
    length = float(np.hypot(*line))
    u = line / length
    right = np.array([u[1], -u[0]])
    free = _free_fn(area, (), 0.35)
    ok = _clear_of(free, [start[:2], goal])
    below = (0.0, 0.0, 10.0, 5.5)
    placed: list[np.ndarray] = []
    pos: list[np.ndarray] = []
    head: list[float] = []
    speeds: list[float] = []
    relations: list[list[int]] = []
    # walkers toward the goal: placed first (fixed column), listed after the flow
    walkers = [
        start[:2]
        + (_WALKER_FIRST + _WALKER_GAP * j) * u
        + _WALKER_OFFSET * right
        + gen.uniform(-0.15, 0.15, size=2)
        for j in range(counts["n_walkers"])
    ]
    placed.extend(walkers)
    sizes = _group_sizes(counts["n_groups"])
    n_walking_from = counts["n_groups"] - walking_groups
    for g, size in enumerate(sizes):
        walking = g >= n_walking_from
        if g == 0 and crossing_group:
            centre = start[:2] + 0.45 * length * u
            members = [centre - 0.6 * right, centre + 0.6 * right]
            heads = [math.atan2(right[1], right[0]), math.atan2(-right[1], -right[0])]
        else:
            for _ in range(5000):
                centre = gen.uniform((1.5, 0.8), (8.5, 5.2))
                members, heads = _group_at(centre, size, gen, walking=walking)
                if all(ok(p) for p in members) and all(
                    np.hypot(*(p - q)) >= 1.0 for p in members for q in placed
                ):
                    break
            else:
                raise WorldError(
                    f"could not place group {g} of {counts['n_groups']} (size {size}) in "
                    "[1.5, 8.5] x [0.8, 5.2], 1 m from everyone placed: ask for fewer people"
                )
        base = len(pos)
        placed.extend(members)
        pos.extend(members)
        head.extend(heads)
        speeds.extend([0.5 if walking else 0.0] * len(members))
        relations.extend(
            [base + i, base + k] for i in range(len(members)) for k in range(i + 1, len(members))
        )
    keep_start = _clear_of(free, [start[:2]])
    flow_pos = _place(
        gen, counts["n_flow"], _BUSY_LANE, ok=keep_start, placed=placed, min_sep=0.8,
        what="flow member",
    )  # fmt: skip
    first_flow = len(pos)
    placed.extend(flow_pos)
    pos.extend(flow_pos)
    head.extend([0.0] * counts["n_flow"])
    speeds.extend([float(flow_speed)] * counts["n_flow"])
    pos.extend(walkers)
    head.extend([math.atan2(u[1], u[0])] * len(walkers))
    speeds.extend([float(walker_speed)] * len(walkers))
    singles = _strollers(gen, counts["n_singles"], below, ok=ok, placed=placed)
    people = (pos + singles[0], head + singles[1], speeds + singles[2])
    flow = Flow(
        Rectangle(*_BUSY_LANE),
        [1.0, 0.0],
        flow_speed,
        np.arange(first_flow, first_flow + counts["n_flow"]),
    )
    return _scene(
        area,
        start,
        goal,
        people,
        names=ALL_FEATURE_NAMES,
        moving=moving,
        relations=relations,
        flows=(flow,),
    )
