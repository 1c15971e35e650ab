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
* :mod:`~pm_birl.experiments.cards`: model cards (TOML) that describe an experiment;
* :mod:`~pm_birl.experiments.closed_loop`: :func:`run_closed_loop` (a policy among moving
  people on a timed graph, replanning at each decision) and
  :func:`closed_loop_demonstrations`;
* :mod:`~pm_birl.experiments.crowd_metrics`: :func:`closed_loop_metrics` of a run and
  :func:`closed_loop_summary` (median and 90% interval over runs and posterior draws);
* :mod:`~pm_birl.experiments.airport`: :class:`AirportExperiment` and
  :func:`run_airport_experiment` (the five behaviours learned in the moving busy airport,
  their posterior draws' policies run closed-loop), :class:`AirportResult`;
* :mod:`~pm_birl.experiments.costmap`: :func:`costmap` (the learned cost over a scene,
  posterior mean and an upper quantile) and the ROS map files (:func:`write_ros_map`,
  :func:`read_ros_map`).
"""

from pm_birl.experiments.airport import AirportExperiment, AirportResult, run_airport_experiment
from pm_birl.experiments.closed_loop import (
    ClosedLoopRun,
    closed_loop_demonstrations,
    run_closed_loop,
)
from pm_birl.experiments.costmap import costmap, read_ros_map, write_ros_map
from pm_birl.experiments.crowd_metrics import closed_loop_metrics, closed_loop_summary
from pm_birl.experiments.gridworld import ExperimentResult, GridworldExperiment, run_experiment
from pm_birl.experiments.navigation import (
    NavigationExperiment,
    NavigationResult,
    run_navigation_experiment,
)

__all__ = [
    "AirportExperiment",
    "AirportResult",
    "ClosedLoopRun",
    "ExperimentResult",
    "GridworldExperiment",
    "NavigationExperiment",
    "NavigationResult",
    "closed_loop_demonstrations",
    "closed_loop_metrics",
    "closed_loop_summary",
    "costmap",
    "read_ros_map",
    "write_ros_map",
    "run_airport_experiment",
    "run_closed_loop",
    "run_experiment",
    "run_navigation_experiment",
]
