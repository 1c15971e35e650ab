"""One module per likelihood: the Boltzmann-action likelihood of original BIRL
(:mod:`~pm_birl.likelihoods.boltzmann`), the Bradley--Terry preference likelihood of B-REX
(:mod:`~pm_birl.likelihoods.preferences`) and the trajectory-sample likelihood of
controller-graph BIRL (:mod:`~pm_birl.likelihoods.trajectory`)."""

from pm_birl.likelihoods.boltzmann import boltzmann_model, world_data
from pm_birl.likelihoods.preferences import preference_model
from pm_birl.likelihoods.trajectory import trajectory_model

__all__ = ["boltzmann_model", "preference_model", "trajectory_model", "world_data"]
