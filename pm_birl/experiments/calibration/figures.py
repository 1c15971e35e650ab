"""Figures of a calibration: rank histograms and ECDF differences, one panel per quantity."""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from pm_birl.experiments.calibration.uniformity import ecdf_band

__all__ = ["ecdf_differences", "rank_histograms"]


def _grid(n: int, *, width: float = 2.6):
    import matplotlib.pyplot as plt

    cols = min(n, 4)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, 2.2 * rows), squeeze=False,
                             constrained_layout=True)  # fmt: skip
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    return fig, axes.ravel()[:n]


def rank_histograms(result, *, bins: int | None = None, prob: float = 0.99):
    """A histogram of each quantity's PIT values, with the ``prob`` band of a bin count.

    Parameters
    ----------
    result : CalibrationResult
    bins : int, optional
        Default the card's ``bins``.
    prob : float, default 0.99
        Pointwise band of one bin's count, ``Binomial(N, 1 / bins)``.

    Returns
    -------
    matplotlib.figure.Figure
        One panel per quantity (title: its name and Holm p-value), x label "PIT
        (normalised rank)", y label "simulations"; the first panel's legend names the
        bars, the expected count and the band.
    """
    bins = result.card.bins if bins is None else bins
    pit = result.dataset["pit"]
    names = list(pit["quantity"].values)
    n = pit.sizes["simulation"]
    fig, axes = _grid(len(names))
    lo, hi = stats.binom.ppf([(1 - prob) / 2, (1 + prob) / 2], n, 1 / bins)
    for i, (ax, q) in enumerate(zip(axes, names, strict=True)):
        ax.axhspan(lo, hi, color="0.85", zorder=0, label=f"{prob:.0%} band of a bin")
        ax.axhline(n / bins, color="0.5", lw=0.8, label="expected count")
        ax.hist(pit.sel(quantity=q).values, bins=bins, range=(0, 1), color="C0",
                edgecolor="white", label="simulations")  # fmt: skip
        p = float(result.tests["p_holm"].sel(quantity=q))
        ax.set_title(f"{q}  (Holm p = {p:.2g})", fontsize=9)
        ax.set_xlim(0, 1)
        ax.set_xlabel("PIT (normalised rank)", fontsize=8)
        ax.set_ylabel("simulations", fontsize=8)
        if i == 0:
            ax.legend(fontsize=7, loc="lower center")
    fig.suptitle(f"{result.card.name}: rank histograms, N = {n} ({result.verdict})", fontsize=10)
    return fig


def ecdf_differences(result, *, prob: float = 0.95):
    """ECDF minus the uniform CDF of each quantity's PIT values, with the simultaneous
    ``prob`` band (:func:`~pm_birl.experiments.calibration.uniformity.ecdf_band`).

    Parameters
    ----------
    result : CalibrationResult
    prob : float, default 0.95
        Simultaneous coverage of the band.

    Returns
    -------
    matplotlib.figure.Figure
        One panel per quantity (title: its name and ECDF p-value), x label "PIT
        (normalised rank)", y label "ECDF - uniform CDF"; the first panel's legend names
        the curve and the band.
    """
    pit = result.dataset["pit"]
    names = list(pit["quantity"].values)
    n = pit.sizes["simulation"]
    z, lower, upper = ecdf_band(n, prob=prob)
    fig, axes = _grid(len(names))
    for i, (ax, q) in enumerate(zip(axes, names, strict=True)):
        u = np.sort(pit.sel(quantity=q).values)
        ecdf = np.searchsorted(u, z, side="right") / n
        ax.fill_between(z, lower - z, upper - z, step="post", color="0.85",
                        label=f"{prob:.0%} simultaneous band")  # fmt: skip
        ax.step(z, ecdf - z, where="post", color="C0", label="ECDF - uniform")
        ax.axhline(0, color="0.5", lw=0.8)
        p = float(result.tests["p_ecdf"].sel(quantity=q))
        ax.set_title(f"{q}  (ECDF p = {p:.2g})", fontsize=9)
        ax.set_xlim(0, 1)
        ax.set_xlabel("PIT (normalised rank)", fontsize=8)
        ax.set_ylabel("ECDF - uniform CDF", fontsize=8)
        if i == 0:
            ax.legend(fontsize=7, loc="lower center")
    fig.suptitle(f"{result.card.name}: ECDF - uniform, {prob:.0%} simultaneous band, N = {n}",
                 fontsize=10)  # fmt: skip
    return fig
