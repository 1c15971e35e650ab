"""Experiments on top of the package: one configuration, one seed, one result.

* :mod:`~pm_birl.experiments.schema`: the one schema (pydantic v2) of the configurations
  and of the model cards read from TOML tables;
* :mod:`~pm_birl.experiments.gridworld`: :class:`GridworldExperiment` and
  :func:`run_experiment`;
* :mod:`~pm_birl.experiments.navigation`: :class:`NavigationExperiment` and
  :func:`run_navigation_experiment`;
* :mod:`~pm_birl.experiments.results`: :class:`ExperimentResult` and
  :class:`NavigationResult`, their JSON-ready figures and PNGs;
* :mod:`~pm_birl.experiments.behaviours`: the navigation behaviours and their experts;
  :mod:`~pm_birl.experiments.behaviour_metrics`: the behaviour metrics and distances;
* :mod:`~pm_birl.experiments.cards`: model cards (TOML) that describe an experiment.
"""

from pm_birl.experiments.gridworld import ExperimentResult, GridworldExperiment, run_experiment
from pm_birl.experiments.navigation import (
    NavigationExperiment,
    NavigationResult,
    run_navigation_experiment,
)

__all__ = [
    "ExperimentResult",
    "GridworldExperiment",
    "NavigationExperiment",
    "NavigationResult",
    "run_experiment",
    "run_navigation_experiment",
]
