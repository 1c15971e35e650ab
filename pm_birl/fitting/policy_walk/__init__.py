"""PolicyWalk (Ramachandran & Amir 2007) as a PyMC step method.

* :mod:`~pm_birl.fitting.policy_walk.step`: :class:`PolicyWalk`, the step method;
* :mod:`~pm_birl.fitting.policy_walk.kernels`: its compiled inner loop.
"""

from pm_birl.fitting.policy_walk.step import PolicyWalk, PolicyWalkState

__all__ = ["PolicyWalk", "PolicyWalkState"]
