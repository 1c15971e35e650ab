"""Ways to fit a pm_birl model besides a plain ``pm.sample``, behind one entry point.

* :func:`~pm_birl.fitting.fit.fit`: NUTS, PolicyWalk, MAP, ADVI or AVRIL, always a
  :class:`~pm_birl.fitting.result.FitResult` (a DataTree and the diagnosis); it dispatches
  to the method bodies in :mod:`~pm_birl.fitting.mcmc`, :mod:`~pm_birl.fitting.map`,
  :mod:`~pm_birl.fitting.advi` and :mod:`~pm_birl.fitting.avril`;
* :class:`~pm_birl.fitting.policy_walk.PolicyWalk`: the grid-walk step method of
  Ramachandran & Amir (2007), its inner loop compiled;
* :func:`~pm_birl.fitting.avril.avril`: planner-free variational BIRL (Chan & van der
  Schaar 2021);
* :func:`~pm_birl.fitting.trajectory.fit_trajectory_birl`: the iterative
  trajectory-sample fit.
"""

from pm_birl.fitting.avril import avril
from pm_birl.fitting.fit import METHODS, FitResult, fit
from pm_birl.fitting.policy_walk import PolicyWalk
from pm_birl.fitting.trajectory import TrajectoryFit, fit_trajectory_birl

__all__ = [
    "METHODS",
    "FitResult",
    "PolicyWalk",
    "TrajectoryFit",
    "avril",
    "fit",
    "fit_trajectory_birl",
]
