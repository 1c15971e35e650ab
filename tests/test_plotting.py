"""Image tests of the grid-world plots: what each function draws, read from the Figure and
Axes objects (labels, tick labels, colour-bar limits, legend entries, marked cells), on the
Agg backend; no pixel comparison."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import networkx as nx  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import xarray as xr  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from pm_birl import planning  # noqa: E402
from pm_birl.data.demonstrations import Demonstrations  # noqa: E402
from pm_birl.errors import ParameterError  # noqa: E402
from pm_birl.fitting.result import FitResult  # noqa: E402
from pm_birl.plotting import (  # noqa: E402
    plot_action_rootogram,
    plot_policy,
    plot_reward,
    plot_reward_posterior,
    plot_weight_posterior,
)
from pm_birl.worlds import ControllerGraph, GridWorld  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.fixture
def world():
    return GridWorld(size=4, n_features=3, slip=0.1, seed=2, goals=[(3, 3)])


#: Demonstrated states of the synthetic result (cells (0, 0), (0, 1), (1, 1), (2, 1)).
DEMO_STATES = np.array([0, 1, 5, 9, 5, 1])
DEMO_ACTIONS = np.array([1, 2, 2, 1, 2, 2])


@pytest.fixture
def tree(world):
    """A fit's DataTree as pm.sample and pm.sample_posterior_predictive leave it."""
    rng = np.random.default_rng(1)
    chains, draws = 2, 30
    w = rng.normal(size=(chains, draws, 3)) + np.array([1.5, -1.0, 0.2])
    coords = {"chain": [0, 1], "draw": np.arange(draws)}
    post = xr.Dataset(
        {"w": (("chain", "draw", "feature"), w)},
        coords={**coords, "feature": list(world.feature_names)},
    )
    constant = xr.Dataset(
        {
            "demo_state": ("demo", DEMO_STATES),
            "action_mask": (("state", "action"), np.ones((16, 4), dtype=np.int8)),
        },
        coords={"demo": np.arange(6), "state": np.arange(16), "action": list(world.ACTIONS)},
    )
    observed = xr.Dataset({"actions": ("demo", DEMO_ACTIONS)}, coords={"demo": np.arange(6)})
    predicted = rng.choice(4, p=[0.1, 0.4, 0.4, 0.1], size=(chains, draws, 6))
    ppc = xr.Dataset(
        {"actions": (("chain", "draw", "demo"), predicted)},
        coords={**coords, "demo": np.arange(6)},
    )
    return xr.DataTree.from_dict(
        {
            "posterior": post,
            "constant_data": constant,
            "observed_data": observed,
            "posterior_predictive": ppc,
        }
    )


def _colorbars(fig):
    return [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]


def _tick_labels(axis) -> list[str]:
    return [t.get_text() for t in axis.get_ticklabels()]


def _legend_labels(legend) -> list[str]:
    return [t.get_text() for t in legend.get_texts()]


def _demonstrated_cells(ax) -> set[tuple[int, int]]:
    """The (row, col) of every outlined cell: the centres of the "demonstrated" boxes."""
    (boxes,) = [c for c in ax.collections if c.get_label() == "demonstrated"]
    cells = set()
    for path in boxes.get_paths():
        x, y = path.vertices[:4].mean(axis=0)
        cells.add((round(y), round(x)))
    return cells


def _grid_axes_are_labelled(ax, n):
    assert ax.get_xlabel() == "col" and ax.get_ylabel() == "row"
    assert _tick_labels(ax.xaxis) == [str(i) for i in range(n)]
    assert _tick_labels(ax.yaxis) == [str(i) for i in range(n)]


# -- plot_reward ---------------------------------------------------------------------------


def test_plot_reward_draws_the_reward_on_a_symmetric_scale_with_its_colour_bar(world):
    w = np.array([1.0, -0.5, 0.25])
    ax = plot_reward(world, w, title="reward")
    fig = ax.figure
    fig.canvas.draw()  # tick labels are only set at draw time
    assert isinstance(ax, Axes) and ax.get_title() == "reward"
    reward = world.reward_grid(w)
    np.testing.assert_array_equal(ax.images[0].get_array(), reward)
    m = np.abs(reward).max()
    assert ax.images[0].get_clim() == (-m, m)
    (cbar,) = _colorbars(fig)
    assert cbar.get_ylabel() == "reward" and cbar.get_ylim() == (-m, m)
    _grid_axes_are_labelled(ax, 4)
    assert [t.get_text() for t in ax.texts] == ["G"]
    assert [(round(t.get_position()[1]), round(t.get_position()[0])) for t in ax.texts] == [(3, 3)]
    assert _legend_labels(ax.get_legend()) == ["goal (G)"]  # no demonstrations: no entry
    assert not [c for c in ax.collections if c.get_label() == "demonstrated"]

    fig, given = plt.subplots()
    assert plot_reward(world, w, ax=given, cmap="magma", vlim=3.0) is given
    assert given.images[0].get_cmap().name == "magma"
    assert given.images[0].get_clim() == (-3.0, 3.0)  # a scale shared by several calls


def test_plot_reward_marks_the_demonstrated_cells(world):
    w = np.array([1.0, -0.5, 0.25])
    demos = Demonstrations(DEMO_STATES, DEMO_ACTIONS)
    for given in (demos, DEMO_STATES):
        ax = plot_reward(world, w, demonstrations=given)
        assert _demonstrated_cells(ax) == {(0, 0), (0, 1), (1, 1), (2, 1)}
        assert _legend_labels(ax.get_legend()) == ["goal (G)", "demonstrated state"]
    assert plot_reward(world, w, legend=False).get_legend() is None


def test_plot_reward_bad_input(world):
    w = np.array([1.0, -0.5, 0.25])
    for vlim in (0.0, -1.0, np.nan, "big"):
        with pytest.raises(ParameterError, match="`vlim` must be a finite number > 0"):
            plot_reward(world, w, vlim=vlim)
    with pytest.raises(ParameterError, match=r"`demonstrations`\[1\] = 16 is out of range"):
        plot_reward(world, w, demonstrations=np.array([0, 16]))
    with pytest.raises(ParameterError, match="`demonstrations` must be pm_birl.Demonstrations"):
        plot_reward(world, w, demonstrations=np.array([0.5, 1.0]))


# -- plot_policy ---------------------------------------------------------------------------


def test_plot_policy_arrows_follow_the_actions(world):
    w = np.array([1.0, -0.5, 0.25])
    pi = planning.optimal_policy(world, w)
    ax = plot_policy(world, pi)
    ax.figure.canvas.draw()
    (quiver,) = ax.collections
    assert quiver.get_label() == "policy"
    live = np.flatnonzero(~world.mdp.terminal)
    assert quiver.N == live.size == 15
    dirs = {0: (0, -1), 1: (1, 0), 2: (0, 1), 3: (-1, 0)}  # y grows downwards (row)
    np.testing.assert_array_equal(quiver.U, [dirs[int(a)][0] for a in pi[live]])
    np.testing.assert_array_equal(quiver.V, [dirs[int(a)][1] for a in pi[live]])
    np.testing.assert_array_equal(quiver.get_offsets()[:, 0], live % 4)  # x = col
    assert ax.get_ylim()[0] > ax.get_ylim()[1]  # row 0 at the top
    _grid_axes_are_labelled(ax, 4)
    assert [t.get_text() for t in ax.texts] == ["G"]

    # a stochastic policy is drawn as its argmax, over a reward plot
    mask = world.mdp.action_mask | world.mdp.terminal[:, None]  # goal rows: Q = 0
    probs = planning.boltzmann_policy(planning.optimal_q(world, w), 5.0, mask)
    ax2 = plot_policy(world, probs, ax=plot_reward(world, w), color="w")
    q2 = ax2.collections[-1]
    np.testing.assert_array_equal(q2.U, quiver.U)
    np.testing.assert_array_equal(q2.V, quiver.V)
    assert [t.get_text() for t in ax2.texts] == ["G"]  # not marked twice


def test_plot_policy_bad_input(world):
    with pytest.raises(ParameterError, match=r"shape \(S,\) = \(16,\)"):
        plot_policy(world, np.zeros(5, dtype=int))
    with pytest.raises(
        ParameterError, match=r"`policy`\[2\] = 4 is out of range: expected 0 <= action < 4"
    ):
        plot_policy(world, np.array([0, 0, 4] + [0] * 13))
    with pytest.raises(ParameterError, match=r"\(S, A\) = \(16, 4\)"):
        plot_policy(world, np.ones((16, 3)))
    with pytest.raises(ParameterError, match="int array"):
        plot_policy(world, np.zeros(16))


# -- plot_reward_posterior -----------------------------------------------------------------


def _reward_panels(fig):
    return [ax for ax in fig.axes if ax.images and ax.get_label() != "<colorbar>"]


def test_plot_reward_posterior_shares_one_scale_between_truth_and_mean(world):
    rng = np.random.default_rng(0)
    draws = rng.normal(size=(50, 3)) * 0.3 + np.array([1.6, -1.6, 0.0])  # mean ~ ±1.6
    w_true = np.array([1.0, -1.0, 0.0])  # truth ±1
    fig = plot_reward_posterior(world, draws, w_true=w_true)
    fig.canvas.draw()
    assert isinstance(fig, Figure)
    panels = _reward_panels(fig)
    assert [ax.get_title() for ax in panels] == [
        "true reward",
        "posterior mean reward",
        "posterior sd of reward",
    ]
    rewards = np.stack([world.reward_grid(d) for d in draws])
    truth, mean, sd = world.reward_grid(w_true), rewards.mean(axis=0), rewards.std(axis=0)
    np.testing.assert_array_equal(panels[0].images[0].get_array(), truth)
    np.testing.assert_allclose(panels[1].images[0].get_array(), mean)
    np.testing.assert_allclose(panels[2].images[0].get_array(), sd)

    m = max(np.abs(truth).max(), np.abs(mean).max())
    assert m > 1.4  # the mean's range sets the shared scale, not the truth's
    true_im, mean_im, sd_im = (ax.images[0] for ax in panels)
    assert true_im.norm is mean_im.norm
    assert true_im.get_clim() == mean_im.get_clim() == (-m, m)
    assert sd_im.get_clim() == (0.0, sd.max())
    bars = _colorbars(fig)
    assert [cb.get_ylabel() for cb in bars] == ["reward", "sd of reward"]  # one for both
    assert bars[0].get_ylim() == (-m, m)
    assert bars[1].get_ylim() == (0.0, sd.max())
    for ax in panels:
        _grid_axes_are_labelled(ax, 4)
        assert [t.get_text() for t in ax.texts] == ["G"]
    # plain draws carry no demonstrations: only the goal in the legend
    (legend,) = fig.legends
    assert _legend_labels(legend) == ["goal (G)"]


def test_plot_reward_posterior_of_a_result_marks_its_demonstrated_cells(world, tree):
    expected = {(0, 0), (0, 1), (1, 1), (2, 1)}  # the result's constant_data demo_state
    w = tree["posterior"]["w"].values.reshape(60, 3)
    rewards = world.reward_grid(w)
    fit = FitResult(idata=tree, diagnosis=None, method="nuts", seconds=1.0)
    for given in (tree, fit):
        fig = plot_reward_posterior(world, given, figsize=(6, 3))
        panels = _reward_panels(fig)
        assert len(panels) == 2
        np.testing.assert_allclose(panels[0].images[0].get_array(), rewards.mean(axis=0))
        np.testing.assert_allclose(panels[1].images[0].get_array(), rewards.std(axis=0))
        for ax in panels:
            assert _demonstrated_cells(ax) == expected
        (legend,) = fig.legends
        labels = _legend_labels(legend)
        assert labels == ["goal (G)", "demonstrated state"]
        assert len(set(labels)) == len(labels)
        assert tuple(fig.get_size_inches()) == (6.0, 3.0)
    # given demonstrations win; False marks none
    fig = plot_reward_posterior(world, tree, demonstrations=np.array([15, 14]))
    assert _demonstrated_cells(_reward_panels(fig)[0]) == {(3, 3), (3, 2)}
    fig = plot_reward_posterior(world, tree, demonstrations=False)
    assert not [c for c in _reward_panels(fig)[0].collections if c.get_label() == "demonstrated"]
    assert _legend_labels(fig.legends[0]) == ["goal (G)"]


def test_plot_reward_posterior_of_a_loaded_result(world, tree, tmp_path):
    path = tmp_path / "fit.nc"
    tree.to_netcdf(path, engine="h5netcdf")
    with xr.open_datatree(path, engine="h5netcdf") as loaded:
        fig = plot_reward_posterior(world, loaded.load())
    fresh = plot_reward_posterior(world, tree)
    for a, b in zip(_reward_panels(fig), _reward_panels(fresh), strict=True):
        np.testing.assert_allclose(a.images[0].get_array(), b.images[0].get_array())
        assert _demonstrated_cells(a) == _demonstrated_cells(b)


def test_plot_reward_posterior_bad_input(world, tree):
    with pytest.raises(ParameterError, match=r"no variable `var_name` = 'theta'.*\['w'\]"):
        plot_reward_posterior(world, tree, var_name="theta")
    with pytest.raises(ParameterError, match=r"K = 3"):
        plot_reward_posterior(world, np.ones((10, 2)))
    with pytest.raises(ParameterError, match="`result` must be a pm_birl.FitResult"):
        plot_reward_posterior(world, {"w": 1})
    with pytest.raises(ParameterError, match="`result` has no 'posterior' group"):
        plot_reward_posterior(world, xr.DataTree.from_dict({"observed_data": xr.Dataset()}))


# -- plot_weight_posterior -----------------------------------------------------------------


def test_plot_weight_posterior_names_the_features(world, tree):
    w_true = np.array([1.5, -1.0, 0.2])
    fit = FitResult(idata=tree, diagnosis=None, method="nuts", seconds=1.0)
    ax = plot_weight_posterior(fit, w_true=w_true, prob=0.8)
    ax.figure.canvas.draw()
    assert _tick_labels(ax.xaxis) == list(world.feature_names) == ["f0", "f1", "f2"]
    assert ax.get_xlabel() == "feature" and ax.get_ylabel() == "w"
    assert sorted(_legend_labels(ax.get_legend())) == ["posterior median, 80% interval", "truth"]
    (container,) = ax.containers
    draws = tree["posterior"]["w"].values.reshape(60, 3)
    line, _, (bars,) = container
    np.testing.assert_allclose(line.get_ydata(), np.median(draws, axis=0))
    segments = np.array([s[:, 1] for s in bars.get_segments()])
    np.testing.assert_allclose(segments, np.quantile(draws, [0.1, 0.9], axis=0).T)
    (truth,) = [ln for ln in ax.get_lines() if ln.get_label() == "truth"]
    np.testing.assert_array_equal(truth.get_ydata(), w_true)
    with pytest.raises(ParameterError, match=r"`w_true` must have shape \(K,\) = \(3,\)"):
        plot_weight_posterior(tree, w_true=[1.0, 2.0])
    with pytest.raises(ParameterError, match="`prob` must be a number with 0 < prob < 1"):
        plot_weight_posterior(tree, prob=1.0)


# -- plot_action_rootogram -----------------------------------------------------------------


def test_plot_action_rootogram_hangs_observed_counts_from_the_predictive(world, tree):
    predicted = tree["posterior_predictive"]["actions"].values.reshape(60, 6)
    counts = np.stack([np.bincount(r, minlength=4) for r in predicted])
    expected = np.sqrt(counts.mean(axis=0))
    observed = np.sqrt(np.bincount(DEMO_ACTIONS, minlength=4))
    for kwargs in ({"world": world}, {}):  # names from the world, or from the result's coords
        ax = plot_action_rootogram(tree, **kwargs)
        ax.figure.canvas.draw()
        assert _tick_labels(ax.xaxis) == ["up", "right", "down", "left"]
        assert ax.get_xlabel() == "action" and ax.get_ylabel() == "sqrt(count)"
        bars = ax.patches
        assert len(bars) == 4
        np.testing.assert_allclose([b.get_height() for b in bars], observed)
        np.testing.assert_allclose([b.get_y() + b.get_height() for b in bars], expected)
        (points,) = [c for c in ax.containers if "predictive" in str(c.get_label())]
        np.testing.assert_allclose(points[0].get_ydata(), expected)
        labels = sorted(_legend_labels(ax.get_legend()))
        assert labels == ["observed (hanging)", "posterior predictive (mean, 90% interval)"]


def test_plot_action_rootogram_without_a_posterior_predictive(tree):
    bare = xr.DataTree.from_dict({"posterior": tree["posterior"].to_dataset()})
    with pytest.raises(ParameterError, match=r"no observed_data\['actions'\].*sample_posterior"):
        plot_action_rootogram(bare)
    with pytest.raises(ParameterError, match=r"no posterior_predictive\['actions'\]"):
        plot_action_rootogram(
            xr.DataTree.from_dict({"observed_data": tree["observed_data"].to_dataset()})
        )
    with pytest.raises(ParameterError, match="`prob` must be a number"):
        plot_action_rootogram(tree, prob=0)


# -- worlds that are not grids -------------------------------------------------------------


def test_non_grid_worlds_raise_type_error():
    g = nx.DiGraph()
    g.add_node(0, features=[1.0])
    g.add_edge(0, 0)
    cg = ControllerGraph(g)
    for call in (
        lambda: plot_reward(cg, [1.0]),
        lambda: plot_policy(cg, np.zeros(1, dtype=int)),
        lambda: plot_reward_posterior(cg, np.ones((3, 1))),
    ):
        with pytest.raises(TypeError, match="must be a GridWorld.*got ControllerGraph"):
            call()


# -- a real fit, fresh and loaded ----------------------------------------------------------


@pytest.mark.slow
def test_every_result_plot_takes_a_real_fit_fresh_and_loaded(tmp_path):
    import pymc as pm

    import pm_birl

    world = GridWorld(size=4, n_features=3, slip=0.1, seed=2, goals=[(3, 3)])
    w_true = np.array([1.0, -1.0, 0.5])
    demos = pm_birl.demonstrate(world, w_true, n_trajectories=4, horizon=6, rng=0)
    model = pm_birl.boltzmann_model(world, demos, beta=5.0)
    fit = pm_birl.fit(model, method="advi", random_seed=0, n=300, n_draws=40)
    pm.sample_posterior_predictive(
        fit.idata, model=model, random_seed=1, progressbar=False, extend_inferencedata=True
    )
    loaded = pm_birl.load(fit.save(tmp_path / "fit.nc"))
    cells = {world.position(int(s)) for s in np.unique(demos.states)}
    names = list(world.ACTIONS)
    for result in (fit, loaded):
        fig = plot_reward_posterior(world, result, w_true=w_true)
        panels = _reward_panels(fig)
        assert panels[0].images[0].norm is panels[1].images[0].norm
        for ax in panels:
            assert _demonstrated_cells(ax) == cells
        ax = plot_action_rootogram(result)  # names from the model's action coord
        ax.figure.canvas.draw()
        assert _tick_labels(ax.xaxis) == names
        observed = np.sqrt(np.bincount(demos.actions, minlength=4))
        np.testing.assert_allclose([b.get_height() for b in ax.patches], observed)
        ax = plot_weight_posterior(result, w_true=w_true)
        ax.figure.canvas.draw()
        assert _tick_labels(ax.xaxis) == list(world.feature_names)
        plt.close("all")
