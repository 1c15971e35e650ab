"""The data a model is fitted to, validated once against a world.

* :mod:`~pm_birl.data.validation`: the one validation of trajectories, start states and
  policies;
* :mod:`~pm_birl.data.demonstrations`: :class:`Demonstrations` (state-action pairs in
  trajectories) and :func:`check_trajectories`;
* :mod:`~pm_birl.data.rollouts`: the simulators :func:`demonstrate`, :func:`rollouts` and
  :func:`sample_trajectories`, all through the one rollout loop;
* :mod:`~pm_birl.data.preferences`: :class:`Preferences` (ranked pairs of trajectories) and
  :func:`rank_by_return`.
"""

from pm_birl.data.demonstrations import Demonstrations, check_trajectories
from pm_birl.data.preferences import Preferences, rank_by_return
from pm_birl.data.rollouts import demonstrate, rollouts, sample_trajectories

__all__ = [
    "Demonstrations",
    "Preferences",
    "check_trajectories",
    "demonstrate",
    "rank_by_return",
    "rollouts",
    "sample_trajectories",
]
