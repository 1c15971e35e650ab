"""Are the ranks uniform? Two tests per quantity, one p-value, one corrected verdict.

For each ranked quantity the N PIT values ``u = (rank + U) / (L + 1)``
(:func:`~pm_birl.experiments.calibration.ranks.pit`) are tested two ways:

* **chi-square** over ``bins`` equal bins of ``(0, 1)`` (:func:`scipy.stats.chisquare`):
  sensitive to a shape spread over the whole range;
* **simultaneous ECDF band** (Säilynoja, Bürkner & Vehtari 2022), the statistic of
  ArviZ's PIT-ECDF plots (:mod:`arviz_stats.ecdf_utils`): ``gamma = 1 - 2 min_i
  min(P(B_i <= N F(z_i)), P(B_i >= N F(z_i)))`` over ``z_i = i / N``, ``B_i ~
  Binomial(N, z_i)``; its p-value is the fraction of uniform samples of size N (2000 of
  them, a fixed seed) whose ``gamma`` is at least as large. Sensitive to a shift or a
  spread (a biased or over/under-dispersed posterior) that piles ranks at one end.

The quantity's p-value is ``min(1, 2 min(p_chi2, p_ecdf))`` (Bonferroni over its two
tests), and the verdict rejects uniformity if any quantity's Holm-adjusted p-value is
below ``alpha``: a family-wise error of at most ``alpha`` for a correct fit, whatever the
number of quantities.
"""

from __future__ import annotations

import functools
import json
import logging
import os
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
from scipy import stats
from scipy.special import bdtr

from pm_birl.errors import ParameterError

__all__ = [
    "CalibrationResult",
    "chi_square",
    "ecdf_band",
    "ecdf_test",
    "holm",
    "uniformity",
]

logger = logging.getLogger(__name__)

#: Uniform samples simulated for the ECDF test's null distribution and its band.
ECDF_SIMULATIONS = 2000


def check_alpha(alpha) -> float:
    """``alpha`` as a float in ``(0, 1)``, or a named error."""
    if isinstance(alpha, bool) or not isinstance(alpha, int | float) or not 0 < alpha < 1:
        raise ParameterError(f"`alpha` must be a number in (0, 1), got {alpha!r}")
    return float(alpha)


def _check_pit(u) -> np.ndarray:
    u = np.asarray(u, dtype=np.float64)
    if u.ndim != 1 or u.size < 2 or not np.all((u >= 0) & (u <= 1)):
        raise ParameterError(
            f"`u` must be a 1-D array of at least 2 PIT values in [0, 1], got shape {u.shape}"
        )
    return u


def chi_square(u, *, bins: int) -> tuple[float, float]:
    """Chi-square statistic and p-value of ``u`` (shape (N,)) over ``bins`` equal bins."""
    u = _check_pit(u)
    counts, _ = np.histogram(u, bins=bins, range=(0.0, 1.0))
    res = stats.chisquare(counts)
    return float(res.statistic), float(res.pvalue)


def _gamma(counts: np.ndarray, n: int, z: np.ndarray) -> np.ndarray:
    """The ECDF statistic of ECDF counts ``counts`` (..., n-1) at ``z`` (n-1,)."""
    lower = bdtr(counts, n, z).min(axis=-1)
    # P(B >= c) = 1 - P(B <= c - 1), which is 1 for c = 0 (bdtr(-1, ...) is NaN)
    at_least = np.where(counts > 0, 1.0 - bdtr(np.maximum(counts - 1, 0), n, z), 1.0)
    upper = at_least.min(axis=-1)
    return 1.0 - 2.0 * np.minimum(lower, upper)


def _counts(u: np.ndarray, n: int) -> np.ndarray:
    """``#(u <= i / n)`` for ``i = 1..n-1``, per row of ``u`` (..., n)."""
    cells = np.clip(np.floor(u * n).astype(np.int64), 0, n - 1)
    flat = cells.reshape(-1, n)
    hist = np.zeros((flat.shape[0], n), dtype=np.int64)
    np.add.at(hist, (np.arange(flat.shape[0])[:, None], flat), 1)
    return np.cumsum(hist, axis=1)[:, : n - 1].reshape(*u.shape[:-1], n - 1)


@functools.lru_cache(maxsize=64)
def _null_gammas(n: int) -> np.ndarray:
    rng = np.random.default_rng(214)
    z = np.arange(1, n) / n
    return np.sort(_gamma(_counts(rng.uniform(size=(ECDF_SIMULATIONS, n)), n), n, z))


def ecdf_test(u) -> float:
    """The p-value of the simultaneous ECDF test of ``u`` (shape (N,), see the notes)."""
    u = _check_pit(u)
    n = u.size
    z = np.arange(1, n) / n
    observed = _gamma(_counts(u[None, :], n), n, z)[0]
    null = _null_gammas(n)
    return float((np.sum(null >= observed - 1e-12) + 1) / (null.size + 1))


def ecdf_band(n: int, *, prob: float = 0.95) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The simultaneous ``prob`` band of the ECDF of ``n`` uniform values.

    Returns
    -------
    z, lower, upper : ndarray, shape (n + 1,)
        Evaluation points ``0, 1/n, ..., 1`` and the band's ECDF values there (with
        ArviZ's :func:`arviz_stats.ecdf_utils.get_pointwise_confidence_band`).
    """
    from arviz_stats.ecdf_utils import get_pointwise_confidence_band

    z = np.arange(1, n) / n
    level = float(np.quantile(_null_gammas(n), prob))
    lower, upper = get_pointwise_confidence_band(level, n, z)
    pad = np.array([0.0]), np.array([1.0])
    return (np.concatenate([pad[0], z, pad[1]]), np.concatenate([pad[0], lower, pad[1]]),
            np.concatenate([pad[0], upper, pad[1]]))  # fmt: skip


def holm(p) -> np.ndarray:
    """Holm's step-down adjusted p-values of ``p`` (shape (M,)), in the input order."""
    p = np.asarray(p, dtype=np.float64)
    m = p.size
    order = np.argsort(p)
    adjusted = np.maximum.accumulate((m - np.arange(m)) * p[order])
    out = np.empty(m)
    out[order] = np.minimum(adjusted, 1.0)
    return out


def uniformity(pit: xr.DataArray, *, bins: int, alpha: float = 0.05) -> xr.Dataset:
    """The tests of every quantity of ``pit`` (dims ``simulation, quantity``).

    Returns
    -------
    xr.Dataset
        Dims ``quantity``: ``chi2``, ``p_chi2``, ``p_ecdf``, ``p_value``, ``p_holm`` and
        ``rejected`` (``p_holm < alpha``); attrs ``verdict`` (``"pass"`` or ``"fail"``),
        ``alpha``, ``bins``, ``n_simulations``.
    """
    alpha = check_alpha(alpha)
    chi2, p_chi2, p_ecdf = [], [], []
    for q in pit["quantity"].values:
        u = pit.sel(quantity=q).values
        u = u[np.isfinite(u)]
        c, pc = chi_square(u, bins=bins)
        chi2.append(c)
        p_chi2.append(pc)
        p_ecdf.append(ecdf_test(u))
    p = np.minimum(1.0, 2.0 * np.minimum(p_chi2, p_ecdf))
    adjusted = holm(p)
    coords = {"quantity": pit["quantity"].values}
    ds = xr.Dataset(
        {
            "chi2": ("quantity", np.array(chi2)),
            "p_chi2": ("quantity", np.array(p_chi2)),
            "p_ecdf": ("quantity", np.array(p_ecdf)),
            "p_value": ("quantity", p),
            "p_holm": ("quantity", adjusted),
            "rejected": ("quantity", adjusted < alpha),
        },
        coords=coords,
    )
    ds.attrs.update(verdict="fail" if bool((adjusted < alpha).any()) else "pass", alpha=alpha,
                    bins=int(bins), n_simulations=int(pit.sizes["simulation"]))  # fmt: skip
    return ds


class CalibrationResult:
    """The records of a calibration's simulations, as xarray, with the uniformity tests.

    Parameters
    ----------
    card : Calibration
    records : list of dict
        The simulations' records (:func:`~pm_birl.experiments.calibration.runner.
        run_simulation`), in simulation order; failed ones are kept in ``failed``.
    seconds : float
    workers : int
    alpha : float

    Attributes
    ----------
    dataset : xr.Dataset
        Dims ``(simulation, quantity)``: ``rank``, ``pit``, ``true``; dims
        ``simulation``: ``n_draws`` (L), ``step``, ``ess_bulk_min``, ``r_hat_max``,
        ``divergences``, ``compiled``, ``fit_seconds``; ``w_true`` (simulation, feature).
        Only the simulations that ran.
    tests : xr.Dataset
        :func:`uniformity` of ``dataset.pit``.
    failed : list of dict
    """

    def __init__(self, card, records: list[dict[str, Any]], *, seconds: float = 0.0,
                 workers: int = 0, alpha: float = 0.05) -> None:  # fmt: skip
        self.card = card
        self.seconds = seconds
        self.workers = workers
        self.alpha = check_alpha(alpha)
        ok = [r for r in records if r.get("status") == "ok"]
        self.failed = [r for r in records if r.get("status") != "ok"]
        self.compilations = sum(1 for r in records if r.get("compiled"))
        if len(ok) < 2:
            raise ParameterError(
                f"a calibration needs at least 2 simulations that ran, got {len(ok)} "
                f"({len(self.failed)} failed: {self.failed[0]['error'] if self.failed else ''})"
            )
        self.dataset = _dataset(ok)
        self.tests = uniformity(self.dataset["pit"], bins=card.bins, alpha=self.alpha)

    @property
    def verdict(self) -> str:
        """``"pass"`` (uniform ranks) or ``"fail"``."""
        return self.tests.attrs["verdict"]

    @property
    def passed(self) -> bool:
        """Whether no quantity's ranks were found non-uniform."""
        return self.verdict == "pass"

    def table(self):
        """The tests as a pandas DataFrame, one row per quantity."""
        return self.tests.to_dataframe()

    def save(self, out: str | os.PathLike[str]) -> list[Path]:
        """Write ``results.nc``, ``uniformity.csv`` and ``summary.json`` to ``out``."""
        out = Path(os.fspath(out))
        ds = self.dataset.copy()
        ds.attrs.update(self.tests.attrs)
        ds.to_netcdf(out / "results.nc", engine="h5netcdf")
        self.table().to_csv(out / "uniformity.csv")
        (out / "summary.json").write_text(json.dumps(self.summary(), indent=1))
        return [out / "results.nc", out / "uniformity.csv", out / "summary.json"]

    def summary(self) -> dict[str, Any]:
        """The verdict and the per-quantity p-values, JSON-ready."""
        return {
            "name": self.card.name,
            "verdict": self.verdict,
            "alpha": self.alpha,
            "n_simulations": int(self.dataset.sizes["simulation"]),
            "failed": len(self.failed),
            "compilations": self.compilations,
            "seconds": self.seconds,
            "workers": self.workers,
            "p_holm": {str(q): float(p) for q, p in self.tests["p_holm"].to_series().items()},
        }

    def __repr__(self) -> str:
        worst = float(self.tests["p_holm"].min())
        return (f"CalibrationResult({self.card.name!r}: {self.verdict}, N = "
                f"{self.dataset.sizes['simulation']}, min Holm p = {worst:.3g}, "
                f"{len(self.failed)} failed, {self.compilations} compilations, "
                f"{self.seconds:.1f} s on {self.workers} workers)")  # fmt: skip


def _nan(value) -> float:
    return float("nan") if value is None else float(value)


def _dataset(records: list[dict[str, Any]]) -> xr.Dataset:
    names = records[0]["quantities"]
    sims = [r["coords"]["simulation"] for r in records]
    per = {k: np.array([_nan(r.get(k)) for r in records])
           for k in ("n_draws", "step", "ess_bulk_min", "r_hat_max", "divergences",
                     "fit_seconds", "compile_seconds")}  # fmt: skip
    return xr.Dataset(
        {
            "rank": (("simulation", "quantity"), np.array([r["ranks"] for r in records])),
            "pit": (("simulation", "quantity"), np.array([r["pit"] for r in records], float)),
            "true": (
                ("simulation", "quantity"),
                np.array([[_nan(x) for x in r["true"]] for r in records]),
            ),
            "w_true": (("simulation", "feature"), np.array([r["w_true"] for r in records])),
            "compiled": ("simulation", np.array([bool(r.get("compiled")) for r in records])),
            **{k: ("simulation", v) for k, v in per.items()},
        },
        coords={"simulation": sims, "quantity": names},
    )
