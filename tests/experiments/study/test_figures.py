"""The study's figures and tables, on synthetic results Datasets (Agg backend)."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
import xarray as xr  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from pm_birl.errors import ParameterError  # noqa: E402
from pm_birl.experiments.study.figures import (  # noqa: E402
    plot_distance,
    plot_nevd_coverage,
    plot_reward_heatmaps,
    summary_table,
    time_table,
)

FLOATS = (
    "centred_cosine",
    "nevd",
    "policy_accuracy",
    "r_hat_max",
    "ess_bulk_min",
    "ess_tail_min",
    "divergences",
    "compile_seconds",
    "fit_seconds",
    "seconds",
    "n_iterations",
    "n_demonstrations",
    "coverage_achieved",
)
NOT_MCMC = {"map", "advi", "avril", "trajectory"}
#: Iterations of each method's tasks (they differ, as MCMC draws and optimisation steps do).
ITERATIONS = {"birl": 6, "avril": 4, "brex": 5, "map": 3}


def make_results(axes=None, *, replicates=3, size=3, seed=0, name="synthetic"):
    """A results Dataset of the study's schema, random but finite for every task.

    ``axes`` maps axis names (card order) to values; ``replicate`` is added last. Without
    an ``n_features`` axis the tasks have 2 features, without a ``size`` axis the grid has
    side ``size``, and each method runs ``ITERATIONS[method]`` iterations.
    """
    if axes is None:
        axes = {"method": ["birl", "avril"], "n_features": [2, 4], "coverage": [0.25, 1.0]}
    axes = {**axes, "replicate": list(range(replicates))}
    dims = list(axes)
    shape = tuple(len(v) for v in axes.values())
    max_k = max(axes.get("n_features", [2]))
    max_s = max(axes.get("size", [size])) ** 2
    max_t = max(ITERATIONS[m] for m in axes.get("method", ["birl"]))
    rng = np.random.default_rng(seed)
    floats = {v: np.full(shape, np.nan) for v in FLOATS}
    w_true, w_mean = np.full((*shape, max_k), np.nan), np.full((*shape, max_k), np.nan)
    r_true, r_mean = np.full((*shape, max_s), np.nan), np.full((*shape, max_s), np.nan)
    distance = np.full((*shape, max_t), np.nan)
    for index in np.ndindex(shape):
        task = {d: axes[d][i] for d, i in zip(dims, index, strict=True)}
        method = task.get("method", "birl")
        k = task.get("n_features", 2)
        s = task.get("size", size) ** 2
        t = ITERATIONS[method]
        for v in FLOATS:
            floats[v][index] = rng.uniform(0.0, 1.0)
        floats["r_hat_max"][index] = np.nan if method in NOT_MCMC else rng.uniform(1.0, 1.02)
        floats["divergences"][index] = np.nan if method in NOT_MCMC else rng.integers(0, 3)
        floats["n_iterations"][index] = t
        w_true[index][:k] = rng.normal(size=k)
        w_mean[index][:k] = rng.normal(size=k)
        r_true[index][:s] = rng.normal(size=s)
        r_mean[index][:s] = rng.normal(size=s)
        distance[index][:t] = np.sort(rng.uniform(0.0, 2.0, size=t))[::-1]
    compiled = np.zeros(shape, dtype=bool)
    compiled[(slice(None),) * (len(shape) - 1) + (0,)] = True  # the first replicate compiles
    data = {v: (dims, floats[v]) for v in FLOATS}
    data.update(
        status=(dims, np.full(shape, "ok", dtype="<U7")),
        error=(dims, np.full(shape, "", dtype="<U40")),
        compiled=(dims, compiled),
        w_true=([*dims, "feature"], w_true),
        w_mean=([*dims, "feature"], w_mean),
        reward_true=([*dims, "state"], r_true),
        reward_mean=([*dims, "state"], r_mean),
        distance=([*dims, "iteration"], distance),
    )
    coords = {
        **axes,
        "feature": np.arange(max_k),
        "state": np.arange(max_s),
        "iteration": np.arange(max_t),
    }
    attrs = {"name": name, "compilations": 2, "seconds": 10.0, "workers": 1}
    if "size" not in axes:
        attrs["size"] = size
    return xr.Dataset(data, coords=coords, attrs=attrs)


def fail(results, status="failed", **where):
    """Mark the tasks at ``where`` (axis=value) as failed: NaN in every float variable."""
    out = results.copy(deep=True)
    out["status"].loc[where] = status
    out["error"].loc[where] = "RuntimeError: boom"
    for var in out.data_vars.values():
        if var.dtype.kind == "f":
            var.loc[where] = np.nan
    out["compiled"].loc[where] = False
    return out


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.fixture
def results():
    return make_results()


def _panels(fig):
    """The figure's panels (every axes but colorbars), in row-major order."""
    return [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]


# -- figure 1 ----------------------------------------------------------------------------


def test_plot_distance_puts_features_across_and_coverage_down_with_100_at_the_top(results):
    fig = plot_distance(results)
    assert isinstance(fig, Figure)
    panels = _panels(fig)
    assert len(panels) == 4
    grid = np.array(panels).reshape(2, 2)
    assert [ax.get_title() for ax in grid.ravel()] == [
        "K = 2, coverage 100%",
        "K = 4, coverage 100%",
        "K = 2, coverage 25%",
        "K = 4, coverage 25%",
    ]
    assert "synthetic" in fig.get_suptitle() and "median over 3 replicates" in fig.get_suptitle()
    assert "skipped" not in fig.get_suptitle()
    legend = fig.legends[0]
    assert [t.get_text() for t in legend.get_texts()] == ["birl", "avril"]


def test_plot_distance_draws_the_median_and_the_band_over_replicates_per_method(results):
    fig = plot_distance(results, band=(0.25, 0.75))
    bottom_left = np.array(_panels(fig)).reshape(2, 2)[1, 0]  # K = 2, coverage 25%
    lines = bottom_left.get_lines()
    assert [line.get_label() for line in lines] == ["birl", "avril"]
    assert len(bottom_left.collections) == 2  # one band per method
    for line, method in zip(lines, ("birl", "avril"), strict=True):
        d = results["distance"].sel(dict(method=method, n_features=2, coverage=0.25)).values
        t = {"birl": 6, "avril": 4}[method]  # lines as long as the method's iterations
        np.testing.assert_array_equal(line.get_xdata(), np.arange(1, t + 1))
        np.testing.assert_allclose(line.get_ydata(), np.median(d[:, :t], axis=0))
    band = bottom_left.collections[0].get_paths()[0].vertices
    d = results["distance"].sel(dict(method="birl", n_features=2, coverage=0.25)).values[:, :6]
    lo, hi = np.quantile(d, 0.25, axis=0), np.quantile(d, 0.75, axis=0)
    assert np.isclose(band[:, 1].min(), lo.min()) and np.isclose(band[:, 1].max(), hi.max())
    assert lines[0].get_color() != lines[1].get_color()


def test_plot_distance_skips_failed_tasks_and_says_how_many(results):
    broken = fail(results, method="birl", n_features=2, coverage=0.25, replicate=1)
    broken = fail(broken, "missing", method="avril", n_features=4, coverage=1.0, replicate=0)
    fig = plot_distance(broken)
    grid = np.array(_panels(fig)).reshape(2, 2)
    assert grid[1, 0].get_title() == "K = 2, coverage 25% · 1 skipped"
    assert grid[0, 1].get_title() == "K = 4, coverage 100% · 1 skipped"
    assert grid[0, 0].get_title() == "K = 2, coverage 100%"
    assert "2 of 24 tasks skipped" in fig.get_suptitle()
    birl = grid[1, 0].get_lines()[0]
    d = (
        results["distance"]
        .sel(dict(method="birl", n_features=2, coverage=0.25))
        .values[[0, 2], :6]
    )
    np.testing.assert_allclose(birl.get_ydata(), np.median(d, axis=0))


def test_plot_distance_draws_no_line_for_a_method_without_a_finished_task(results):
    broken = fail(results, method="avril", n_features=2, coverage=0.25)  # all replicates
    fig = plot_distance(broken)  # no all-NaN warning (warnings are errors)
    grid = np.array(_panels(fig)).reshape(2, 2)
    assert [line.get_label() for line in grid[1, 0].get_lines()] == ["birl"]
    assert len(grid[1, 0].collections) == 1
    assert len(grid[0, 0].get_lines()) == 2


def test_plot_distance_asks_to_select_another_axis():
    results = make_results(
        {"method": ["birl", "avril"], "n_features": [2], "beta": [1.0, 5.0], "coverage": [0.5]}
    )
    with pytest.raises(
        ParameterError, match=r"'beta' \(\[1\.0, 5\.0\]\).*results\.sel\(beta=1\.0\)"
    ):
        plot_distance(results)
    fig = plot_distance(results.sel(beta=5.0))
    assert len(_panels(fig)) == 1
    assert "beta = 5.0" in fig.get_suptitle()
    with pytest.raises(ParameterError, match="design"):
        plot_distance(make_results({"method": ["birl"], "design": ["pairs", "trajectories"]}))


def test_plot_distance_works_without_features_coverage_or_method_axes():
    results = make_results({"method": ["birl", "avril"]}, replicates=4)
    fig = plot_distance(results, logx=True)
    (ax,) = _panels(fig)
    assert len(ax.get_lines()) == 2 and ax.get_xscale() == "log"
    fig = plot_distance(results.sel(dict(method="avril")))
    (ax,) = _panels(fig)
    assert [line.get_label() for line in ax.get_lines()] == ["avril"]
    one_axis_value = make_results({"method": ["birl"], "slip": [0.1], "coverage": [0.5, 1.0]})
    assert len(_panels(plot_distance(one_axis_value))) == 2  # one-valued axes need no select
    assert len(_panels(plot_distance(results.sel(replicate=2)))) == 1


@pytest.mark.parametrize("band", [(0.9, 0.1), (0.1, 1.5), (0.5,), "ab"])
def test_a_band_must_be_two_increasing_quantiles(results, band):
    with pytest.raises(ParameterError, match="band"):
        plot_distance(results, band=band)
    with pytest.raises(ParameterError, match="band"):
        plot_nevd_coverage(results, band=band)
    with pytest.raises(ParameterError, match="band"):
        summary_table(results, band=band)


def test_missing_variables_and_wrong_types_are_named(results):
    with pytest.raises(ParameterError, match=r"lacks the variables \['distance'\]"):
        plot_distance(results.drop_vars("distance"))
    with pytest.raises(TypeError, match="Dataset"):
        time_table(results["nevd"])


# -- figure 2 ----------------------------------------------------------------------------


def test_heatmaps_have_a_row_per_configuration_and_one_colour_scale_per_row(results):
    fig = plot_reward_heatmaps(results, replicate=1)
    panels = np.array(_panels(fig)).reshape(4, 3)
    colorbars = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
    assert len(colorbars) == 4  # one per row
    rows = [(2, 0.25), (2, 1.0), (4, 0.25), (4, 1.0)]
    for row, (k, coverage) in zip(panels, rows, strict=True):
        assert [ax.get_title() for ax in row] == ["truth", "birl", "avril"]
        assert row[0].get_ylabel() == f"K = {k}, coverage {coverage:.0%}"
        task = results.sel(n_features=k, coverage=coverage, replicate=1)
        truth = task["reward_true"].sel(dict(method="birl")).values
        means = task["reward_mean"].values  # (method, state)
        every = np.concatenate([truth, means.ravel()])
        images = [ax.images[0] for ax in row]
        m = np.abs(every).max()
        for im in images:
            assert im.get_clim() == (-m, m)  # symmetric, covering truth and estimates
        assert len({id(im.norm) for im in images}) == 1  # one shared scale
        np.testing.assert_array_equal(images[0].get_array(), truth.reshape(3, 3))
        np.testing.assert_array_equal(images[2].get_array(), means[1].reshape(3, 3))
        assert sum(im.colorbar is not None for im in images) == 1
        (bar,) = [im.colorbar for im in images if im.colorbar is not None]
        assert bar.ax.get_ylabel() == "reward" and bar.ax.get_ylim() == (-m, m)
    assert "replicate 1" in fig.get_suptitle()


def test_heatmaps_leave_failed_panels_blank_and_scale_on_what_is_drawn(results):
    broken = fail(results, method="avril", n_features=4, coverage=1.0, replicate=0)
    fig = plot_reward_heatmaps(broken, n_features=4, coverage=1.0)
    truth, birl, avril = _panels(fig)
    assert avril.get_title() == "avril: failed" and not avril.images
    assert [t.get_text() for t in avril.texts] == ["failed"]
    task = results.sel(n_features=4, coverage=1.0, replicate=0)
    drawn = np.concatenate(
        [
            task["reward_true"].sel(dict(method="birl")).values,
            task["reward_mean"].sel(dict(method="birl")),
        ]
    )
    assert truth.images[0].get_clim() == (-np.abs(drawn).max(), np.abs(drawn).max())
    assert "1 of 2 tasks skipped" in fig.get_suptitle()
    # the truth is read from a task that recorded it, even when the first method failed
    worse = fail(results, method="birl", n_features=4, coverage=1.0, replicate=0)
    worse["reward_true"].loc[dict(method="birl")] = np.nan
    truth, birl, avril = _panels(plot_reward_heatmaps(worse, n_features=4, coverage=1.0))
    expected = task["reward_true"].sel(dict(method="avril")).values.reshape(3, 3)
    np.testing.assert_array_equal(truth.images[0].get_array(), expected)


def test_heatmap_selection_keywords(results):
    fig = plot_reward_heatmaps(results, n_features=2)
    assert len(_panels(fig)) == 2 * 3
    fig = plot_reward_heatmaps(results, coverage=[1.0], method=["avril"])
    assert [ax.get_title() for ax in _panels(fig)] == ["truth", "avril", "truth", "avril"]
    fig = plot_reward_heatmaps(results, method="birl", n_features=4, coverage=0.25)
    assert [ax.get_title() for ax in _panels(fig)] == ["truth", "birl"]
    assert _panels(fig)[0].get_ylabel() == "reward"  # a single configuration
    fig = plot_reward_heatmaps(results.sel(replicate=2), n_features=2, coverage=1.0)
    assert "replicate 2" in fig.get_suptitle() and "K = 2, coverage 100%" in fig.get_suptitle()
    expected = results["reward_mean"].sel(dict(method="avril", n_features=2, coverage=1.0))
    np.testing.assert_array_equal(
        _panels(fig)[2].images[0].get_array(), expected.sel(replicate=2).values.reshape(3, 3)
    )
    with pytest.raises(ParameterError, match="`beta` is not an axis"):
        plot_reward_heatmaps(results, beta=1.0)
    with pytest.raises(ParameterError, match=r"`n_features` = 3 is not among.*\[2, 4\]"):
        plot_reward_heatmaps(results, n_features=3)
    with pytest.raises(ParameterError, match=r"`replicate` = 7 is not among"):
        plot_reward_heatmaps(results, replicate=7)
    with pytest.raises(ParameterError, match=r"4 configurations.*max_rows` = 3"):
        plot_reward_heatmaps(results, max_rows=3)


def test_heatmaps_of_grids_of_several_sizes():
    results = make_results({"method": ["birl"], "size": [2, 4]}, size=4)
    fig = plot_reward_heatmaps(results)
    shapes = [ax.images[0].get_array().shape for ax in _panels(fig)]
    assert shapes == [(2, 2), (2, 2), (4, 4), (4, 4)]
    no_size = make_results({"method": ["birl"]}, size=3)
    del no_size.attrs["size"]  # the side is read from the finite true rewards
    (truth, _) = _panels(plot_reward_heatmaps(no_size))
    assert truth.images[0].get_array().shape == (3, 3)


def test_heatmaps_of_an_all_zero_row_keep_a_scale_around_zero():
    results = make_results({"method": ["birl"]}, size=2)
    results["reward_true"][:] = 0.0
    results["reward_mean"][:] = 0.0
    truth, birl = _panels(plot_reward_heatmaps(results))
    assert truth.images[0].get_clim() == birl.images[0].get_clim() == (-1.0, 1.0)


def test_line_figures_label_their_axes_and_list_each_method_once(results):
    broken = fail(results, method="avril")  # every avril task failed: "(no run)"
    for fig, xlabel, ylabel in (
        (plot_distance(broken), "iteration", "distance to the true reward"),
        (plot_nevd_coverage(broken), "state coverage", "normalised EVD"),
    ):
        fig.canvas.draw()
        (legend,) = fig.legends
        labels = [t.get_text() for t in legend.get_texts()]
        assert labels == ["birl", "avril (no run)"]
        assert legend.get_title().get_text() == "method"
        panels = _panels(fig)
        assert {ax.get_xlabel() for ax in panels if ax.get_xlabel()} == {xlabel}
        assert {ax.get_ylabel() for ax in panels if ax.get_ylabel()} == {ylabel}
    ticks = [t.get_text() for t in _panels(plot_nevd_coverage(results))[0].get_xticklabels()]
    assert ticks == ["25%", "100%"]


# -- NEVD against coverage ---------------------------------------------------------------


def test_nevd_coverage_has_a_panel_per_feature_count_and_a_line_per_method():
    results = make_results(
        {"method": ["birl", "brex", "avril"], "n_features": [4, 2], "coverage": [1.0, 0.5, 0.25]},
        replicates=5,
    )
    broken = fail(results, method="brex", n_features=2, coverage=0.5, replicate=3)
    fig = plot_nevd_coverage(broken, band=(0.2, 0.8))
    panels = _panels(fig)
    assert [ax.get_title() for ax in panels] == ["K = 2 · 1 skipped", "K = 4"]
    assert "1 of 90 tasks skipped" in fig.get_suptitle()
    for ax in panels:
        assert [line.get_label() for line in ax.get_lines()] == ["birl", "brex", "avril"]
        assert len(ax.collections) == 3
    brex = panels[0].get_lines()[1]
    np.testing.assert_array_equal(brex.get_xdata(), [0.25, 0.5, 1.0])
    nevd = results["nevd"].sel(dict(method="brex", n_features=2)).sel(coverage=[0.25, 0.5, 1.0])
    expected = np.median(nevd.values, axis=-1)
    expected[1] = np.median(np.delete(nevd.values[1], 3))
    np.testing.assert_allclose(brex.get_ydata(), expected)


def test_nevd_coverage_without_a_coverage_axis():
    results = make_results({"method": ["birl", "map"]})
    (ax,) = _panels(plot_nevd_coverage(results))
    assert len(ax.get_lines()) == 2
    (ax,) = _panels(plot_nevd_coverage(make_results({"method": ["birl"], "coverage": [0.5]})))
    np.testing.assert_array_equal(ax.get_lines()[0].get_xdata(), [0.5])
    with pytest.raises(ParameterError, match="n_trajectories"):
        plot_nevd_coverage(make_results({"method": ["birl"], "n_trajectories": [1, 2]}))


# -- tables ------------------------------------------------------------------------------


def test_time_table_against_hand_computed_values():
    results = make_results(
        {"method": ["birl", "avril"], "n_features": [2, 4], "coverage": [0.25, 1.0]},
        replicates=4,
    )
    where = dict(method="birl", n_features=2, coverage=0.25)
    results["fit_seconds"].loc[where] = [1.0, 2.0, 6.0, 3.0]
    results["seconds"].loc[where] = [10.0, 20.0, 30.0, 60.0]
    results["compile_seconds"].loc[where] = [5.0, 0.0, 0.0, 0.0]
    results["r_hat_max"].loc[where] = [1.0, 1.02, 1.005, 1.01]
    broken = fail(results, **where, replicate=3)
    broken = fail(broken, "missing", method="avril", n_features=4, coverage=1.0, replicate=0)
    table = time_table(broken)
    assert isinstance(table, pd.DataFrame)
    assert table.index.names == ["n_features", "coverage", "method"]
    assert len(table) == 8
    assert list(table.columns) == [
        "tasks",
        "failed",
        "missing",
        "fit_seconds",
        "compile_seconds",
        "compilations",
        "seconds",
        "minutes",
        "r_hat_fraction",
    ]
    row = table.loc[(2, 0.25, "birl")]
    assert row["tasks"] == 4 and row["failed"] == 1 and row["missing"] == 0
    assert row["fit_seconds"] == pytest.approx(3.0)  # the failed task's value is left out
    assert row["seconds"] == pytest.approx(60.0) and row["minutes"] == pytest.approx(1.0)
    assert row["compile_seconds"] == pytest.approx(5.0) and row["compilations"] == 1
    assert row["r_hat_fraction"] == pytest.approx(1 / 3)  # 1.02 of 1.0, 1.02, 1.005
    avril = table.xs("avril", level="method")
    assert avril["r_hat_fraction"].isna().all()  # not MCMC
    assert table.loc[(4, 1.0, "avril"), "missing"] == 1
    assert table["failed"].sum() == 1 and table["missing"].sum() == 1
    other = table.loc[(4, 0.25, "birl")]
    task = results.sel(dict(method="birl", n_features=4, coverage=0.25))
    assert other["fit_seconds"] == pytest.approx(task["fit_seconds"].values.mean())
    assert other["seconds"] == pytest.approx(task["seconds"].values.sum())
    assert other["r_hat_fraction"] == pytest.approx((task["r_hat_max"].values >= 1.01).mean())


def test_time_table_of_a_method_whose_tasks_all_failed_and_of_one_configuration():
    results = make_results({"method": ["birl", "map"]}, replicates=2)
    broken = fail(results, method="birl")
    table = time_table(broken)
    assert table.index.names == ["method"]
    assert table.loc["birl", "failed"] == 2
    assert np.isnan(table.loc["birl", "fit_seconds"]) and np.isnan(table.loc["birl", "seconds"])
    assert np.isnan(table.loc["birl", "r_hat_fraction"])
    assert table.loc["map", "fit_seconds"] == pytest.approx(results["fit_seconds"][1].mean())
    single = time_table(results.sel(dict(method="birl")))
    assert list(single.index) == ["birl"]


def test_summary_table_against_hand_computed_quantiles():
    results = make_results(
        {"method": ["birl", "avril"], "coverage": [0.5, 1.0], "beta": [2.0]}, replicates=5
    )
    where = dict(method="avril", coverage=0.5, beta=2.0)
    results["nevd"].loc[where] = [0.1, 0.5, 0.2, 0.4, 0.3]
    broken = fail(results, **where, replicate=4)
    table = summary_table(broken, band=(0.25, 0.75))
    assert table.index.names == ["coverage", "beta", "method"]
    assert list(table.columns[:2]) == ["runs", "skipped"]
    for name in ("centred_cosine", "nevd", "final_distance"):
        assert {f"{name}_median", f"{name}_q25", f"{name}_q75"} <= set(table.columns)
    row = table.loc[(0.5, 2.0, "avril")]
    assert row["runs"] == 4 and row["skipped"] == 1
    nevd = np.array([0.1, 0.5, 0.2, 0.4])
    assert row["nevd_median"] == pytest.approx(0.3)
    assert row["nevd_q25"] == pytest.approx(np.quantile(nevd, 0.25))
    assert row["nevd_q75"] == pytest.approx(np.quantile(nevd, 0.75))
    # the final distance is each task's distance at its last iteration (4 for avril)
    final = results["distance"].sel(where).values[:4, 3]
    assert row["final_distance_median"] == pytest.approx(np.median(final))
    birl = results.sel(dict(method="birl", coverage=1.0, beta=2.0))
    row = table.loc[(1.0, 2.0, "birl")]
    assert row["final_distance_median"] == pytest.approx(np.median(birl["distance"][:, 5]))
    assert row["centred_cosine_q75"] == pytest.approx(
        np.quantile(birl["centred_cosine"].values, 0.75)
    )


def test_summary_table_of_a_configuration_without_a_finished_task(results):
    broken = fail(results, method="birl", n_features=4, coverage=1.0)
    table = summary_table(broken)
    row = table.loc[(4, 1.0, "birl")]
    assert row["runs"] == 0 and row["skipped"] == 3
    assert row[[c for c in table.columns if c.startswith("nevd")]].isna().all()
    assert table.drop(index=(4, 1.0, "birl"))["nevd_median"].notna().all()


def test_tables_index_by_every_configuration_axis_in_card_order():
    results = make_results(
        {"method": ["birl", "map"], "design": ["pairs", "trajectories"], "slip": [0.0, 0.2]}
    )
    for table in (time_table(results), summary_table(results)):
        assert table.index.names == ["design", "slip", "method"]  # the dims' order, method last
        assert len(table) == 8
    assert time_table(results).xs("map", level="method")["r_hat_fraction"].isna().all()
