"""One module per likelihood."""

from pm_birl.likelihoods.boltzmann import boltzmann_model, world_data

__all__ = ["boltzmann_model", "world_data"]
