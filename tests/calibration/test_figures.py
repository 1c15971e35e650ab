"""Image tests of the calibration figures on synthetic records (Agg backend): panels, titles,
axis labels, bar counts, bands and legends, read from the Figure; no pixel comparison."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy import stats  # noqa: E402

from pm_birl.calibration import Calibration  # noqa: E402
from pm_birl.experiments.calibration.figures import (  # noqa: E402
    ecdf_differences,
    rank_histograms,
)
from pm_birl.experiments.calibration.uniformity import CalibrationResult, ecdf_band  # noqa: E402

CARD = Calibration(
    name="figures", likelihood="boltzmann", simulations=40, size=3, n_features=2, n_demos=10,
    draws=150, tune=150, chains=2, max_draws=49, bins=5, seed=1,
)  # fmt: skip
QUANTITIES = ["w[f0]", "w[f1]", "loglik"]


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.fixture
def result():
    rng = np.random.default_rng(3)
    pit = rng.uniform(size=(40, 3))
    records = [
        {
            "status": "ok",
            "quantities": QUANTITIES,
            "coords": {"simulation": i},
            "ranks": np.floor(pit[i] * 50).astype(int).tolist(),
            "pit": pit[i].tolist(),
            "true": [0.0, 0.0, 0.0],
            "w_true": [0.5, -0.5],
            "compiled": i == 0,
        }
        for i in range(40)
    ]
    return CalibrationResult(CARD, records)


def _panels(fig):
    return [ax for ax in fig.axes if ax.get_visible()]


def test_rank_histograms_draw_counts_band_and_labels(result):
    fig = rank_histograms(result, prob=0.99)
    panels = _panels(fig)
    assert len(panels) == 3
    lo, hi = stats.binom.ppf([0.005, 0.995], 40, 1 / 5)
    for ax, q in zip(panels, QUANTITIES, strict=True):
        p = float(result.tests["p_holm"].sel(quantity=q))
        assert ax.get_title() == f"{q}  (Holm p = {p:.2g})"
        assert ax.get_xlabel() == "PIT (normalised rank)" and ax.get_ylabel() == "simulations"
        (bars,) = ax.containers  # the histogram
        expected, _ = np.histogram(result.dataset["pit"].sel(quantity=q), bins=5, range=(0, 1))
        np.testing.assert_array_equal([b.get_height() for b in bars], expected)
        (band,) = [p for p in ax.patches if p.get_label() == "99% band of a bin"]
        assert (band.get_y(), band.get_y() + band.get_height()) == (lo, hi)  # Binomial(N, 1/bins)
        (mean,) = ax.get_lines()
        assert mean.get_label() == "expected count" and mean.get_ydata()[0] == 40 / 5
        assert ax.get_xlim() == (0.0, 1.0)
    labels = [t.get_text() for t in panels[0].get_legend().get_texts()]
    assert sorted(labels) == ["99% band of a bin", "expected count", "simulations"]
    assert all(ax.get_legend() is None for ax in panels[1:])
    assert "N = 40" in fig.get_suptitle()


def test_ecdf_differences_draw_the_curve_and_the_band(result):
    fig = ecdf_differences(result, prob=0.95)
    panels = _panels(fig)
    z, lower, upper = ecdf_band(40, prob=0.95)
    for ax, q in zip(panels, QUANTITIES, strict=True):
        assert ax.get_xlabel() == "PIT (normalised rank)"
        assert ax.get_ylabel() == "ECDF - uniform CDF"
        p = float(result.tests["p_ecdf"].sel(quantity=q))
        assert ax.get_title() == f"{q}  (ECDF p = {p:.2g})"
        (curve,) = [ln for ln in ax.get_lines() if ln.get_label() == "ECDF - uniform"]
        u = np.sort(result.dataset["pit"].sel(quantity=q).values)
        np.testing.assert_allclose(curve.get_ydata(), np.searchsorted(u, z, side="right") / 40 - z)
    labels = [t.get_text() for t in panels[0].get_legend().get_texts()]
    assert sorted(labels) == ["95% simultaneous band", "ECDF - uniform"]
    assert "95% simultaneous band" in fig.get_suptitle()
