"""``pm_birl.calibration``: simulation-based calibration (SBC) of pm_birl's models.

The public face of :mod:`pm_birl.experiments.calibration`: a calibration card
(:class:`Calibration`, :func:`load_calibration`), :func:`run_calibration` on the study's
dask engine, the :class:`CalibrationResult` (xarray, uniformity tests, verdict) and its
figures (:func:`rank_histograms`, :func:`ecdf_differences`). See ``docs/calibration.md``.

Examples
--------
>>> from pm_birl.calibration import Calibration
>>> Calibration(likelihood="preference", simulations=30).variant
'none'
"""

from pm_birl.experiments.calibration.card import VARIANTS, Calibration, load_calibration
from pm_birl.experiments.calibration.figures import ecdf_differences, rank_histograms
from pm_birl.experiments.calibration.runner import run_calibration
from pm_birl.experiments.calibration.uniformity import CalibrationResult, uniformity

__all__ = [
    "VARIANTS",
    "Calibration",
    "CalibrationResult",
    "ecdf_differences",
    "load_calibration",
    "rank_histograms",
    "run_calibration",
    "uniformity",
]
