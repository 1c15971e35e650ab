"""Scene presets and the paper's reference weights."""

import numpy as np
import pytest

from pm_birl.errors import ParameterError, WorldError
from pm_birl.worlds.navigation.features import ALL_FEATURE_NAMES, FEATURE_NAMES
from pm_birl.worlds.navigation.presets import (
    airport,
    airport_counts,
    busy_airport,
    corridor,
    lobby,
    reference_weights,
    street,
)


@pytest.mark.parametrize("make", [lobby, corridor, airport, street, busy_airport])
def test_presets_are_seeded_valid_and_ten_by_ten(make):
    a, b, c = make(rng=4), make(rng=np.random.default_rng(4)), make(rng=5)
    assert a.area == (10.0, 10.0)
    np.testing.assert_array_equal(a.people.positions, b.people.positions)
    assert not np.array_equal(a.people.positions, c.people.positions)
    assert a.is_free(a.people.positions, margin=0.35 - a.robot_radius).all()
    d = np.hypot(*(a.people.positions - a.start[:2]).T)
    assert a.flows or d.min() >= 1.0


def test_lobby_has_standing_related_pairs():
    s = lobby(rng=0, n_groups=3, n_singles=2)
    assert s.relations.shape == (3, 2) and len(s.people) == 8 and not s.moving
    pairs = s.people.positions[s.relations]
    gaps = np.hypot(*(pairs[:, 0] - pairs[:, 1]).T)
    assert ((gaps >= 0.9) & (gaps <= 1.3)).all()
    np.testing.assert_array_equal(s.people.speeds[s.relations.ravel()], 0.0)
    assert s.feature_names == ("relation", "social", "goal_deviation", "time")


def test_corridor_flow_and_merge_features():
    s = corridor(rng=0)
    assert s.moving and len(s.flows) == 1 and len(s.flows[0].members) == len(s.people)
    # the flow keeps going: after 20 s everybody is still in (or within 0.5 m of) the lane,
    # recycled into x in [0, 10], and walking at about the flow speed in +x
    later = s.at_time(20.0)
    pos = later.people.positions
    assert (pos[:, 0] >= 0).all() and (pos[:, 0] <= 10).all()
    assert (pos[:, 1] >= 2.5).all() and (pos[:, 1] <= 5.5).all()
    assert np.median(later.people.velocities[:, 0]) == pytest.approx(1.2, abs=0.2)
    # walking with the flow in the lane costs no flow heading; against it, 2 per second
    with_flow = np.column_stack([np.linspace(1, 9, 41), np.full(41, 3.75), np.zeros(41)])
    against = with_flow.copy()
    against[:, 2] = np.pi
    k = s.feature_names.index("flow_heading")
    assert s.path_features(with_flow, 0.1)[k] == pytest.approx(0.0, abs=1e-12)
    assert s.path_features(against, 0.1)[k] == pytest.approx(8.0)


def test_airport_mixes_groups_and_flow():
    s = airport(rng=2)
    assert s.feature_names == FEATURE_NAMES
    assert s.relations.shape[0] == 2 and len(s.flows[0].members) == 8
    assert s.flows[0].region.contains(s.goal[None])[0]


def test_polite_robot_pays_less_than_rude_through_a_group():
    # crossing between a pair versus going around it, scored by polite and rude weights
    s = lobby(rng=0, n_groups=1, n_singles=0)
    a, b = s.people.positions[s.relations[0]]
    mid = (a + b) / 2
    normal = np.array([-(b - a)[1], (b - a)[0]]) / np.hypot(*(b - a))
    through = np.linspace(mid - 2 * normal, mid + 2 * normal, 41)
    around = np.linspace(mid - 2 * normal, mid + 2 * normal, 41)
    around += np.outer(np.sin(np.linspace(0, np.pi, 41)), 2.5 * (b - a) / np.hypot(*(b - a)))
    heading = np.arctan2(normal[1], normal[0])
    paths = np.stack([np.column_stack([p, np.full(41, heading)]) for p in (through, around)])
    phi = s.paths_features(paths, 0.1)
    polite = phi @ reference_weights("polite", feature_names=s.feature_names)
    rude = phi @ reference_weights("rude", feature_names=s.feature_names)
    r = s.feature_names.index("relation")
    assert phi[0, r] > 0.5 and phi[1, r] < 0.05 * phi[0, r]
    assert polite[1] > polite[0]  # polite prefers going around
    # rude weighs neither people term: the two paths differ for it by goal deviation only
    assert polite[1] - polite[0] > 10 * abs(rude[1] - rude[0])


def test_reference_weights_are_negated_costs():
    np.testing.assert_allclose(reference_weights("polite"), [-2.0, -1.35, -0.002])
    np.testing.assert_allclose(reference_weights("merge"), [-0.0001, -12.75, -0.0023])
    w = reference_weights("sociable", feature_names=FEATURE_NAMES)
    np.testing.assert_allclose(w, [-1.0, -0.25, -0.5, 0, 0, 0, 0])
    with pytest.raises(ParameterError, match="behaviour"):
        reference_weights("shy")
    with pytest.raises(ParameterError, match="lacks"):
        reference_weights("polite", feature_names=("social", "time"))
    with pytest.raises(ParameterError, match="bogus"):
        reference_weights("rude", feature_names=("bogus",))


def test_street_walkers_lead_toward_the_goal_beside_the_direct_line():
    a, b = street(rng=3), street(rng=np.random.default_rng(3))
    np.testing.assert_array_equal(a.people.positions, b.people.positions)
    assert not a.moving and a.feature_names == ("social", "slipstream", "goal_deviation", "time")
    walkers = a.people.positions[:3]
    np.testing.assert_allclose(walkers[:, 0], [3.0, 5.0, 7.0], atol=0.2)
    assert ((walkers[:, 1] >= 6.3) & (walkers[:, 1] <= 6.9)).all()
    np.testing.assert_array_equal(a.people.speeds, [1.0] * 3 + [0.0] * 4)
    # following the lane behind the walkers is in a wake much longer than the direct line
    k = a.feature_names.index("slipstream")
    x = np.linspace(1.0, 9.0, 81)
    direct = np.column_stack([x, np.full(81, 5.0), np.zeros(81)])
    lane = np.column_stack([x, np.full(81, walkers[:, 1].mean()), np.zeros(81)])
    assert a.path_features(direct, 0.1)[k] == pytest.approx(8.0, abs=0.05)  # never in a wake
    assert a.path_features(lane, 0.1)[k] < 5.0
    with pytest.raises(ParameterError, match="`n_walkers` must be at most 3"):
        street(rng=0, n_walkers=4)
    with pytest.raises(ParameterError, match="`walker_speed` must be a finite number > 0"):
        street(rng=0, walker_speed=0.0)


def _cuts(a, b, p, q) -> bool:
    """Whether segment pq crosses segment ab."""

    def cross(u, v):
        return u[0] * v[1] - u[1] * v[0]

    return (
        cross(b - a, p - a) * cross(b - a, q - a) < 0
        and cross(q - p, a - p) * cross(q - p, b - p) < 0
    )


def test_busy_airport_holds_groups_singles_a_flow_and_walkers():
    s = busy_airport(rng=1)
    assert s.moving and s.feature_names == ALL_FEATURE_NAMES and s.obstacles == ()
    assert len(s.people) == 21  # a pair, a three, a pair; 8 in the flow; 3 walkers; 3 singles
    rel = s.relations.tolist()
    assert rel == [[0, 1], [2, 3], [2, 4], [3, 4], [5, 6]]
    (flow,) = s.flows
    assert flow.region.contains(s.goal[None])[0]
    np.testing.assert_array_equal(flow.members, np.arange(7, 15))
    pos, speeds = s.people.positions, s.people.speeds
    assert flow.region.contains(pos[flow.members]).all()
    np.testing.assert_array_equal(speeds[flow.members], 0.9)
    # group 0 stands across the straight line from the start to the goal; the last walks
    assert _cuts(pos[0], pos[1], s.start[:2], s.goal)
    np.testing.assert_array_equal(speeds[:5], 0.0)
    np.testing.assert_array_equal(speeds[5:7], 0.5)
    # the walkers walk along the line toward the goal at walker_speed, 2 m to its right
    walkers = pos[15:18]
    line = (s.goal - s.start[:2]) / np.hypot(*(s.goal - s.start[:2]))
    np.testing.assert_allclose(s.people.headings[15:18], np.arctan2(line[1], line[0]))
    to_goal = np.arctan2(*(s.goal - walkers).T[::-1])
    assert (np.abs(to_goal - s.people.headings[15:18]) < np.radians(45)).all()
    np.testing.assert_array_equal(speeds[15:18], 0.4)
    rel = walkers - s.start[:2]
    side = line[0] * rel[:, 1] - line[1] * rel[:, 0]
    assert (side < -1.7).all() and (side > -2.3).all()
    # nobody near the start; only flow members may be near the goal
    assert np.hypot(*(pos - s.start[:2]).T).min() >= 1.0
    others = np.setdiff1d(np.arange(len(pos)), flow.members)
    assert np.hypot(*(pos[others] - s.goal).T).min() >= 1.0


def test_busy_airport_separates_merge_and_slipstream_from_the_straight_line():
    s = busy_airport(rng=0, moving=False)
    k_flow = s.feature_names.index("flow_heading")
    k_slip = s.feature_names.index("slipstream")
    start, goal = s.start[:2], s.goal

    def path(points):  # 0.05 m apart: 0.5 m/s with dt = 0.1 s
        pts = np.concatenate(
            [
                np.linspace(a, b, max(2, int(np.hypot(*(b - a)) / 0.05)), endpoint=False)
                for a, b in zip(points[:-1], points[1:], strict=True)
            ]
            + [points[-1][None]]
        )
        d = np.diff(pts, axis=0)
        theta = np.r_[np.arctan2(d[:, 1], d[:, 0]), np.arctan2(d[-1, 1], d[-1, 0])]
        return np.column_stack([pts, theta])

    straight = path([start, goal])
    # merging: rise below the lane, then enter it at a shallow angle (16 degrees, not 30)
    merged = path([start, np.array([4.0, 5.8]), goal])
    phi_s, phi_m = s.path_features(straight, 0.1), s.path_features(merged, 0.1)
    assert phi_m[k_flow] < 0.6 * phi_s[k_flow]
    # behind the first walker, along the column, less of the time is outside a wake
    w0 = s.people.positions[15]
    head = s.people.headings[15]
    behind = w0 - 1.5 * np.array([np.cos(head), np.sin(head)])
    follow = path([start, behind, w0 - 0.8 * np.array([np.cos(head), np.sin(head)]), goal])
    k_time = s.feature_names.index("time")
    rate = [s.path_features(p, 0.1) for p in (follow, straight)]
    rate = [phi[k_slip] / phi[k_time] for phi in rate]
    assert rate[0] < rate[1] - 0.05, rate


def test_busy_airport_moves_and_scales_to_thirty_people():
    s = busy_airport(rng=2)
    later = s.at_time(5.0)
    walkers = slice(15, 18)
    line = (s.goal - s.start[:2]) / np.hypot(*(s.goal - s.start[:2]))
    along = (later.people.positions[walkers] - s.people.positions[walkers]) @ line
    # 2 m at 0.4 m/s, give or take the crowd (a walker may be held up behind someone)
    assert (along > 0.5).all() and (along < 2.2).all() and np.median(along) > 1.5
    members = s.flows[0].members
    assert (later.people.positions[members, 1] > 5.5).all()
    assert airport_counts(30) == {"n_groups": 4, "n_singles": 6, "n_flow": 10, "n_walkers": 4}
    big = busy_airport(rng=0, n_people=30)
    assert len(big.people) == 30 and len(big.flows[0].members) == 10
    assert big.relations.shape == (8, 2)  # pair, three, pair, three
    few = busy_airport(rng=0, n_groups=0, n_singles=0, n_flow=0, n_walkers=0, walking_groups=0)
    assert len(few.people) == 0


@pytest.mark.parametrize("n_people", [2, 7, 14, 18, 21, 30])
def test_busy_airport_every_total_gives_a_scene(n_people):
    # the default walking group is one the counts can make: 14 people have only the
    # crossing group, which stands (it raised "walking_groups = 1 exceeds" before)
    s = busy_airport(rng=0, n_people=n_people)
    assert len(s.people) == n_people
    walking = s.people.speeds[: 2 * airport_counts(n_people)["n_groups"]] > 0
    if airport_counts(n_people)["n_groups"] <= 1:
        assert not walking.any()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_walkers": 5}, "`n_walkers` must be at most 4"),
        ({"n_groups": -1}, "`n_groups` must be"),
        ({"n_people": 30, "n_flow": 3}, r"sets every count, so \['n_flow'\]"),
        ({"n_people": 1}, "`n_people` must be"),
        ({"n_groups": 1, "walking_groups": 1}, "`walking_groups` = 1 exceeds the 0 groups"),
        ({"walking_groups": -1}, "`walking_groups` must be"),
        ({"walker_speed": 0.0}, "`walker_speed` must be a finite number > 0"),
        ({"flow_speed": -1.0}, "`flow_speed` must be"),
        ({"moving": "yes"}, "`moving` must be True or False"),
        ({"n_singles": 400}, "could not place"),
        ({"rng": "zero"}, "`rng` must be"),
    ],
)
def test_busy_airport_bad_arguments_are_world_errors(kwargs, match):
    with pytest.raises(WorldError, match=match):
        busy_airport(**({"rng": 0} | kwargs))
