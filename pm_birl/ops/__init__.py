"""PyTensor Ops over the controller-graph planner."""

from pm_birl.ops.optimal_q import MDPTensors, OptimalQ, mdp_tensors, optimal_q, optimal_q_and_psi
from pm_birl.ops.policy_cache import cache_stats, clear_cache

__all__ = [
    "MDPTensors",
    "OptimalQ",
    "cache_stats",
    "clear_cache",
    "mdp_tensors",
    "optimal_q",
    "optimal_q_and_psi",
]
