"""pm_birl: Bayesian inverse reinforcement learning on controller graphs, as PyMC models."""

from pm_birl import planning
from pm_birl.errors import DemonstrationError, ParameterError, PMBirlError, WorldError
from pm_birl.mdp import CompiledMDP
from pm_birl.planning import optimal_policy, optimal_q

__version__ = "0.1.0"

__all__ = [
    "CompiledMDP",
    "DemonstrationError",
    "ParameterError",
    "PMBirlError",
    "WorldError",
    "optimal_policy",
    "optimal_q",
    "planning",
]
