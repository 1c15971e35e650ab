"""Costmaps for motion planners: the learned cost over a scene and the ROS map files."""

from __future__ import annotations

import math

import numpy as np
import pymc as pm
import pytest
import xarray as xr

from pm_birl.errors import ParameterError
from pm_birl.experiments.costmap import (
    HEADING_FEATURES,
    LETHAL,
    costmap,
    plot_costmap,
    read_ros_map,
    write_ros_map,
)
from pm_birl.experiments.navigation import NavigationExperiment
from pm_birl.experiments.results import NavigationResult
from pm_birl.fitting.trajectory import TrajectoryFit
from pm_birl.worlds.navigation import build_navigation_graph
from pm_birl.worlds.navigation.crowd import SocialForceModel
from pm_birl.worlds.navigation.features import ALL_FEATURE_NAMES
from pm_birl.worlds.navigation.geometry import Circle, Flow, People, Rectangle
from pm_birl.worlds.navigation.presets import lobby, reference_weights
from pm_birl.worlds.navigation.scene import Scene

#: Weights on every feature (all costs), in the order of ALL_FEATURE_NAMES.
W_ALL = np.array([-2.0, -1.35, -0.3, -0.1, -1.5, -0.05, -0.2, -0.8])


def _scene(*, moving: bool = False) -> Scene:
    """4 x 3 m: a pillar, a related pair, a walker toward the goal, a flow lane."""
    people = People(
        np.array([[1.0, 2.2], [1.8, 2.2], [2.5, 1.0], [3.2, 0.6]]),
        np.array([0.0, math.pi, 0.0, math.pi / 2]),
        np.array([0.0, 0.0, 1.0, 0.8]),
    )
    return Scene(
        (4.0, 3.0),
        (0.4, 0.4, 0.0),
        (3.6, 2.6),
        obstacles=(Circle(np.array([2.0, 0.5]), 0.3),),
        people=people,
        relations=np.array([[0, 1]]),
        flows=(Flow(Rectangle(0.0, 1.3, 4.0, 1.9), np.array([1.0, 0.0]), 1.0, np.array([2])),),
        feature_names=ALL_FEATURE_NAMES,
        crowd=SocialForceModel() if moving else None,
    )


def _cost(scene: Scene, cells: np.ndarray, theta: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Cost rate of poses at ``cells`` (N, 2) with headings ``theta`` (N,), one at a time."""
    out = np.empty(cells.shape[0])
    for i, (c, th) in enumerate(zip(cells, theta, strict=True)):
        out[i] = -scene.feature_rates(np.array([[c[0], c[1], th]]))[0] @ w
    return out


def _cells(cm: xr.Dataset) -> np.ndarray:
    xx, yy = np.meshgrid(cm["x"].values, cm["y"].values)
    return np.column_stack([xx.ravel(), yy.ravel()])


def test_grid_coordinates_and_lethal_cells():
    scene = _scene()
    cm = costmap(scene, W_ALL, resolution=0.25)
    assert cm["mean"].dims == ("y", "x")
    assert cm.sizes == {"y": 12, "x": 16}
    np.testing.assert_allclose(cm["x"].values, 0.125 + 0.25 * np.arange(16))
    np.testing.assert_allclose(cm["y"].values, 0.125 + 0.25 * np.arange(12))
    assert cm.attrs["resolution"] == 0.25 and cm.attrs["origin"] == [0.0, 0.0]
    assert cm.attrs["time"] == 0.0 and cm.attrs["quantile"] == 0.95
    assert cm["x"].attrs["units"] == "m" and "per second" in cm.attrs["units"]
    # lethal: the cell centres within robot_radius (0.25) of the pillar's edge, i.e. within
    # 0.55 m of its centre; +inf in both layers, finite elsewhere
    d = np.hypot(*(_cells(cm) - [2.0, 0.5]).T).reshape(12, 16)
    np.testing.assert_array_equal(cm["lethal"].values, d < 0.55)
    assert np.all(cm["mean"].values[d < 0.55] == LETHAL)
    assert np.all(cm["upper"].values[d < 0.55] == LETHAL)
    assert np.isfinite(cm["mean"].values[d >= 0.55]).all()
    # inflation 0: only the pillar itself
    bare = costmap(scene, W_ALL, resolution=0.25, inflation=0.0)
    np.testing.assert_array_equal(bare["lethal"].values, d < 0.3)
    # a resolution that does not divide the area: the last column overhangs it, its
    # centres (4.05 m) are outside, so lethal
    odd = costmap(scene, W_ALL, resolution=0.3)
    assert odd.sizes == {"y": 10, "x": 14} and odd["x"].values[-1] == pytest.approx(4.05)
    assert odd["lethal"].values[:, -1].all() and not odd["lethal"].values[:, -2].all()


def test_goal_heading_is_the_cost_of_a_pose_toward_the_goal():
    scene = _scene()
    cm = costmap(scene, W_ALL, resolution=0.5, headings="goal")
    cells = _cells(cm)
    free = ~cm["lethal"].values.ravel()
    bearing = np.arctan2(2.6 - cells[:, 1], 3.6 - cells[:, 0])
    want = _cost(scene, cells[free], bearing[free], W_ALL)
    np.testing.assert_allclose(cm["mean"].values.ravel()[free], want, rtol=1e-12, atol=1e-12)
    assert cm.attrs["headings"] == "heading toward the goal"


def test_minimum_over_headings():
    scene = _scene()
    cm = costmap(scene, W_ALL, resolution=0.5, headings=8)
    cells = _cells(cm)
    free = ~cm["lethal"].values.ravel()
    # the candidate set, built independently: 8 even headings, the goal bearing, the flow's
    # direction (0) and the walking people's headings (0 and pi/2)
    fixed = [-math.pi + k * math.pi / 4 for k in range(8)] + [0.0, 0.0, math.pi / 2]
    want = []
    for c in cells[free]:
        th = [math.atan2(2.6 - c[1], 3.6 - c[0]), *fixed]
        want.append(_cost(scene, np.repeat(c[None], len(th), 0), np.array(th), W_ALL).min())
    np.testing.assert_allclose(cm["mean"].values.ravel()[free], want, rtol=1e-12, atol=1e-12)
    # never dearer than heading at the goal; a dense heading grid agrees to its spacing
    goal = costmap(scene, W_ALL, resolution=0.5, headings="goal")["mean"].values
    assert np.all(cm["mean"].values[np.isfinite(goal)] <= goal[np.isfinite(goal)] + 1e-12)
    dense = costmap(scene, W_ALL, resolution=0.5, headings=720)["mean"].values
    ok = np.isfinite(dense)
    assert np.all(dense[ok] <= cm["mean"].values[ok] + 1e-12)
    np.testing.assert_allclose(dense[ok], cm["mean"].values[ok], atol=0.35)


def test_heading_free_weights_and_feature_subsets():
    scene = _scene()
    names = ("social", "relation")
    w = np.array([-1.0, -2.0])
    cm = costmap(scene, w, resolution=0.5, feature_names=names)
    cells = _cells(cm)
    free = ~cm["lethal"].values.ravel()
    rates = scene.feature_rates(np.column_stack([cells, np.zeros(len(cells))]))
    idx = [scene.feature_names.index(n) for n in names]
    want = -(rates[:, idx] @ w)
    np.testing.assert_allclose(cm["mean"].values.ravel()[free], want[free], rtol=1e-12)
    assert cm.attrs["headings"].startswith("no heading feature")
    assert cm.attrs["feature_names"] == list(names)
    assert set(HEADING_FEATURES) < set(ALL_FEATURE_NAMES)


def test_draws_give_the_mean_and_the_quantile_of_per_draw_costs():
    scene = _scene()
    rng = np.random.default_rng(3)
    draws = W_ALL + 0.3 * rng.standard_normal((7, W_ALL.size))
    cm = costmap(scene, draws, resolution=0.5, quantile=0.8, headings=4)
    per = np.stack([costmap(scene, d, resolution=0.5, headings=4)["mean"].values for d in draws])
    free = ~cm["lethal"].values
    np.testing.assert_allclose(cm["mean"].values[free], per.mean(0)[free], rtol=1e-12)
    np.testing.assert_allclose(
        cm["upper"].values[free], np.quantile(per[:, free], 0.8, axis=0), rtol=1e-12
    )
    assert cm.attrs["n_draws"] == 7 and cm.attrs["point_estimate"] == 0
    assert np.any(cm["upper"].values[free] > cm["mean"].values[free])
    np.testing.assert_allclose(cm.attrs["weights"], draws.mean(0))
    # one point: the two layers are the same, and the attrs say so
    one = costmap(scene, W_ALL, resolution=0.5)
    np.testing.assert_array_equal(one["upper"].values, one["mean"].values)
    assert one.attrs["point_estimate"] == 1 and "equals" in one.attrs["note"]


def test_moving_scene_is_scored_at_the_given_time():
    scene = _scene(moving=True)
    w = W_ALL
    later = costmap(scene, w, resolution=0.5, time=2.0)
    snap = scene.at_time(2.0)
    assert not np.allclose(snap.people.positions, scene.people.positions)
    frozen = costmap(
        Scene(
            snap.area, snap.start, snap.goal, obstacles=snap.obstacles, people=snap.people,
            relations=snap.relations, flows=snap.flows, feature_names=snap.feature_names,
        ),
        w,
        resolution=0.5,
    )  # fmt: skip
    np.testing.assert_allclose(later["mean"].values, frozen["mean"].values, rtol=1e-12)
    now = costmap(scene, w, resolution=0.5)
    assert not np.allclose(now["mean"].values, later["mean"].values)
    assert later.attrs["time"] == 2.0 and now.attrs["time"] == 0.0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"resolution": -0.1}, "`resolution` must be a finite number > 0"),
        ({"resolution": 0.0}, "`resolution`"),
        ({"resolution": 1e-4}, "cells over the area"),
        ({"quantile": 0.0}, r"`quantile` must be a number in \(0, 1\)"),
        ({"quantile": 1.0}, "`quantile`"),
        ({"quantile": 1.5}, "`quantile`"),
        ({"headings": 0}, "`headings` must be an int >= 1"),
        ({"headings": "best"}, "`headings`"),
        ({"feature_names": ("social", "walls")}, "unknown feature 'walls'"),
        ({"inflation": -1.0}, "`inflation` must be a finite number >= 0"),
        ({"weights": np.zeros(3)}, r"`weights` must have shape \(8,\) \(one point\) or \(D, 8\)"),
        ({"weights": np.zeros((2, 9))}, r"got shape \(2, 9\)"),
        ({"weights": np.zeros((0, 8))}, r"got shape \(0, 8\)"),
        ({"weights": np.zeros((2, 2, 8))}, "`weights` must have shape"),
        ({"weights": np.full(8, np.nan)}, "`weights`"),
        ({"scene": "lobby"}, "`scene` must be a pm_birl.worlds.navigation.Scene"),
    ],
)
def test_bad_costmap_input_is_named(kwargs, match):
    args = {"scene": _scene(), "weights": W_ALL, "resolution": 0.5, **kwargs}
    with pytest.raises(ParameterError, match=match):
        costmap(args.pop("scene"), args.pop("weights"), **args)


def test_time_before_the_clock_and_subset_not_in_scene():
    moving = _scene(moving=True).at_time(1.0)
    with pytest.raises(ParameterError, match=r"`time` = 0.5 is before the scene's clock"):
        costmap(moving, W_ALL, resolution=0.5, time=0.5)
    lob = lobby(rng=0)
    with pytest.raises(ParameterError, match=r"\['slipstream'\], which the scene does not"):
        costmap(lob, [-1.0], resolution=0.5, feature_names=("slipstream",))


def _blob_map() -> xr.Dataset:
    """A costmap with one person in the top-left corner: the dear cells are there."""
    people = People(np.array([[0.6, 2.4]]), np.array([0.0]), np.array([0.0]))
    scene = Scene(
        (4.0, 3.0), (3.5, 0.5, 0.0), (3.5, 1.5), obstacles=(Rectangle(3.0, 2.5, 4.0, 3.0),),
        people=people, feature_names=("social", "goal_distance"),
    )  # fmt: skip
    return costmap(scene, [-3.0, -0.1], resolution=0.2)


@pytest.mark.parametrize("mode, levels", [("raw", 0.5), ("scale", 1.0)])
def test_ros_map_round_trip(tmp_path, mode, levels):
    cm = _blob_map()
    yaml_path, pgm_path = write_ros_map(cm, tmp_path / "cost.yaml", mode=mode)
    assert yaml_path == tmp_path / "cost.yaml" and pgm_path == tmp_path / "cost.pgm"
    text = yaml_path.read_text()
    assert "image: cost.pgm\n" in text and f"mode: {mode}\n" in text
    assert "origin: [0.0, 0.0, 0.0]\n" in text and "negate: 0\n" in text
    back = read_ros_map(yaml_path)
    assert back.dims == ("y", "x") and back.shape == cm["mean"].shape
    assert back.attrs["resolution"] == 0.2 and back.attrs["origin"] == [0.0, 0.0]
    np.testing.assert_allclose(back["x"].values, cm["x"].values, atol=1e-12)
    np.testing.assert_allclose(back["y"].values, cm["y"].values, atol=1e-12)
    want = cm["mean"].values
    lethal = cm["lethal"].values
    assert lethal.any() and np.all(back.values[lethal] == LETHAL)
    assert np.isfinite(back.values[~lethal]).all()
    lo, hi = want[~lethal].min(), want[~lethal].max()
    step = (hi - lo) / 99
    assert np.max(np.abs(back.values[~lethal] - want[~lethal])) <= levels * step + 1e-9
    # orientation: the dearest free cell is in the top-left corner, in the map and back
    j, i = np.unravel_index(np.argmax(np.where(lethal, -np.inf, back.values)), back.shape)
    assert back["x"].values[i] < 1.2 and back["y"].values[j] > 1.8
    # and in the PGM itself, row 0 is the top (largest y): the lethal wall is top-right
    data = pgm_path.read_bytes()
    assert data.startswith(b"P5\n")
    image = np.frombuffer(data[-cm.sizes["x"] * cm.sizes["y"] :], np.uint8)
    image = image.reshape(cm.sizes["y"], cm.sizes["x"])
    wall = 100 if mode == "raw" else 0
    assert image[0, -1] == wall and image[-1, -1] != wall
    assert back.attrs["quantile"] == 0.95 and back.name == "mean"


def test_ros_map_upper_layer_range_and_occupancy(tmp_path):
    cm = _blob_map()
    write_ros_map(cm, tmp_path / "up.yml", variable="upper", cost_range=(0.0, 1.0))
    back = read_ros_map(tmp_path / "up.yml")
    assert back.name == "upper" and back.attrs["cost_max"] == 1.0
    free = ~cm["lethal"].values
    clipped = np.clip(cm["upper"].values[free], 0.0, 1.0)
    np.testing.assert_allclose(back.values[free], clipped, atol=0.5 / 99 + 1e-12)
    # a map without pm_birl's keys (as map_saver writes it, trinary) reads as occupancy
    (tmp_path / "plain.pgm").write_bytes(
        b"P5\n# CREATOR: map_saver\n3 2\n255\n" + bytes([0, 254, 205, 255, 0, 100])
    )
    (tmp_path / "plain.yaml").write_text(
        "image: plain.pgm\nresolution: 0.050000\norigin: [-1.0, 2.5, 0.0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196  # ROS default\n"
    )
    occ = read_ros_map(tmp_path / "plain.yaml")
    assert occ.name == "occupancy" and occ.attrs["mode"] == "trinary"
    # the bottom row of the image is y row 0; 205 is unknown, 100 (p = 0.61) too
    unknown = [[False, False, True], [False, False, True]]
    np.testing.assert_array_equal(np.isnan(occ.values), unknown)
    np.testing.assert_array_equal(occ.values[1, :2], [100.0, 0.0])
    np.testing.assert_array_equal(occ.values[0, :2], [0.0, 100.0])
    np.testing.assert_allclose(occ["x"].values, [-0.975, -0.925, -0.875])
    np.testing.assert_allclose(occ["y"].values, [2.525, 2.575])


def test_bad_ros_map_input_is_named(tmp_path):
    cm = _blob_map()
    with pytest.raises(ParameterError, match=r"`variable` = 'median' is not a layer"):
        write_ros_map(cm, tmp_path / "a.yaml", variable="median")
    with pytest.raises(ParameterError, match="`mode` must be 'raw' or 'scale'"):
        write_ros_map(cm, tmp_path / "a.yaml", mode="trinary")
    with pytest.raises(ParameterError, match=r"must name the YAML file"):
        write_ros_map(cm, tmp_path / "a.pgm")
    with pytest.raises(ParameterError, match="does not exist"):
        write_ros_map(cm, tmp_path / "no" / "a.yaml")
    with pytest.raises(ParameterError, match="`cost_range` must be"):
        write_ros_map(cm, tmp_path / "a.yaml", cost_range=(1.0, 0.0))
    with pytest.raises(ParameterError, match="free_thresh"):
        write_ros_map(cm, tmp_path / "a.yaml", free_thresh=0.9)
    with pytest.raises(ParameterError, match="-inf"):
        write_ros_map(cm["mean"] * -1, tmp_path / "a.yaml")
    holey = cm["mean"].where(cm["x"] > 1.0)
    with pytest.raises(ParameterError, match="NaN cells"):
        write_ros_map(holey, tmp_path / "a.yaml", mode="scale")
    write_ros_map(holey, tmp_path / "h.yaml")  # raw: NaN is unknown and reads back NaN
    np.testing.assert_array_equal(np.isnan(read_ros_map(tmp_path / "h.yaml").values),
                                  np.isnan(holey.values))  # fmt: skip
    with pytest.raises(ParameterError, match=r"dims \('y', 'x'\)"):
        write_ros_map(cm["mean"].T, tmp_path / "a.yaml")
    with pytest.raises(ParameterError, match="`costmap` must be the xarray.Dataset"):
        write_ros_map(np.zeros((2, 2)), tmp_path / "a.yaml")
    with pytest.raises(ParameterError, match="is not a file"):
        read_ros_map(tmp_path / "missing.yaml")
    (tmp_path / "b.yaml").write_text("image: b.pgm\nresolution: 0.1\norigin: [0, 0, 0.5]\n")
    with pytest.raises(ParameterError, match="origin yaw"):
        read_ros_map(tmp_path / "b.yaml")
    (tmp_path / "c.yaml").write_text("image: c.pgm\nresolution: -0.1\norigin: [0, 0, 0]\n")
    with pytest.raises(ParameterError, match="resolution"):
        read_ros_map(tmp_path / "c.yaml")


def _result(fit_idata: xr.DataTree, w_learned: np.ndarray) -> NavigationResult:
    exp = NavigationExperiment(behaviour="polite", max_vertices=60)
    scene = lobby(rng=0)
    graph = build_navigation_graph(scene, rng=0, max_vertices=60)
    fit = TrajectoryFit(idata=fit_idata, model=pm.Model(), generated=None, method="nuts",
                        seconds=0.0)  # fmt: skip
    return NavigationResult(
        experiment=exp, graph=graph, demonstrations=None, fit=fit, w_true=w_learned,
        w_learned=w_learned, cosine=1.0, metrics=None, distances={}, learned_path=None,
        demonstrated_paths=[], reached_fraction=1.0, build_seconds=0.0, fit_seconds=0.0,
        seconds=0.0,
    )  # fmt: skip


def _posterior(draws: np.ndarray, **attrs) -> xr.DataTree:
    w = xr.DataArray(draws, dims=("chain", "draw", "feature"))
    return xr.DataTree.from_dict({"posterior": xr.Dataset({"w": w}, attrs=attrs)})


def test_navigation_result_costmap_uses_the_posterior_draws():
    k = len(NavigationExperiment(behaviour="polite").feature_names)
    rng = np.random.default_rng(1)
    w0 = reference_weights("polite", feature_names=NavigationExperiment().feature_names)
    draws = w0 + 0.2 * rng.standard_normal((2, 5, k))
    r = _result(_posterior(draws), draws.mean((0, 1)))
    np.testing.assert_array_equal(r.weight_draws(), draws.reshape(10, k))
    cm = r.costmap(resolution=0.5, quantile=0.9)
    want = costmap(r.graph.scene, draws.reshape(10, k), resolution=0.5, quantile=0.9)
    xr.testing.assert_identical(cm, want)
    assert cm.attrs["n_draws"] == 10
    # a MAP fit (point_estimate): the learned point, upper == mean
    m = _result(_posterior(draws[:1, :1], point_estimate=True), w0)
    np.testing.assert_array_equal(m.weight_draws(), w0[None])
    one = m.costmap(resolution=0.5)
    np.testing.assert_array_equal(one["upper"].values, one["mean"].values)
    with pytest.raises(ParameterError, match="`quantile`"):
        r.costmap(resolution=0.5, quantile=2.0)


def test_plot_costmap(tmp_path):
    from pm_birl.experiments.results import write_png

    scene = _scene(moving=True)
    cm = costmap(scene, W_ALL, resolution=0.25, time=1.0)

    def draw():
        return plot_costmap(cm, scene=scene, variable="upper").figure

    out = write_png(tmp_path / "cm.png", draw, dpi=60)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ParameterError, match="`variable`"):
        plot_costmap(cm, variable="nope")


def test_polite_map_charges_cutting_between_a_pair_and_rude_barely():
    scene = lobby(rng=0)
    a, b = scene.relations[0]
    mid = scene.people.positions[[a, b]].mean(0)
    maps = {
        name: costmap(
            scene, reference_weights(name, feature_names=scene.feature_names), resolution=0.1
        )["mean"]
        for name in ("polite", "rude")
    }
    at = {k: float(m.sel(x=mid[0], y=mid[1], method="nearest")) for k, m in maps.items()}
    # polite: relation 2 + social 1.35 at most, about 2 between the pair; rude has no
    # relation or social cost, and its goal deviation is 0 at the best heading
    assert at["polite"] > 1.0
    assert at["rude"] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.slow
def test_costmap_of_a_real_navigation_run(tmp_path):
    from pm_birl.experiments.navigation import run_navigation_experiment

    exp = NavigationExperiment(
        behaviour="polite", seed=0, max_vertices=60, n_initial=5, iterations=2,
        n_demonstrations=3,
    )  # fmt: skip
    r = run_navigation_experiment(exp)  # MAP: one point
    cm = r.costmap(resolution=0.2, quantile=0.9)
    want = costmap(r.graph.scene, r.w_learned, resolution=0.2, quantile=0.9)
    xr.testing.assert_identical(cm, want)
    assert cm.attrs["point_estimate"] == 1
    write_ros_map(cm, tmp_path / "polite.yaml")
    back = read_ros_map(tmp_path / "polite.yaml")
    free = ~cm["lethal"].values
    span = np.ptp(cm["mean"].values[free])
    np.testing.assert_allclose(back.values[free], cm["mean"].values[free], atol=span / 198 + 1e-12)
