"""AVRIL (Chan & van der Schaar 2021): planner-free variational BIRL.

:mod:`~pm_birl.fitting.avril.terms` builds the temporal-difference terms,
:mod:`~pm_birl.fitting.avril.loss` the loss and its data, and
:mod:`~pm_birl.fitting.avril.fit` runs the optimiser and returns the draws.
"""

from pm_birl.fitting.avril.fit import REWARD_FORMS, avril
from pm_birl.fitting.avril.loss import avril_loss, loss_data
from pm_birl.fitting.avril.terms import TD_PAIRS, TDTerms, td_terms

__all__ = ["REWARD_FORMS", "TD_PAIRS", "TDTerms", "avril", "avril_loss", "loss_data", "td_terms"]
