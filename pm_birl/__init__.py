"""pm_birl: Bayesian inverse reinforcement learning on controller graphs, as PyMC models.

Build a world (:class:`GridWorld`, :class:`ControllerGraph`, or a robot-navigation scene's
controller graph from :func:`build_navigation_graph`), bring or draw demonstrations
(:func:`demonstrate`) or preferences (:func:`rollouts`, :func:`rank_by_return`), build a
model (:func:`boltzmann_model`, :func:`preference_model`, :func:`trajectory_model`) and fit
it with ``pm.sample()`` or :func:`fit` (NUTS, :class:`PolicyWalk`, MAP, ADVI, :func:`avril`);
the iterative trajectory-sample fit is :func:`fit_trajectory_birl`. Check the fit with
:func:`diagnose` and :mod:`pm_birl.metrics`.
"""

from pm_birl import cards, experiments, metrics, planning, plotting
from pm_birl.demonstrations import Demonstrations, demonstrate
from pm_birl.diagnostics import Diagnosis, diagnose
from pm_birl.errors import DemonstrationError, ParameterError, PMBirlError, WorldError
from pm_birl.fitting.avril import avril
from pm_birl.fitting.fit import FitResult, fit
from pm_birl.fitting.policy_walk import PolicyWalk
from pm_birl.fitting.trajectory import TrajectoryFit, fit_trajectory_birl
from pm_birl.likelihoods import boltzmann_model, preference_model, trajectory_model
from pm_birl.mdp import CompiledMDP
from pm_birl.planning import optimal_policy, optimal_q
from pm_birl.preferences import Preferences, rank_by_return, rollouts
from pm_birl.worlds import ControllerGraph, GridWorld
from pm_birl.worlds.navigation import NavigationGraph, Scene, build_navigation_graph

__version__ = "0.1.0"

__all__ = [
    "CompiledMDP",
    "ControllerGraph",
    "DemonstrationError",
    "Demonstrations",
    "Diagnosis",
    "FitResult",
    "GridWorld",
    "NavigationGraph",
    "ParameterError",
    "PMBirlError",
    "PolicyWalk",
    "Preferences",
    "Scene",
    "TrajectoryFit",
    "WorldError",
    "avril",
    "boltzmann_model",
    "build_navigation_graph",
    "cards",
    "demonstrate",
    "diagnose",
    "experiments",
    "fit",
    "fit_trajectory_birl",
    "metrics",
    "optimal_policy",
    "optimal_q",
    "planning",
    "plotting",
    "preference_model",
    "rank_by_return",
    "rollouts",
    "trajectory_model",
]
