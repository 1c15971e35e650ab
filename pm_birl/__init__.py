"""pm_birl: Bayesian inverse reinforcement learning on controller graphs, as PyMC models.

Build a world (:class:`GridWorld`, :class:`ControllerGraph`), bring or draw
demonstrations (:func:`demonstrate`), build a model (:func:`boltzmann_model`) and sample
it with ``pm.sample()``; check it with :func:`diagnose` and :mod:`pm_birl.metrics`.
"""

from pm_birl import cards, experiments, metrics, planning, plotting
from pm_birl.demonstrations import Demonstrations, demonstrate
from pm_birl.diagnostics import Diagnosis, diagnose
from pm_birl.errors import DemonstrationError, ParameterError, PMBirlError, WorldError
from pm_birl.likelihoods import boltzmann_model
from pm_birl.mdp import CompiledMDP
from pm_birl.planning import optimal_policy, optimal_q
from pm_birl.worlds import ControllerGraph, GridWorld

__version__ = "0.1.0"

__all__ = [
    "CompiledMDP",
    "ControllerGraph",
    "DemonstrationError",
    "Demonstrations",
    "Diagnosis",
    "GridWorld",
    "ParameterError",
    "PMBirlError",
    "WorldError",
    "boltzmann_model",
    "cards",
    "demonstrate",
    "diagnose",
    "experiments",
    "metrics",
    "optimal_policy",
    "optimal_q",
    "planning",
    "plotting",
]
