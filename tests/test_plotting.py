"""Plots of grid-world rewards, policies and reward posteriors (Agg backend)."""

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
from pm_birl.errors import ParameterError  # noqa: E402
from pm_birl.plotting import plot_policy, plot_reward, plot_reward_posterior  # noqa: E402
from pm_birl.worlds import ControllerGraph, GridWorld  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.fixture
def world():
    return GridWorld(size=4, n_features=3, slip=0.1, seed=2, goals=[(3, 3)])


def test_plot_reward_draws_the_reward_grid(world):
    w = np.array([1.0, -0.5, 0.25])
    ax = plot_reward(world, w, title="reward")
    assert isinstance(ax, Axes) and ax.get_title() == "reward"
    np.testing.assert_array_equal(ax.images[0].get_array(), world.reward_grid(w))
    assert any(t.get_text() == "G" for t in ax.texts)  # the goal is marked
    fig, given = plt.subplots()
    assert plot_reward(world, w, ax=given, cmap="magma") is given
    assert given.images[0].get_cmap().name == "magma"


def test_plot_policy_arrows_follow_the_actions(world):
    w = np.array([1.0, -0.5, 0.25])
    pi = planning.optimal_policy(world, w)
    ax = plot_policy(world, pi)
    (quiver,) = ax.collections
    live = np.flatnonzero(~world.mdp.terminal)
    assert quiver.N == live.size == 15
    dirs = {0: (0, -1), 1: (1, 0), 2: (0, 1), 3: (-1, 0)}  # y grows downwards (row)
    np.testing.assert_array_equal(quiver.U, [dirs[int(a)][0] for a in pi[live]])
    np.testing.assert_array_equal(quiver.V, [dirs[int(a)][1] for a in pi[live]])
    np.testing.assert_array_equal(quiver.get_offsets()[:, 0], live % 4)  # x = col
    assert ax.get_ylim()[0] > ax.get_ylim()[1]  # row 0 at the top

    # a stochastic policy is drawn as its argmax, over a reward plot
    mask = world.mdp.action_mask | world.mdp.terminal[:, None]  # goal rows: Q = 0
    probs = planning.boltzmann_policy(planning.optimal_q(world, w), 5.0, mask)
    ax2 = plot_policy(world, probs, ax=plot_reward(world, w), color="w")
    q2 = ax2.collections[-1]
    np.testing.assert_array_equal(q2.U, quiver.U)
    np.testing.assert_array_equal(q2.V, quiver.V)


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


def test_plot_reward_posterior_from_draws_uses_rewards_of_draws(world):
    rng = np.random.default_rng(0)
    draws = rng.normal(size=(50, 3))
    w_true = np.array([1.0, 0.0, -1.0])
    fig = plot_reward_posterior(world, draws, w_true=w_true)
    assert isinstance(fig, Figure)
    panels = [ax for ax in fig.axes if ax.images]
    assert [ax.get_title() for ax in panels] == [
        "true reward",
        "posterior mean reward",
        "posterior sd of reward",
    ]
    rewards = np.stack([world.reward_grid(d) for d in draws])
    np.testing.assert_array_equal(panels[0].images[0].get_array(), world.reward_grid(w_true))
    np.testing.assert_allclose(panels[1].images[0].get_array(), rewards.mean(axis=0))
    np.testing.assert_allclose(panels[2].images[0].get_array(), rewards.std(axis=0))


def test_plot_reward_posterior_from_a_datatree(world):
    rng = np.random.default_rng(1)
    w = rng.normal(size=(2, 30, 3))
    post = xr.Dataset(
        {"w": (("chain", "draw", "feature"), w)},
        coords={"chain": [0, 1], "draw": np.arange(30), "feature": list(world.feature_names)},
    )
    tree = xr.DataTree.from_dict({"posterior": post})
    fig = plot_reward_posterior(world, tree, figsize=(6, 3))
    panels = [ax for ax in fig.axes if ax.images]
    assert len(panels) == 2
    rewards = world.reward_grid(w.reshape(60, 3))
    np.testing.assert_allclose(panels[0].images[0].get_array(), rewards.mean(axis=0))
    np.testing.assert_allclose(panels[1].images[0].get_array(), rewards.std(axis=0))
    assert tuple(fig.get_size_inches()) == (6.0, 3.0)
    with pytest.raises(ParameterError, match=r"no variable `var_name` = 'theta'.*\['w'\]"):
        plot_reward_posterior(world, tree, var_name="theta")
    with pytest.raises(ParameterError, match=r"K = 3"):
        plot_reward_posterior(world, np.ones((10, 2)))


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
