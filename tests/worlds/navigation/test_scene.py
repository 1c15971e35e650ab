"""Scene validation, free space, path integration, moving scenes and plotting."""

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from pm_birl.errors import PMBirlError, WorldError
from pm_birl.worlds.navigation.crowd import SocialForceModel
from pm_birl.worlds.navigation.features import FEATURE_NAMES
from pm_birl.worlds.navigation.plotting import personal_space_outline, plot_scene
from pm_birl.worlds.navigation.scene import Circle, Flow, People, Rectangle, Scene


def _people(n=3):
    return People(
        [[5.0, 5.0], [5.0, 6.0], [2.0, 8.0]][:n], [0.0, np.pi, 1.0][:n], [0.0, 0.0, 1.0][:n]
    )


def _scene(**kw):
    base = dict(
        obstacles=(Circle([7.0, 3.0], 0.5), Rectangle(0.0, 9.5, 10.0, 10.0)),
        people=_people(),
        relations=[[0, 1]],
    )
    base.update(kw)
    return Scene((10.0, 10.0), [1.0, 1.0, 0.0], [9.0, 8.0], **base)


def test_valid_scene_keeps_read_only_arrays():
    s = _scene()
    assert s.feature_names == FEATURE_NAMES
    assert s.start.shape == (3,) and s.goal.shape == (2,)
    assert not s.start.flags.writeable and not s.people.positions.flags.writeable
    assert s.relations.dtype == np.int64 and s.relations.shape == (1, 2)
    np.testing.assert_allclose(s.people.velocities[2], [np.cos(1.0), np.sin(1.0)])


@pytest.mark.parametrize(
    ("kw", "needle"),
    [
        ({"start": [7.0, 3.0, 0.0]}, "`start`"),  # inside a circle
        ({"start": [-1.0, 3.0, 0.0]}, "outside the area"),
        ({"goal": [5.0, 9.8]}, "`goal`"),  # inside the wall
        ({"goal": [5.0, 11.0]}, "outside the area"),
        ({"start": [1.0, 1.0]}, "shape (3,)"),
        ({"relations": [[0, 7]]}, "missing person"),
        ({"relations": [[1, 1]]}, "themselves"),
        ({"relations": [[0.0, 1.0]]}, "int array"),
        ({"goal_radius": -0.1}, "goal_radius"),
        ({"robot_radius": 0.0}, "robot_radius"),
        ({"feature_names": ("social", "bogus")}, "bogus"),
        ({"feature_names": ("social", "social")}, "distinct"),
        ({"obstacles": ("wall",)}, "obstacles[0]"),
        ({"area": (10.0, -1.0)}, "area[1]"),
        ({"time": -1.0}, "time"),
        ({"crowd": "sfm"}, "crowd"),
    ],
)
def test_bad_scene_raises_world_error(kw, needle):
    args = {"area": (10.0, 10.0), "start": [1.0, 1.0, 0.0], "goal": [9.0, 8.0]}
    rest = {k: v for k, v in kw.items() if k not in args}
    args.update({k: v for k, v in kw.items() if k in args})
    with pytest.raises(WorldError, match=None) as info:
        _scene_from(args, rest)
    assert needle in str(info.value)
    assert isinstance(info.value, PMBirlError) and isinstance(info.value, ValueError)


def _scene_from(args, rest):
    base = dict(
        obstacles=(Circle([7.0, 3.0], 0.5), Rectangle(0.0, 9.5, 10.0, 10.0)),
        people=_people(),
        relations=[[0, 1]],
    )
    base.update(rest)
    return Scene(args["area"], args["start"], args["goal"], **base)


def test_start_too_close_to_obstacle_raises():
    with pytest.raises(WorldError, match="robot_radius"):
        Scene((10, 10), [7.6, 3.0, 0.0], [9, 8], obstacles=(Circle([7.0, 3.0], 0.5),))


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (lambda: People([[np.nan, 1.0]], [0.0], [0.0]), "positions"),
        (lambda: People([[1.0, 1.0]], [0.0], [-0.5]), "speeds[0] = -0.5"),
        (lambda: People([[1.0, 1.0]], [0.0, 1.0], [0.0]), "headings"),
        (lambda: People([[1.0, 1.0, 1.0]], [0.0], [0.0]), "(P, 2)"),
        (lambda: People([[1.0, 1.0]], [np.inf], [0.0]), "headings"),
        (lambda: Circle([1.0, 1.0], -0.2), "radius"),
        (lambda: Circle([1.0], 0.2), "center"),
        (lambda: Rectangle(2.0, 0.0, 1.0, 1.0), "x_min < x_max"),
        (lambda: Flow(Rectangle(0, 0, 1, 1), [1.0, 1.0], 1.0), "unit 2-vector"),
        (lambda: Flow(Rectangle(0, 0, 1, 1), [1.0, 0.0], -1.0), "speed"),
        (lambda: Flow((0, 0, 1, 1), [1.0, 0.0], 1.0), "Rectangle"),
        (lambda: Flow(Rectangle(0, 0, 1, 1), [1.0, 0.0], 1.0, [0.5]), "members"),
    ],
)
def test_bad_parts_raise_world_error(make, needle):
    with pytest.raises(WorldError) as info:
        make()
    assert needle in str(info.value)


def test_flow_members_must_exist():
    flow = Flow(Rectangle(0, 0, 10, 2), [1.0, 0.0], 1.0, [0, 5])
    with pytest.raises(WorldError, match=r"flows\[0\].members`\[1\] = 5"):
        _scene(flows=(flow,))


def test_is_free_respects_area_obstacles_and_margin():
    s = _scene()
    pts = np.array([[1.0, 1.0], [7.0, 3.0], [7.0, 3.7], [7.0, 3.9], [5.0, 9.4], [11.0, 1.0]])
    np.testing.assert_array_equal(s.is_free(pts), [True, False, False, True, False, False])
    # 0.9 m from the pillar's centre is 0.4 m from its edge: free with margin 0.1, not 0.2
    assert s.is_free([[7.9, 3.0]], margin=0.1)[0]
    assert not s.is_free([[7.9, 3.0]], margin=0.2)[0]
    assert s.is_free([[5.0, 5.0]]).all()  # people are not obstacles
    with pytest.raises(WorldError, match="xy"):
        s.is_free([1.0, 1.0])
    with pytest.raises(WorldError, match="margin"):
        s.is_free([[1.0, 1.0]], margin=-1.0)


def test_sample_free_is_uniform_free_and_seeded():
    s = _scene()
    a = s.sample_free(500, rng=np.random.default_rng(3))
    b = s.sample_free(500, rng=3)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (500, 2) and s.is_free(a).all()
    # roughly uniform: each half of the free area gets about half the points
    assert 0.4 < np.mean(a[:, 0] < 5.0) < 0.6
    with pytest.raises(WorldError, match="rng"):
        s.sample_free(3, rng=None)


def test_sample_free_refuses_when_space_is_blocked():
    # only [0, 0.3]^2 is free: 0.09 % of the area
    walls = (Rectangle(0.55, 0.0, 10.0, 10.0), Rectangle(0.0, 0.55, 0.55, 10.0))
    s = Scene((10, 10), [0.3, 0.3, 0], [0.25, 0.25], obstacles=walls)
    assert s.is_free(s.sample_free(1, rng=0)).all()
    with pytest.raises(WorldError, match="could not sample 50 free points"):
        s.sample_free(50, rng=0)


def test_path_features_trapezoid_time_and_shape():
    s = _scene()
    path = np.stack([np.linspace(1, 9, 21), np.linspace(1, 8, 21), np.zeros(21)], 1)
    phi = s.path_features(path, 0.5)
    assert phi.shape == (len(FEATURE_NAMES),)
    time = phi[FEATURE_NAMES.index("time")]
    assert time == pytest.approx(20 * 0.5)
    rates = s.feature_rates(path)
    expected = 0.5 * (rates.sum(0) - 0.5 * (rates[0] + rates[-1]))
    np.testing.assert_allclose(phi, expected)
    np.testing.assert_array_equal(s.path_features(path[:1], 0.5), np.zeros(len(FEATURE_NAMES)))
    batch = s.paths_features(np.stack([path, path[::-1]]), 0.5)
    np.testing.assert_allclose(batch[0], phi)
    # goal distance is symmetric under reversal of the path
    k = FEATURE_NAMES.index("goal_distance")
    assert batch[1, k] == pytest.approx(phi[k])


def test_path_features_refuse_bad_input():
    s = _scene()
    with pytest.raises(WorldError, match="path"):
        s.path_features(np.zeros((5, 2)), 0.1)
    with pytest.raises(WorldError, match="finite"):
        s.path_features(np.full((5, 3), np.nan), 0.1)
    with pytest.raises(WorldError, match="dt"):
        s.path_features(np.zeros((5, 3)), 0.0)
    with pytest.raises(WorldError, match="t0"):
        s.path_features(np.zeros((5, 3)), 0.1, t0=-1.0)


def test_feature_subset_and_order():
    s = _scene(feature_names=("time", "social"))
    rates = s.feature_rates([[5.5, 5.0, 0.0]])
    assert rates.shape == (1, 2)
    assert rates[0, 0] == 1.0
    full = _scene().feature_rates([[5.5, 5.0, 0.0]])
    assert rates[0, 1] == pytest.approx(full[0, FEATURE_NAMES.index("social")])


def test_static_at_time_is_same_scene():
    s = _scene()
    assert s.at_time(12.0) is s
    assert not s.moving


def test_moving_scene_people_walk_and_features_follow_them():
    walker = People([[2.0, 5.0]], [0.0], [1.0])
    s = Scene((10, 10), [1, 1, 0], [9, 9], people=walker, crowd=SocialForceModel())
    later = s.at_time(3.0)
    assert later.time == 3.0 and later is not s
    np.testing.assert_allclose(later.people.positions[0], [5.0, 5.0], atol=1e-6)
    np.testing.assert_allclose(later.people.desired_velocities, s.people.desired_velocities)
    with pytest.raises(WorldError, match="backwards"):
        later.at_time(1.0)
    # a robot waiting at (5, 5) meets the walker around t = 3 s
    path = np.tile([5.0, 5.0, 0.0], (61, 1))
    static = Scene((10, 10), [1, 1, 0], [9, 9], people=walker)
    phi_moving = s.path_features(path, 0.1)
    phi_static = static.path_features(path, 0.1)
    k, d = FEATURE_NAMES.index("social"), FEATURE_NAMES.index("density")
    assert phi_moving[k] > 1.5 * phi_static[k]
    # within 1.5 m of the robot from t = 1.5 s to 4.5 s (3 s), never in the snapshot
    assert phi_moving[d] == pytest.approx(3.0, abs=0.15)
    assert phi_static[d] == 0.0


def test_moving_scene_heading_at_a_grid_instant_despite_rounding():
    # two walkers meet head on and turn away from each other, so headings change from one
    # crowd-grid instant to the next; an offset a rounding error short of an instant must
    # give that instant's headings, not the previous one's
    people = People([[3.0, 5.0], [7.0, 5.05]], [0.0, np.pi], [1.0, 1.0])
    s = Scene((10, 10), [1, 1, 0], [9, 9], people=people, crowd=SocialForceModel())
    step = s.crowd.dt
    ks = np.arange(1, 80)
    _, exact, _ = s._people_at(ks * step)
    _, before, _ = s._people_at(ks * step * (1 - 1e-12))
    _, previous, _ = s._people_at((ks - 1) * step)
    turning = np.abs(exact - previous).max(axis=1) > 1e-3
    assert turning.sum() >= 5  # the test can tell the instants apart
    np.testing.assert_array_equal(before, exact)


def test_moving_scene_thread_safe_cache():
    from concurrent.futures import ThreadPoolExecutor

    people = People([[2.0, 5.0], [8.0, 5.2]], [0.0, np.pi], [1.0, 1.0])
    s = Scene((10, 10), [1, 1, 0], [9, 9], people=people, crowd=SocialForceModel())
    path = np.stack([np.linspace(1, 9, 40), np.full(40, 4.0), np.zeros(40)], 1)
    ref = Scene((10, 10), [1, 1, 0], [9, 9], people=people, crowd=SocialForceModel())
    expected = ref.path_features(path, 0.1)
    with ThreadPoolExecutor(4) as pool:
        results = list(pool.map(lambda _: s.path_features(path, 0.1), range(8)))
    for r in results:
        np.testing.assert_allclose(r, expected)


def test_plot_scene_draws_everything():
    import matplotlib.pyplot as plt

    flow = Flow(Rectangle(0.0, 0.0, 10.0, 2.0), [1.0, 0.0], 1.0, [2])
    s = _scene(flows=(flow,))
    ax = plot_scene(s, title="test")
    assert ax.get_title() == "test"
    assert len(ax.patches) >= 1 + 2 + 1 + 3 + 1  # area, obstacles, flow, spaces, goal
    assert len(ax.lines) == 1  # the relation link
    assert ax.get_xlim()[1] > 10.0
    plt.close(ax.figure)
    with pytest.raises(TypeError, match="Scene"):
        plot_scene("scene")


def test_personal_space_outline_is_the_one_sigma_contour():
    s = _scene()
    outline = personal_space_outline(np.array([5.0, 5.0]), 0.3, 0.8, scene=s)
    people = People([[5.0, 5.0]], [0.3], [0.8])
    probe = Scene((10, 10), [1, 1, 0], [9, 8], people=people, feature_names=("social",))
    rates = probe.feature_rates(np.column_stack([outline, np.zeros(len(outline))]))
    np.testing.assert_allclose(rates[:, 0], np.exp(-0.5), rtol=1e-9)
