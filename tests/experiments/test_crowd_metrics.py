"""Closed-loop metrics from hand-made runs whose answers are known exactly."""

import math

import numpy as np
import pandas as pd
import pytest

from pm_birl.errors import ParameterError
from pm_birl.experiments.behaviour_metrics import BehaviourMetrics, path_metrics
from pm_birl.experiments.crowd_metrics import (
    CLOSED_LOOP_METRIC_NAMES,
    ZONES,
    closed_loop_metrics,
    closed_loop_summary,
    closed_loop_table,
)
from pm_birl.worlds.navigation.presets import busy_airport
from pm_birl.worlds.navigation.scene import Flow, People, Rectangle, Scene


def _scene(positions=(), *, relations=(), flows=(), goal=(9.5, 5.0)):
    pos = np.array(positions, dtype=np.float64).reshape(-1, 2)
    n = pos.shape[0]
    return Scene(
        (10.0, 10.0),
        [0.5, 5.0, 0.0],
        goal,
        people=People(pos, np.zeros(n), np.zeros(n)),
        relations=np.array(relations, dtype=np.int64).reshape(-1, 2),
        flows=flows,
    )


def _straight(x0=1.0, x1=9.0, *, y=5.0, step=0.5, speed=1.0):
    """Poses along y = const from x0 to x1, every `step` m at `speed` m/s."""
    x = np.arange(x0, x1 + step / 2, step)
    times = (x - x0) / speed
    return times, np.column_stack([x, np.full_like(x, y), np.zeros_like(x)])


def _standing(scene, n_t):
    pos = np.broadcast_to(scene.people.positions, (n_t, len(scene.people), 2))
    return pos, np.zeros_like(pos)


def _metrics(scene, times, poses, people=None, vel=None, *, reached=True, collisions=0):
    if people is None:
        people, vel = _standing(scene, len(times))
    return closed_loop_metrics(
        scene, times, poses, people, vel, reached=reached, collisions=collisions
    )


def test_straight_line_at_constant_speed():
    sc = _scene([[5.0, 7.0]])  # one person standing 2 m beside the line
    times, poses = _straight()
    m = _metrics(sc, times, poses)
    assert isinstance(m, BehaviourMetrics) and tuple(m) == CLOSED_LOOP_METRIC_NAMES
    assert m["success"] == 1.0 and m["collisions"] == 0.0
    assert m["time_to_goal"] == pytest.approx(8.0)
    assert m["path_length"] == pytest.approx(8.0)
    assert m["path_irregularity"] == 0.0
    assert m["min_distance"] == pytest.approx(2.0)
    assert m["intimate_time"] == m["intimate_count"] == 0.0
    assert m["personal_time"] == m["personal_count"] == 0.0
    # social zone (3.6 m): |x - 5| < sqrt(3.6^2 - 4) = 2.99, the samples x = 2.5 .. 7.5;
    # 10 whole steps of 0.5 s inside plus half of each step in and out
    assert m["social_time"] == pytest.approx(5.5)
    assert m["social_count"] == 1.0
    assert m["group_crossings"] == 0.0
    assert m["flow_time"] == 0.0 and m["wake_time"] == 0.0
    assert math.isnan(m["flow_alignment"])
    assert "no flow region" in m.undefined["flow_alignment"]
    assert set(m.undefined) == {"flow_alignment"}
    # the speed does not change the lengths, only the times
    slow_t, slow_p = _straight(speed=0.5)
    slow = _metrics(sc, slow_t, slow_p)
    assert slow["time_to_goal"] == pytest.approx(16.0)
    assert slow["social_time"] == pytest.approx(11.0)
    assert slow["path_length"] == pytest.approx(8.0)


def test_crossing_a_pair_link_counts_once_and_going_round_does_not():
    sc = _scene([[5.0, 4.0], [5.0, 6.0]], relations=[[0, 1]])
    times, through = _straight()  # passes x = 5 exactly on a sample: counted once
    assert _metrics(sc, times, through)["group_crossings"] == 1.0
    t2, shifted = _straight(1.2, 8.7)  # no sample on the link
    assert _metrics(sc, t2, shifted)["group_crossings"] == 1.0
    _, beyond = _straight(y=7.0)  # beyond the end of the link: not between them
    assert _metrics(sc, times, beyond)["group_crossings"] == 0.0
    # there and back again: two crossings
    back = np.vstack([through, through[::-1][1:]])
    t_back = np.arange(len(back)) * 0.5
    assert _metrics(sc, t_back, back)["group_crossings"] == 2.0
    # a robot standing still while the pair walks past it does not cross (its motion does)
    n_t = 21
    still = np.tile([5.0, 5.0, 0.0], (n_t, 1))
    walk = np.linspace(-3.0, 3.0, n_t)
    pair = np.stack([np.column_stack([3.0 + walk, np.full(n_t, y)]) for y in (4.0, 6.0)], 1)
    vel = np.zeros_like(pair)
    m = _metrics(sc, np.arange(n_t) * 0.3, still, pair, vel)
    assert m["group_crossings"] == 0.0
    assert (
        math.isnan(m["path_irregularity"]) and "did not move" in m.undefined["path_irregularity"]
    )


def test_crossing_a_walking_pair_is_judged_at_each_steps_instant():
    # the pair walks in +y while the robot drives in +x along y = 5: the robot crosses
    # their link only if the link still spans y = 5 when the robot passes x = 5
    sc = _scene([[5.0, 4.0], [5.0, 6.0]], relations=[[0, 1]])
    times, poses = _straight()  # at x = 5 at t = 4 s
    n_t = len(times)
    # the step across x = 5 is judged at t = 4.25 s: the link spans y in [4, 6] + 4.25 v
    for speed, crossings in ((0.1, 1.0), (0.5, 0.0)):
        shift = speed * times
        pair = np.stack(
            [
                np.column_stack([np.full(n_t, 5.0), 4.0 + shift]),
                np.column_stack([np.full(n_t, 5.0), 6.0 + shift]),
            ],
            1,
        )
        vel = np.zeros_like(pair)
        vel[..., 1] = speed
        assert _metrics(sc, times, poses, pair, vel)["group_crossings"] == crossings


def test_a_zone_entry_is_counted_once_per_entry_and_person():
    sc = _scene([[5.0, 6.0]])
    # approach to 1.0 m from the person (personal zone, not intimate), stay, leave
    y = np.r_[np.linspace(2.0, 5.0, 7), [5.0] * 5, np.linspace(5.0, 2.0, 7)]
    poses = np.column_stack([np.full(y.size, 5.0), y, np.full(y.size, np.pi / 2)])
    times = np.arange(y.size) * 0.5
    m = _metrics(sc, times, poses, reached=False)
    assert m["personal_count"] == 1.0 and m["intimate_count"] == 0.0
    assert m["min_distance"] == pytest.approx(1.0)
    # inside the personal zone (d < 1.2): the 7 samples at y = 5; 6 whole steps + 2 halves
    assert m["personal_time"] == pytest.approx(3.5)
    assert math.isnan(m["time_to_goal"]) and "did not reach" in m.undefined["time_to_goal"]
    assert m["success"] == 0.0
    # twice in and out: two entries
    twice = np.vstack([poses, poses[1:]])
    m2 = _metrics(sc, np.arange(len(twice)) * 0.5, twice)
    assert m2["personal_count"] == 2.0
    # two people in the zone at once: one entry each; starting inside counts as an entry
    sc2 = _scene([[5.0, 6.0], [4.0, 5.0]])
    m3 = _metrics(sc2, times, poses)
    assert m3["personal_count"] == 2.0
    start_inside = _metrics(sc, times[7:12], poses[7:12])
    assert start_inside["personal_count"] == 1.0
    assert start_inside["personal_time"] == pytest.approx(2.0)


def test_zones_are_halls():
    assert ZONES == {"intimate": 0.45, "personal": 1.2, "social": 3.6}


def test_zig_zag_irregularity_is_total_heading_change_per_metre():
    sc = _scene()
    x = np.arange(5.0)
    y = np.array([0.0, 1.0, 0.0, 1.0, 0.0]) + 4.0
    theta = np.array([1, -1, 1, -1, 1]) * np.pi / 4
    poses = np.column_stack([x + 1.0, y, theta])
    m = _metrics(sc, np.arange(5.0), poses)
    assert m["path_length"] == pytest.approx(4 * math.sqrt(2))
    assert m["path_irregularity"] == pytest.approx(4 * (np.pi / 2) / (4 * math.sqrt(2)))
    assert m["min_distance"] == math.inf and m["social_count"] == 0.0
    # a heading change across +-pi is the short way round
    wrap = np.array([[1.0, 5.0, 3.1], [2.0, 5.0, -3.1]])
    assert _metrics(sc, [0.0, 1.0], wrap)["path_irregularity"] == pytest.approx(2 * np.pi - 6.2)


def test_flow_lane_time_and_alignment():
    lane = Flow(Rectangle(0.0, 4.0, 10.0, 6.0), [1.0, 0.0], 1.0, np.zeros(0, dtype=np.int64))
    sc = _scene(flows=(lane,))
    times, poses = _straight()
    m = _metrics(sc, times, poses)
    assert m["flow_time"] == pytest.approx(8.0) and m["flow_alignment"] == pytest.approx(1.0)
    slanted = poses.copy()
    slanted[:, 2] = np.pi / 3
    assert _metrics(sc, times, slanted)["flow_alignment"] == pytest.approx(0.5)
    # half the run in the lane: the samples x in [5, 9] are inside (y = 5), x < 5 at y = 7
    half = poses.copy()
    half[half[:, 0] < 5.0, 1] = 7.0
    m = _metrics(sc, times, half)
    assert m["flow_time"] == pytest.approx(4.25)  # 8 whole steps of 0.5 s, half the entry
    _, outside = _straight(y=8.0)
    m = _metrics(sc, times, outside)
    assert m["flow_time"] == 0.0 and math.isnan(m["flow_alignment"])
    assert "never enters" in m.undefined["flow_alignment"]


def test_wake_time_behind_a_person_walking_to_the_goal():
    sc = _scene([[2.5, 5.0]])
    times, poses = _straight(1.0, 6.0)  # robot at 1 m/s, 1.5 m behind the walker
    walker = (poses[:, :2] + [1.5, 0.0])[:, None, :]
    vel = np.broadcast_to([1.0, 0.0], walker.shape).copy()
    m = _metrics(sc, times, poses, walker, vel)
    assert m["wake_time"] == pytest.approx(times[-1])
    assert m["min_distance"] == pytest.approx(1.5)
    assert m["personal_time"] == 0.0 and m["social_time"] == pytest.approx(times[-1])
    # the same positions without walking: nobody has a wake
    assert _metrics(sc, times, poses, walker, 0 * vel)["wake_time"] == 0.0
    # walking away from the goal: no wake toward it
    assert _metrics(sc, times, poses, walker, -vel)["wake_time"] == 0.0


def test_static_scene_agrees_with_path_metrics():
    sc = busy_airport(rng=0, moving=False)
    x = np.linspace(0.8, 9.2, 85)
    y = np.linspace(2.5, 7.25, 85)
    theta = np.full(85, math.atan2(4.75, 8.4))
    poses = np.column_stack([x, y, theta])
    times = np.arange(85) * 0.2
    pos = np.broadcast_to(sc.people.positions, (85, len(sc.people), 2))
    vel = np.broadcast_to(sc.people.velocities, pos.shape)
    m = closed_loop_metrics(sc, times, poses, pos, vel, reached=True, collisions=0)
    ref = path_metrics(sc, poses, 0.2)
    for name in ("min_distance", "path_length", "time_to_goal", "flow_alignment", "wake_time"):
        assert m[name] == pytest.approx(ref[name], abs=1e-9), name
    # the straight line cuts the crossing group's link once
    assert m["group_crossings"] == 1.0


def test_collided_run_that_arrived_is_no_success():
    sc = _scene()
    times, poses = _straight()
    m = _metrics(sc, times, poses, collisions=2)
    assert m["success"] == 0.0 and m["collisions"] == 2.0
    assert m["time_to_goal"] == pytest.approx(8.0)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"scene": "lobby"}, "`scene` must be a Scene"),
        ({"times": [0.0, 1.0, 1.0]}, "`times` must increase strictly"),
        ({"times": [[0.0, 1.0, 2.0]]}, r"`times` must have shape \(T,\)"),
        ({"times": [0.0, np.nan, 2.0]}, "`times` must be a finite array"),
        ({"poses": np.zeros((3, 2))}, r"`poses` must have shape \(T, 3\) = \(3, 3\)"),
        ({"poses": np.full((3, 3), np.inf)}, "`poses` must be a finite array"),
        ({"people": np.zeros((3, 2, 2))}, r"`people` must have shape \(T, P, 2\) = \(3, 1, 2\)"),
        ({"people_velocities": np.zeros((2, 1, 2))}, "`people_velocities` must have shape"),
        ({"people": "here"}, "`people` must be a finite array"),
        ({"reached": 1}, "`reached` must be True or False"),
        ({"collisions": -1}, "`collisions` must be an integer >= 0"),
        ({"collisions": 1.5}, "`collisions` must be an integer >= 0"),
    ],
)
def test_bad_input_is_named(change, match):
    args = {
        "scene": _scene([[5.0, 7.0]]),
        "times": [0.0, 1.0, 2.0],
        "poses": np.column_stack([[1.0, 2.0, 3.0], [5.0] * 3, [0.0] * 3]),
        "people": np.tile([5.0, 7.0], (3, 1, 1)),
        "people_velocities": np.zeros((3, 1, 2)),
        "reached": True,
        "collisions": 0,
    } | change
    with pytest.raises(ParameterError, match=match):
        closed_loop_metrics(
            args["scene"],
            args["times"],
            args["poses"],
            args["people"],
            args["people_velocities"],
            reached=args["reached"],
            collisions=args["collisions"],
        )


def _run(time_to_goal, *, success=1.0):
    m = dict.fromkeys(CLOSED_LOOP_METRIC_NAMES, 0.0)
    m.update(success=success, time_to_goal=time_to_goal)
    why = {} if not math.isnan(time_to_goal) else {"time_to_goal": "did not reach"}
    return BehaviourMetrics(m, why)


def test_summary_median_interval_and_success_rate():
    runs = [_run(float(t)) for t in range(21)] + [_run(math.nan, success=0.0)]
    s = closed_loop_summary(runs, draws=np.arange(22) // 2)
    assert s["median"].dims == ("metric",) and list(s["metric"].values) == list(
        CLOSED_LOOP_METRIC_NAMES
    )
    t = s.sel(metric="time_to_goal")
    assert float(t["median"]) == 10.0 and int(t["n_defined"]) == 21
    assert float(t["lower"]) == pytest.approx(1.0) and float(t["upper"]) == pytest.approx(19.0)
    assert float(s["success_rate"]) == pytest.approx(21 / 22)
    assert int(s["n_runs"]) == 22 and int(s["n_draws"]) == 11
    assert s.attrs["undefined"] == {"time_to_goal": ["did not reach"]}
    assert s.attrs["interval"] == 0.9
    # a 50% interval, and a table given as a DataFrame or as the tidy Dataset
    half = closed_loop_summary(pd.DataFrame([dict(r) for r in runs]), interval=0.5)
    assert float(half.sel(metric="time_to_goal")["lower"]) == pytest.approx(5.0)
    table = closed_loop_table(runs, draws=np.arange(22))
    assert table["time_to_goal"].dims == ("run",) and "draw" in table.coords
    assert closed_loop_summary(table)["median"].equals(s["median"])


def test_summary_of_inf_and_undefined_metrics():
    runs = [_run(math.nan, success=0.0) for _ in range(3)]
    for r in runs:
        r["min_distance"] = math.inf
    s = closed_loop_summary(runs)
    assert float(s.sel(metric="min_distance")["median"]) == math.inf
    assert math.isnan(float(s.sel(metric="time_to_goal")["median"]))
    assert int(s.sel(metric="time_to_goal")["n_defined"]) == 0
    assert float(s["success_rate"]) == 0.0 and "n_draws" not in s


def test_summary_bad_input():
    runs = [_run(1.0)]
    with pytest.raises(ParameterError, match="`interval` must be a number in"):
        closed_loop_summary(runs, interval=1.0)
    with pytest.raises(ParameterError, match="at least one run"):
        closed_loop_summary([])
    with pytest.raises(ParameterError, match=r"`runs\[0\]` lacks the metrics \['wake_time'\]"):
        closed_loop_summary([{k: 0.0 for k in CLOSED_LOOP_METRIC_NAMES[:-1]}])
    with pytest.raises(ParameterError, match="must be a number"):
        closed_loop_summary([dict(runs[0], success="yes")])
    with pytest.raises(ParameterError, match="`draws` must be an int array"):
        closed_loop_summary(runs, draws=[0, 1])
    with pytest.raises(ParameterError, match="`runs` must be a sequence"):
        closed_loop_summary(42)
    with pytest.raises(ParameterError, match="must not be given with a Dataset"):
        closed_loop_summary(closed_loop_table(runs), draws=[0])
