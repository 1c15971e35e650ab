"""AVRIL (Chan & van der Schaar 2021): planner-free variational BIRL."""

from pm_birl.fitting.avril.fit import avril

__all__ = ["avril"]
