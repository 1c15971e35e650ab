"""Image tests of the navigation figures: labels and legend entries (one per kind drawn, no
duplicates), read from the Axes on the Agg backend; no pixel comparison."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402

from pm_birl.planning import optimal_policy  # noqa: E402
from pm_birl.testing import DiskScene  # noqa: E402
from pm_birl.worlds.navigation.builder import build_navigation_graph  # noqa: E402
from pm_birl.worlds.navigation.plotting import (  # noqa: E402
    LEGEND_LABELS,
    add_legend,
    plot_graph,
    plot_scene,
)
from pm_birl.worlds.navigation.presets import lobby  # noqa: E402
from pm_birl.worlds.navigation.scene import Circle, Flow, People, Rectangle, Scene  # noqa: E402

L = LEGEND_LABELS


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.fixture(scope="module")
def lobby_graph():
    return build_navigation_graph(lobby(rng=0), rng=0, max_vertices=60)


def _scene():
    """Two of every kind: obstacles, relations, flows; four people."""
    people = People(
        [[5.0, 5.0], [5.0, 6.0], [2.0, 8.0], [3.0, 1.0]],
        [0.0, np.pi, 1.0, 0.0],
        [0.0, 0.0, 1.0, 1.0],
    )
    flows = (
        Flow(Rectangle(0.0, 0.0, 10.0, 2.0), [1.0, 0.0], 1.0, [3]),
        Flow(Rectangle(0.0, 7.0, 10.0, 9.0), [-1.0, 0.0], 1.0, [2]),
    )
    return Scene(
        (10.0, 10.0),
        [1.0, 1.0, 0.0],
        [9.0, 8.0],
        obstacles=(Circle([7.0, 3.0], 0.5), Rectangle(0.0, 9.5, 10.0, 10.0)),
        people=people,
        relations=[[0, 1], [2, 3]],
        flows=flows,
    )


def _labels(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_plot_scene_has_one_legend_entry_per_kind():
    ax = plot_scene(_scene(), title="scene")
    assert ax.get_title() == "scene"
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"
    assert _labels(ax) == [
        L["start"],
        L["goal"],
        L["relations"],
        L["obstacles"],
        L["people"],
        L["personal_space"],
        L["flows"],
    ]
    assert len(ax.lines) == 2  # both pair links drawn, one entry
    # a plain ax.legend() afterwards (as NavigationResult.plot calls it) lists each once too
    labels = [t.get_text() for t in ax.legend().get_texts()]
    assert sorted(labels) == sorted(set(labels)) and len(labels) == 7

    bare = Scene((10.0, 10.0), [1.0, 1.0, 0.0], [9.0, 8.0])
    ax = plot_scene(bare, personal_space=False)
    assert _labels(ax) == [L["start"], L["goal"]]  # nothing drawn, no entry
    assert plot_scene(bare, legend=False).get_legend() is None


def test_plot_graph_of_a_scene_has_each_entry_once(lobby_graph):
    nav = lobby_graph
    w = np.zeros(len(nav.feature_names))
    w[nav.feature_names.index("time")] = -1.0
    ax = nav.plot(policy=optimal_policy(nav, w))
    labels = _labels(ax)
    assert labels == [
        L["start"],
        L["goal"],
        L["edges"],
        L["vertices"],
        L["policy"],
        L["relations"],
        L["obstacles"],
        L["people"],
    ]  # the lobby has no flows; personal spaces are not drawn on a graph
    assert labels.count("start") == 1
    (edges,) = [c for c in ax.collections if isinstance(c, LineCollection)]
    assert len(edges.get_segments()) == nav.n_edges
    (vertices,) = [ln for ln in ax.lines if ln.get_label() == L["vertices"]]
    assert len(vertices.get_xdata()) == nav.n_states - 1  # all but the goal
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"
    # what a caller draws on top and labels itself joins the legend once
    for i in range(3):
        ax.plot([0, 1], [0, 1], label="expert" if i == 0 else None)
    assert _labels(ax) == labels  # the legend is made once, on plot_graph's call
    assert add_legend(ax) is not None
    assert _labels(ax) == [*labels, "expert"]


def test_plot_graph_without_a_scene_object():
    nav = build_navigation_graph(
        DiskScene(), rng=0, max_vertices=60, n_initial=20, connection_radius=2.2
    )
    fig, ax = plt.subplots()
    assert plot_graph(nav, ax, title="disk") is ax
    assert _labels(ax) == [L["start"], L["goal"], L["edges"], L["vertices"]]
    assert ax.get_title() == "disk"
    with pytest.raises(TypeError, match="must be a NavigationGraph, got str"):
        plot_graph("graph")


def test_add_legend_of_an_empty_axes_is_none():
    fig, ax = plt.subplots()
    assert add_legend(ax) is None and ax.get_legend() is None
