"""The study: many fits of one shape, from one card, on dask.distributed.

* :mod:`~pm_birl.experiments.study.card`: :class:`Study` (axes, fixed settings, methods)
  and :func:`load_study` (a TOML card);
* :mod:`~pm_birl.experiments.study.tasks`: the tasks (the axes' product times the
  replicates), their seeds and their data;
* :mod:`~pm_birl.experiments.study.worker`: one task on a worker, compiled once per shape;
* :mod:`~pm_birl.experiments.study.store`: the study's directory, one file per task;
* :mod:`~pm_birl.experiments.study.engine`: :func:`run_study` on a dask cluster;
* :mod:`~pm_birl.experiments.study.results`: :class:`StudyResult` (an xarray Dataset over
  the axes, a tidy table) and :func:`load_results`;
* :mod:`~pm_birl.experiments.study.figures`: the survey's figures and tables.
"""

from pm_birl.experiments.study.card import METHOD_PRESETS, Study, load_study
from pm_birl.experiments.study.engine import run_study
from pm_birl.experiments.study.results import StudyResult, load_results

__all__ = ["METHOD_PRESETS", "Study", "StudyResult", "load_results", "load_study", "run_study"]
