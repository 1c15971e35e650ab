"""Thinning to the ESS, ranks with random ties, PIT values."""

from __future__ import annotations

import numpy as np
import pytest

from pm_birl.experiments.calibration.ranks import pit, rank, thin


def test_thin_keeps_every_ceil_n_over_ess_draw_per_chain():
    draws = np.arange(2 * 100 * 3, dtype=float).reshape(2, 100, 3)
    kept, step = thin(draws, 20.0, max_draws=1000)
    assert step == 10
    assert kept.shape == (20, 3)
    np.testing.assert_array_equal(kept[:10], draws[0, ::10])
    np.testing.assert_array_equal(kept[10:], draws[1, ::10])
    kept, step = thin(draws, 30.0, max_draws=1000)  # ceil(200 / 30) = 7
    assert step == 7 and kept.shape[0] == 2 * 15


def test_thin_caps_at_max_draws_evenly():
    draws = np.arange(400, dtype=float).reshape(2, 200)
    kept, step = thin(draws, 400.0, max_draws=9)
    assert step == 1 and kept.shape == (9,)
    assert kept[0] == 0 and kept[-1] == 399


@pytest.mark.parametrize("ess", [float("nan"), 0.2, 1e9])
def test_thin_bounds_the_ess(ess):
    draws = np.zeros((2, 50))
    kept, step = thin(draws, ess, max_draws=100)
    assert step == (100 if ess < 1 or ess != ess else 1)
    assert kept.shape[0] == (2 if step == 100 else 100)


def test_rank_counts_below_and_breaks_ties_at_random():
    rng = np.random.default_rng(0)
    draws = np.array([[0.0, 1.0], [1.0, 1.0], [2.0, 1.0], [3.0, 1.0]])
    ranks = np.array([rank(np.array([1.5, 1.0]), draws, rng) for _ in range(400)])
    assert np.all(ranks[:, 0] == 2)
    assert set(np.unique(ranks[:, 1])) == {0, 1, 2, 3, 4}  # four ties: 0..4


def test_uniform_ranks_give_uniform_pit():
    rng = np.random.default_rng(1)
    L = np.array([5, 20, 99])[rng.integers(0, 3, size=20_000)]
    ranks = rng.integers(0, L + 1)
    u = pit(ranks, L, rng)
    assert u.min() > 0 and u.max() < 1
    counts, _ = np.histogram(u, bins=10, range=(0, 1))
    assert np.all(np.abs(counts - 2000) < 200)


def test_exchangeable_draws_give_uniform_ranks():
    """A true value drawn from the same distribution as the draws: ranks uniform on 0..L."""
    rng = np.random.default_rng(2)
    ranks = np.array([rank(rng.normal(size=1), rng.normal(size=(9, 1)), rng)[0]
                      for _ in range(5000)])  # fmt: skip
    counts = np.bincount(ranks, minlength=10)
    assert counts.size == 10 and np.all(np.abs(counts - 500) < 100)
