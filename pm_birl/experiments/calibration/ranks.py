"""Thinning posterior draws to about their effective sample size, and ranking against them.

SBC's ranks are uniform only if the ``L`` draws a true value is ranked among are (close
to) independent: autocorrelated draws make the rank histogram of a correct fit look
U- or hump-shaped (Talts et al. 2018, section 4.2). :func:`thin` therefore keeps every
``t``-th draw of each chain, ``t = ceil(n / ess)`` with ``n`` the draws of all chains
and ``ess`` the smallest bulk ESS of the weights, and then at most ``max_draws`` of the
kept draws, evenly spaced over the pooled chains.

:func:`rank` counts the draws below the true value, ties broken uniformly at random; a
rank is uniform on ``0..L`` for a calibrated fit. :func:`pit` maps it to ``(0, 1)`` with
a uniform jitter, ``(rank + U) / (L + 1)``, which is exactly ``Uniform(0, 1)`` when the
rank is uniform, whatever ``L`` each simulation kept -- so simulations of different ``L``
are tested together.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["pit", "rank", "thin"]


def thin(draws: np.ndarray, ess: float, *, max_draws: int) -> tuple[np.ndarray, int]:
    """Every ``ceil(n / ess)``-th draw of each chain, at most ``max_draws`` of them.

    Parameters
    ----------
    draws : ndarray, shape (C, D, ...)
        Draws by chain.
    ess : float
        The effective sample size (a NaN or a value < 1 counts as 1; above ``C * D`` as
        ``C * D``).
    max_draws : int
        L at most.

    Returns
    -------
    kept : ndarray, shape (L, ...)
        The kept draws, chains pooled in order.
    step : int
        The thinning step ``t``.
    """
    draws = np.asarray(draws)
    C, D = draws.shape[:2]
    n = C * D
    ess = 1.0 if not math.isfinite(ess) else min(max(ess, 1.0), float(n))
    step = max(1, math.ceil(n / ess))
    kept = draws[:, ::step].reshape(-1, *draws.shape[2:])
    if kept.shape[0] > max_draws:
        idx = np.linspace(0, kept.shape[0] - 1, max_draws).round().astype(np.int64)
        kept = kept[idx]
    return kept, step


def rank(true: np.ndarray, draws: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The rank of each true value among the draws, ties broken at random.

    Parameters
    ----------
    true : ndarray, shape (Q,)
    draws : ndarray, shape (L, Q)
    rng : Generator

    Returns
    -------
    ndarray of int64, shape (Q,)
        ``#(draws < true) + B``, ``B`` uniform on ``0..#(draws == true)``; in ``0..L``.
    """
    true = np.asarray(true, dtype=np.float64)
    draws = np.asarray(draws, dtype=np.float64)
    below = np.sum(draws < true, axis=0)
    ties = np.sum(draws == true, axis=0)
    return (below + rng.integers(0, ties + 1)).astype(np.int64)


def pit(ranks: np.ndarray, n_draws, rng: np.random.Generator) -> np.ndarray:
    """``(rank + U) / (L + 1)``, ``U ~ Uniform(0, 1)``: uniform on ``(0, 1)`` when the rank
    is uniform on ``0..L``. ``ranks`` and ``n_draws`` (L) broadcast."""
    ranks = np.asarray(ranks, dtype=np.float64)
    return (ranks + rng.uniform(size=ranks.shape)) / (np.asarray(n_draws, dtype=np.float64) + 1)
