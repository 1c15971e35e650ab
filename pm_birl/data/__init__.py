"""The data a model is fitted to, validated once against a world.

* :mod:`~pm_birl.data.demonstrations`: :class:`Demonstrations` (state-action pairs in
  trajectories) and :func:`demonstrate`;
* :mod:`~pm_birl.data.preferences`: :class:`Preferences` (ranked pairs of trajectories),
  :func:`rollouts` and :func:`rank_by_return`.
"""

from pm_birl.data.demonstrations import Demonstrations, demonstrate
from pm_birl.data.preferences import Preferences, rank_by_return, rollouts

__all__ = ["Demonstrations", "Preferences", "demonstrate", "rank_by_return", "rollouts"]
