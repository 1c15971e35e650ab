"""The one rollout loop: episodes of a stochastic policy through a compiled MDP's transitions.

Every entry point that draws trajectories -- :func:`pm_birl.demonstrate` (trajectory
design), :func:`pm_birl.rollouts`, the iterative trajectory fit and
:meth:`NavigationGraph.rollout <pm_birl.worlds.navigation.NavigationGraph.rollout>` -- calls
:func:`simulate`, so one seed and one policy give one trajectory whatever the entry point.

The loop is an inner layer: it takes valid arrays (an :class:`~pm_birl.mdp.MDPArrays` of a
validated :class:`~pm_birl.mdp.CompiledMDP`, a policy whose live rows sum to one over the
available actions, non-terminal start states) and checks nothing; the public functions
validate their inputs once, before calling it.

Random numbers
--------------
For trajectory ``i`` the generator is consumed in this order, and in no other way:

1. ``rng.integers(len(starts))`` picks the start state;
2. at each step from a non-terminal state ``s``, ``rng.random()`` picks the action by
   inverting the cumulative policy row ``cumsum(policy[s])``, then ``rng.random()`` picks
   the successor by inverting the cumulative transition row ``cumsum(P[s, a, :])``.

A step from a terminal state ends the episode without a draw.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pm_birl.mdp import MDPArrays

__all__ = ["Rollout", "simulate"]


class Rollout(NamedTuple):
    """What :func:`simulate` returns.

    Attributes
    ----------
    states : ndarray of int64, shape (N,)
        ``states[n]`` is the state of step ``n`` (steps of all trajectories, in order).
    actions : ndarray of int64, shape (N,)
        ``actions[n]`` is the action slot taken in ``states[n]``.
    trajectory : ndarray of int64, shape (N,)
        Trajectory id of each step, ``first_id, first_id + 1, ...``.
    last_states : ndarray of int64, shape (n_trajectories,)
        The state each trajectory ended in (terminal, or where its horizon ran out), whose
        action was not drawn; ``last_states[i]`` belongs to trajectory id ``first_id + i``.
    """

    states: np.ndarray
    actions: np.ndarray
    trajectory: np.ndarray
    last_states: np.ndarray


def simulate(
    arrays: MDPArrays,
    policies: np.ndarray,
    starts: np.ndarray,
    *,
    n_trajectories: int,
    horizon: int,
    rng: np.random.Generator,
    first_id: int = 0,
) -> Rollout:
    """Roll out ``n_trajectories`` episodes of at most ``horizon`` steps each.

    Parameters
    ----------
    arrays : MDPArrays
        The world, from :attr:`CompiledMDP.arrays <pm_birl.mdp.CompiledMDP.arrays>`.
    policies : ndarray of float64, shape (P, S, A)
        ``policies[p, s, a]`` is the probability of action slot ``a`` in state ``s`` under
        policy ``p``; each non-terminal row sums to one over the available actions.
        Trajectory ``i`` follows policy ``i % P`` (a mixture of experts of several
        rationalities). A deterministic policy ``pi[s]`` is the one-hot array
        ``policies[0, s, pi[s]] = 1``.
    starts : ndarray of int64, shape (n_starts,)
        Each trajectory starts from one of these, drawn uniformly (non-terminal states).
    n_trajectories : int
        Number of trajectories, >= 1.
    horizon : int
        Most steps per trajectory, >= 1; a trajectory ends early on arriving at a terminal
        state.
    rng : numpy.random.Generator
        The only source of randomness; see the module docstring for the order of draws.
    first_id : int, default 0
        Trajectory id of the first trajectory.

    Returns
    -------
    Rollout
    """
    indptr, indices, probs = arrays.indptr, arrays.indices, arrays.probs
    terminal = arrays.terminal
    A = policies.shape[2]
    cum = np.cumsum(policies, axis=2)
    n_policies = cum.shape[0]
    states: list[int] = []
    actions: list[int] = []
    ids: list[int] = []
    last = np.empty(n_trajectories, dtype=np.int64)
    for i in range(n_trajectories):
        c = cum[i % n_policies]
        s = int(starts[rng.integers(starts.size)])
        for _ in range(horizon):
            if terminal[s]:
                break
            row = c[s]
            a = min(int(np.searchsorted(row, rng.random() * row[-1], side="right")), A - 1)
            states.append(s)
            actions.append(a)
            ids.append(first_id + i)
            lo, hi = indptr[s * A + a], indptr[s * A + a + 1]
            pc = np.cumsum(probs[lo:hi])
            j = min(int(np.searchsorted(pc, rng.random() * pc[-1], side="right")), hi - lo - 1)
            s = int(indices[lo + j])
        last[i] = s
    return Rollout(
        np.array(states, dtype=np.int64),
        np.array(actions, dtype=np.int64),
        np.array(ids, dtype=np.int64),
        last,
    )
