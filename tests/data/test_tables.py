"""Demonstrations from a DataFrame or CSV: labels, steps, ordering and the named errors."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pandas as pd
import pytest

import pm_birl
from pm_birl import ControllerGraph, DemonstrationError, Demonstrations, GridWorld


@pytest.fixture(scope="module")
def grid():
    return GridWorld(size=3, n_features=2, seed=0)


@pytest.fixture(scope="module")
def named_graph():
    g = nx.DiGraph()
    g.add_edge("home", "dock", action=0, features=[1.0, 0.0])
    g.add_edge("home", "home", action=1, features=[0.0, 1.0])
    g.add_edge("dock", "home", action=0, features=[0.0, 0.0])
    g.add_edge("dock", "dock", action=1, features=[0.0, 1.0])
    return ControllerGraph(g, discount=0.9, action_names=["go", "stay"])


def _grid_df():
    # rows out of order: trajectory "b" first, steps reversed
    return pd.DataFrame(
        {
            "episode": ["b", "a", "a", "b"],
            "t": [1, 1, 0, 0],
            "row": [2, 0, 0, 1],
            "col": [2, 1, 0, 2],
            "move": ["up", "down", "right", "down"],
        }
    )


def test_grid_labels_are_mapped_and_rows_sorted_by_trajectory_and_step(grid):
    d = Demonstrations.from_dataframe(
        _grid_df(), grid, state=("row", "col"), action="move", trajectory="episode", step="t"
    )
    # "a" < "b": a's steps 0, 1 then b's steps 0, 1
    assert d.trajectory.tolist() == [0, 0, 1, 1]
    assert d.states.tolist() == [grid.state(0, 0), grid.state(0, 1), grid.state(1, 2), 8]
    assert d.actions.tolist() == [1, 2, 2, 0]  # right, down, down, up
    assert d._checked is grid.mdp  # validated once, against the world


def test_indices_and_labels_give_the_same_pairs(grid):
    df = _grid_df()
    by_label = Demonstrations.from_dataframe(
        df, grid, state=("row", "col"), action="move", trajectory="episode", step="t"
    )
    df_idx = df.assign(
        s=[grid.state(r, c) for r, c in zip(df.row, df.col, strict=True)],
        a=[GridWorld.ACTIONS.index(m) for m in df.move],
    )
    by_index = Demonstrations.from_dataframe(
        df_idx, grid, state="s", action="a", trajectory="episode", step="t"
    )
    for name in ("states", "actions", "trajectory"):
        assert np.array_equal(getattr(by_label, name), getattr(by_index, name)), name
    # a column of (row, col) tuples reads like two columns
    tuples = df.assign(cell=list(zip(df.row, df.col, strict=True)))
    d = Demonstrations.from_dataframe(
        tuples, grid, state="cell", action="move", trajectory="episode", step="t"
    )
    assert np.array_equal(d.states, by_label.states)


def test_graph_vertex_and_action_names(named_graph):
    df = pd.DataFrame({"where": ["home", "dock", "home"], "do": ["go", "stay", "stay"]})
    d = Demonstrations.from_dataframe(df, named_graph, state="where", action="do")
    assert d.states.tolist() == [0, 1, 0]
    assert d.actions.tolist() == [0, 1, 1]
    assert d.trajectory.tolist() == [0, 1, 2]  # no trajectory column: each row on its own


def test_integer_vertex_labels_win_over_indices_in_auto_mode():
    g = nx.DiGraph()
    g.add_edge(20, 10, features=[1.0])  # vertices in order 20, 10: state 0 is vertex 20
    g.add_edge(10, 20, features=[0.0])
    world = ControllerGraph(g, discount=0.9)
    df = pd.DataFrame({"state": [10, 20], "action": [0, 0]})
    assert Demonstrations.from_dataframe(df, world).states.tolist() == [1, 0]
    df01 = pd.DataFrame({"state": [1, 0], "action": [0, 0]})
    assert Demonstrations.from_dataframe(df01, world).states.tolist() == [1, 0]
    assert Demonstrations.from_dataframe(df01, world, labels="index").states.tolist() == [1, 0]
    with pytest.raises(DemonstrationError, match=r"1 at row 0 is not a state label.*20, 10$"):
        Demonstrations.from_dataframe(df01, world, labels="label")


def test_step_without_trajectory_is_one_trajectory_and_rows_keep_order_without_step(grid):
    df = pd.DataFrame({"state": [1, 0, 2], "action": [0, 1, 1], "t": [2, 1, 3]})
    d = Demonstrations.from_dataframe(df, grid, step="t")
    assert d.trajectory.tolist() == [0, 0, 0] and d.states.tolist() == [0, 1, 2]
    df = pd.DataFrame({"state": [5, 4, 3], "action": [0, 1, 1], "ep": [7, 3, 7]})
    d = Demonstrations.from_dataframe(df, grid, trajectory="ep")
    assert d.trajectory.tolist() == [3, 7, 7]  # integer ids >= 0 are kept
    assert d.states.tolist() == [4, 5, 3]  # within a trajectory, rows keep their order
    assert [t.tolist() for t in d.split()] == [[[4, 1]], [[5, 0], [3, 1]]]


def test_to_dataframe_round_trips(grid):
    d = pm_birl.rollouts(grid, [1.0, -1.0], n_trajectories=3, horizon=4, rng=0)
    for world in (None, grid):
        df = d.to_dataframe(world)
        assert list(df.columns) == ["trajectory", "step", "state", "action"]
        back = Demonstrations.from_dataframe(df, grid, trajectory="trajectory", step="step")
        for name in ("states", "actions", "trajectory"):
            assert np.array_equal(getattr(back, name), getattr(d, name)), name
    labelled = d.to_dataframe(grid)
    assert set(labelled["action"]) <= set(GridWorld.ACTIONS)
    assert isinstance(labelled["state"].iloc[0], tuple)


def test_from_csv(grid, tmp_path):
    path = tmp_path / "demos.csv"
    _grid_df().to_csv(path, index=False)
    d = Demonstrations.from_csv(
        path, grid, state=("row", "col"), action="move", trajectory="episode", step="t"
    )
    assert d.states.tolist() == [0, 1, 5, 8]
    semi = tmp_path / "semi.csv"
    _grid_df().to_csv(semi, index=False, sep=";")
    d2 = Demonstrations.from_csv(
        semi, grid, state=("row", "col"), action="move", trajectory="episode", step="t",
        read_csv={"sep": ";"},
    )  # fmt: skip
    assert np.array_equal(d2.states, d.states)
    with pytest.raises(DemonstrationError, match="cannot be read as CSV"):
        Demonstrations.from_csv(tmp_path / "missing.csv", grid)


_DF = pd.DataFrame({"s": [0, 1, 2], "a": ["up", "down", "left"], "ep": [0, 0, 0], "t": [0, 1, 2]})


@pytest.mark.parametrize(
    ("df", "kwargs", "match"),
    [
        ([1, 2], {}, "must be a pandas DataFrame"),
        (_DF.iloc[:0], {"state": "s", "action": "a"}, "no rows"),
        (_DF, {"state": "pos", "action": "a"}, r"no column 'pos'; its columns are 's', 'a', 'ep'"),
        (_DF, {"state": "s", "action": "a", "step": "time"}, "no column 'time'"),
        (
            _DF.assign(a=["up", "dwon", "left"]),
            {"state": "s", "action": "a"},
            r"column 'a' \(`action`\): 'dwon' at row 1 is not an action label of the world; "
            r"its action labels are 'up', 'right', 'down', 'left', or action indices",
        ),
        (
            _DF.assign(s=["x", 1, 2]),
            {"state": "s", "action": "a"},
            r"'x' at row 0 is not a state label.*\(0, 0\), \(0, 1\), .*\(9 in all\)",
        ),
        (_DF.assign(s=[0, 9, 2]), {"state": "s", "action": "a"}, "state index 9 at row 1 is out"),
        (_DF.assign(s=[0.0, 1.5, 2.0]), {"state": "s", "action": "a"}, "1.5 at row 1 is not a"),
        (_DF.assign(s=[0, None, 2]), {"state": "s", "action": "a"}, "missing a value at row 1"),
        (
            _DF.assign(t=[0, 0.5, 1]),
            {"state": "s", "action": "a", "trajectory": "ep", "step": "t"},
            r"column 't' \(`step`\): 0.5 at row 1 is not an integer step",
        ),
        (
            _DF.assign(t=[0, 1, 1]),
            {"state": "s", "action": "a", "trajectory": "ep", "step": "t"},
            r"trajectory 0 has step 1 twice \(rows 1 and 2\)",
        ),
        (
            _DF.assign(t=[0, 1, 3]),
            {"state": "s", "action": "a", "trajectory": "ep", "step": "t"},
            r"trajectory 0 jumps from step 1 to step 3 \(rows 1 and 2\)",
        ),
        (_DF, {"state": "s", "action": "a", "labels": "names"}, "`labels` must be one of"),
        (_DF, {"state": "s", "action": "a", "trajectory": ["ep"]}, "must name one column"),
    ],
)
def test_bad_tables_are_named(grid, df, kwargs, match):
    with pytest.raises(DemonstrationError, match=match):
        Demonstrations.from_dataframe(df, grid, **kwargs)


def test_a_pair_that_does_not_fit_the_world_is_named_by_trajectory_and_step():
    world = GridWorld(size=3, n_features=2, seed=0, goals=[(2, 2)])
    df = pd.DataFrame({"ep": ["x", "x"], "t": [1, 2], "row": [2, 2], "col": [1, 2], "a": [1, 0]})
    with pytest.raises(DemonstrationError, match="trajectory 0, step 2: state 8 is terminal"):
        Demonstrations.from_dataframe(
            df, world, state=("row", "col"), action="a", trajectory="ep", step="t"
        )


def test_a_world_without_labels_takes_indices_only(grid):
    df = pd.DataFrame({"state": [0, 1], "action": ["up", 0]})
    with pytest.raises(DemonstrationError, match="'up' at row 0 is not an action index"):
        Demonstrations.from_dataframe(df, grid.mdp)
    with pytest.raises(DemonstrationError, match="the world has no state labels"):
        Demonstrations.from_dataframe(df.assign(action=[0, 1]), grid.mdp, labels="label")
    d = Demonstrations.from_dataframe(df.assign(action=[0, 1]), grid.mdp)
    assert d.actions.tolist() == [0, 1]


def test_swap_data_takes_a_dataframe_of_another_length_and_a_failed_call_changes_nothing(grid):
    """The model's data and coords follow the new demonstrations; nothing moves on error."""
    w = [1.0, -1.0]
    model = pm_birl.boltzmann_model(grid, pm_birl.demonstrate(grid, w, coverage=0.5, rng=0))
    new = pm_birl.rollouts(grid, w, n_trajectories=3, horizon=5, rng=1)
    df = new.to_dataframe(grid)
    demos = Demonstrations.from_dataframe(df, grid, trajectory="trajectory", step="step")
    assert len(demos) != len(model.coords["demo"])
    pm_birl.swap_data(model, demonstrations=demos)
    assert len(model.coords["demo"]) == len(demos)
    assert np.array_equal(model["demo_trajectory"].get_value(), demos.trajectory)
    fresh = pm_birl.boltzmann_model(grid, demos)
    point = model.initial_point()
    logp = model.compile_logp()(point)
    assert logp == pytest.approx(fresh.compile_logp()(point))
    bad = Demonstrations([0, 1, 2, 3], [0, 0, 0, 7])
    with pytest.raises(DemonstrationError, match=r"`actions`\[3\] = 7 is out of range"):
        pm_birl.swap_data(model, demonstrations=bad)
    assert len(model.coords["demo"]) == len(demos)
    assert model["demo_state"].get_value().shape == (len(demos),)
    assert model.compile_logp()(point) == pytest.approx(logp)
