"""Simulation-based calibration of pm_birl's likelihoods and samplers, on the study engine.

* :mod:`~pm_birl.experiments.calibration.card`: :class:`Calibration` and
  :func:`load_calibration` (a TOML card);
* :mod:`~pm_birl.experiments.calibration.simulate`: the simulations, their seeds, their
  design and the model's own simulator;
* :mod:`~pm_birl.experiments.calibration.ranks`: thinning to the ESS, ranks, PIT values;
* :mod:`~pm_birl.experiments.calibration.uniformity`: the chi-square and ECDF tests, the
  Holm verdict, :class:`CalibrationResult`;
* :mod:`~pm_birl.experiments.calibration.runner`: :func:`run_calibration` on dask;
* :mod:`~pm_birl.experiments.calibration.figures`: rank histograms, ECDF differences.

``docs/calibration.md`` says what is ranked and why.
"""

from pm_birl.experiments.calibration.card import VARIANTS, Calibration, load_calibration
from pm_birl.experiments.calibration.runner import run_calibration
from pm_birl.experiments.calibration.uniformity import CalibrationResult

__all__ = ["VARIANTS", "Calibration", "CalibrationResult", "load_calibration", "run_calibration"]
