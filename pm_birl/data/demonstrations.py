"""Demonstrations: state-action pairs, grouped in trajectories, and a simulator that draws them.

A demonstration is a pair ``(s, a)``: the expert took action slot ``a`` in state ``s``.
Pairs carry a trajectory id; pairs drawn by state coverage are each their own trajectory.
"""

from __future__ import annotations

import numbers
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import xarray as xr

from pm_birl._validation import as_index_array, check_fraction, check_positive
from pm_birl.errors import DemonstrationError, ParameterError
from pm_birl.mdp import CompiledMDP
from pm_birl.planning import as_mdp, boltzmann_policy, optimal_q

__all__ = ["Demonstrations", "demonstrate"]

_INT_MAX = np.iinfo(np.int64).max


@dataclass(frozen=True, eq=False)
class Demonstrations:
    """Demonstrated state-action pairs.

    Parameters
    ----------
    states : array_like of int, shape (N,)
        ``states[i]`` is the state of pair ``i``.
    actions : array_like of int, shape (N,)
        ``actions[i]`` is the action slot taken in ``states[i]``.
    trajectory : array_like of int, shape (N,), optional
        Trajectory id of each pair; ``0, 1, ..., N-1`` (every pair on its own) by default.

    Raises
    ------
    DemonstrationError
        If there are no pairs, an index is negative or not an integer, or the lengths differ.

    Notes
    -----
    Use :meth:`check` (the model builders call it) to validate the pairs against a world:
    states and actions in range, every action available in its state, no pair in a
    terminal state.
    """

    states: np.ndarray
    actions: np.ndarray
    trajectory: np.ndarray | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        states = as_index_array(
            "states", self.states, upper=_INT_MAX, error=DemonstrationError, what="state"
        )
        actions = as_index_array(
            "actions", self.actions, upper=_INT_MAX, error=DemonstrationError, what="action"
        )
        if states.size == 0:
            raise DemonstrationError(
                "demonstrations are empty: give at least one (state, action) pair"
            )
        if actions.shape != states.shape:
            raise DemonstrationError(
                f"`actions` has {actions.shape[0]} entries but `states` has {states.shape[0]}: "
                "one action per demonstrated state is expected"
            )
        if self.trajectory is None:
            traj = np.arange(states.shape[0], dtype=np.int64)
        else:
            traj = as_index_array(
                "trajectory", self.trajectory, upper=_INT_MAX, error=DemonstrationError, what="id"
            )
            if traj.shape != states.shape:
                raise DemonstrationError(
                    f"`trajectory` has {traj.shape[0]} entries but `states` has {states.shape[0]}"
                )
        for name, arr in (("states", states), ("actions", actions), ("trajectory", traj)):
            arr = np.array(arr, dtype=np.int64)
            arr.setflags(write=False)
            set_(self, name, arr)

    @classmethod
    def from_trajectories(
        cls, trajectories: Iterable[Sequence[tuple[int, int]]]
    ) -> Demonstrations:
        """Build from a sequence of trajectories, each a sequence of ``(state, action)`` pairs."""
        states, actions, ids = [], [], []
        for i, traj in enumerate(trajectories):
            pairs = list(traj)
            for pair in pairs:
                if len(pair) != 2:
                    raise DemonstrationError(
                        f"trajectory {i} holds {pair!r}; each step must be a (state, action) pair"
                    )
            states.extend(p[0] for p in pairs)
            actions.extend(p[1] for p in pairs)
            ids.extend([i] * len(pairs))
        return cls(np.array(states, dtype=object if states else np.int64),
                   np.array(actions, dtype=object if actions else np.int64),
                   np.array(ids, dtype=np.int64))  # fmt: skip

    def __len__(self) -> int:
        return int(self.states.shape[0])

    @property
    def n_trajectories(self) -> int:
        """Number of distinct trajectory ids."""
        return int(np.unique(self.trajectory).size)

    def check(self, world) -> Demonstrations:
        """Validate the pairs against ``world`` (a world or CompiledMDP) and return ``self``."""
        mdp: CompiledMDP = as_mdp(world)
        S, A = mdp.n_states, mdp.n_actions
        bad = self.states >= S
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise DemonstrationError(
                f"`states`[{i}] = {int(self.states[i])} is out of range: "
                f"the world has {S} states (0 <= s < {S})"
            )
        bad = self.actions >= A
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise DemonstrationError(
                f"`actions`[{i}] = {int(self.actions[i])} is out of range: "
                f"the world has {A} action slots (0 <= a < {A})"
            )
        term = mdp.terminal[self.states]
        if term.any():
            i = int(np.flatnonzero(term)[0])
            raise DemonstrationError(
                f"pair {i} demonstrates an action in terminal state {int(self.states[i])}, "
                "where the episode has ended"
            )
        avail = mdp.action_mask[self.states, self.actions]
        if not avail.all():
            i = int(np.flatnonzero(~avail)[0])
            raise DemonstrationError(
                f"pair {i}: action {int(self.actions[i])} is not available in state "
                f"{int(self.states[i])} "
                f"(available: {np.flatnonzero(mdp.action_mask[self.states[i]]).tolist()})"
            )
        return self

    @property
    def trajectory_ids(self) -> np.ndarray:
        """The distinct trajectory ids, increasing, int64 of shape ``(n_trajectories,)``."""
        return np.unique(self.trajectory)

    def split(self) -> list[np.ndarray]:
        """The trajectories, one array per id, in increasing id order.

        Returns
        -------
        list of ndarray of int64, each of shape (T_i, 2)
            Element ``i`` belongs to trajectory id ``trajectory_ids[i]``; its row ``t`` is
            the ``(state, action)`` of step ``t``, steps in the order the pairs are stored.
        """
        pairs = np.stack([self.states, self.actions], axis=1)
        order = np.argsort(self.trajectory, kind="stable")
        ids, starts = np.unique(self.trajectory[order], return_index=True)
        return [np.ascontiguousarray(chunk) for chunk in np.split(pairs[order], starts[1:])]

    def feature_counts(self, world, *, discount: float | None = None) -> np.ndarray:
        """Feature counts of each trajectory, ``Phi[i, k] = sum_t discount**t phi_k(s_t, a_t)``.

        Parameters
        ----------
        world : world or CompiledMDP
            The pairs are validated against it first (:meth:`check`).
        discount : float, optional
            Weight ``discount**t`` of step ``t`` (``t = 0`` the first step of its
            trajectory), in ``(0, 1]``; ``None`` (the default) sums the features
            undiscounted, as B-REX does.

        Returns
        -------
        ndarray of float64, shape (n_trajectories, K)
            Row ``i`` belongs to trajectory id ``trajectory_ids[i]`` (the order of
            :meth:`split`); column ``k`` to ``world``'s feature ``k``.

        Raises
        ------
        DemonstrationError
            If a pair does not fit ``world`` (see :meth:`check`).
        ParameterError
            If ``discount`` is not a number in ``(0, 1]``.
        """
        mdp = as_mdp(world)
        gamma = _count_discount(discount)
        self.check(mdp)
        order = np.argsort(self.trajectory, kind="stable")
        traj = self.trajectory[order]
        ids, first, inverse = np.unique(traj, return_index=True, return_inverse=True)
        step = np.arange(traj.shape[0]) - first[inverse]
        phi = mdp.features[self.states[order], self.actions[order]]  # (N, K)
        if gamma != 1.0:
            phi = phi * (gamma ** step.astype(np.float64))[:, None]
        counts = np.zeros((ids.shape[0], mdp.n_features))
        np.add.at(counts, inverse, phi)
        return counts

    def to_xarray(self) -> xr.Dataset:
        """The pairs as a Dataset with dim ``"demo"`` and variables state, action, trajectory."""
        return xr.Dataset(
            {
                "state": ("demo", self.states),
                "action": ("demo", self.actions),
                "trajectory": ("demo", self.trajectory),
            },
            coords={"demo": np.arange(len(self))},
        )

    def __repr__(self) -> str:
        return (
            f"Demonstrations(n_pairs={len(self)}, n_trajectories={self.n_trajectories}, "
            f"n_states_visited={np.unique(self.states).size})"
        )


def _count_discount(discount) -> float:
    """``discount`` of :meth:`Demonstrations.feature_counts` as a float in ``(0, 1]``."""
    if discount is None:
        return 1.0
    if isinstance(discount, bool) or not isinstance(discount, numbers.Real):
        raise ParameterError(f"`discount` must be None or a number in (0, 1], got {discount!r}")
    d = float(discount)
    if not (0.0 < d <= 1.0):
        raise ParameterError(f"`discount` must be None or lie in (0, 1], got {discount!r}")
    return d


def _choose_action(rng: np.random.Generator, Q_row, mask_row, beta) -> int:
    if beta is None:
        q = np.where(mask_row, Q_row, -np.inf)
        return int(np.argmax(q))
    p = boltzmann_policy(Q_row[None, :], beta, mask_row[None, :])[0]
    return int(rng.choice(p.shape[0], p=p))


def demonstrate(
    world,
    w,
    *,
    coverage: float | None = None,
    beta: float | None = None,
    n_trajectories: int | None = None,
    horizon: int | None = None,
    rng: np.random.Generator | int | None = None,
) -> Demonstrations:
    """Draw demonstrations from the optimal (``beta=None``) or Boltzmann policy of ``w``.

    Two designs:

    * **state coverage** (default): a random ``coverage`` fraction of the non-terminal
      states (at least one), each with one demonstrated action; the survey's 25/50/75/100%
      coverage;
    * **trajectories** (``n_trajectories`` given): rollouts of ``horizon`` steps from
      start states drawn uniformly from the world's ``start_states``, through the world's
      stochastic transitions, ending early at terminal states.

    Parameters
    ----------
    world : world or CompiledMDP
    w : array_like, shape (K,)
        True reward weights.
    coverage : float, optional
        Fraction of non-terminal states that carry a demonstrated action, in ``(0, 1]``;
        1.0 (every non-terminal state) by default. Not allowed with ``n_trajectories``.
    beta : float, optional
        Rationality of a Boltzmann expert, ``P(a | s) ∝ exp(beta Q*(s, a))``; ``None`` for
        the optimal (greedy) expert.
    n_trajectories : int, optional
        Number of rollouts; selects the trajectory design.
    horizon : int, optional
        Steps per rollout (required with ``n_trajectories``).
    rng : Generator or int, optional

    Returns
    -------
    Demonstrations
    """
    mdp = as_mdp(world)
    rng = np.random.default_rng(rng)
    if coverage is not None:
        coverage = check_fraction("coverage", coverage)
    if beta is not None:
        beta = check_positive("beta", beta)
    Q = optimal_q(mdp, w)
    live = np.flatnonzero(~mdp.terminal)
    if n_trajectories is None:
        if horizon is not None:
            raise ParameterError("`horizon` applies to trajectories: give `n_trajectories` too")
        n = max(1, int(round((1.0 if coverage is None else coverage) * live.size)))
        states = np.sort(rng.choice(live, size=n, replace=False))
        actions = np.array([_choose_action(rng, Q[s], mdp.action_mask[s], beta) for s in states])
        return Demonstrations(states.astype(np.int64), actions.astype(np.int64))
    if coverage is not None:
        raise ParameterError(
            "`coverage` applies to state-coverage demonstrations; "
            "do not combine it with `n_trajectories`"
        )
    if (
        isinstance(n_trajectories, bool)
        or not isinstance(n_trajectories, (int, np.integer))
        or n_trajectories < 1
    ):
        raise ParameterError(f"`n_trajectories` must be an integer >= 1, got {n_trajectories!r}")
    if (
        horizon is None
        or isinstance(horizon, bool)
        or not isinstance(horizon, (int, np.integer))
        or horizon < 1
    ):
        raise ParameterError(
            f"`horizon` must be an integer >= 1 with `n_trajectories`, got {horizon!r}"
        )
    A = mdp.n_actions
    states, actions, ids = [], [], []
    for i in range(int(n_trajectories)):
        s = int(rng.choice(mdp.start_states))
        for _ in range(int(horizon)):
            if mdp.terminal[s]:
                break
            a = _choose_action(rng, Q[s], mdp.action_mask[s], beta)
            states.append(s)
            actions.append(a)
            ids.append(i)
            lo, hi = mdp.indptr[s * A + a], mdp.indptr[s * A + a + 1]
            s = int(rng.choice(mdp.indices[lo:hi], p=mdp.probs[lo:hi] / mdp.probs[lo:hi].sum()))
    if not states:
        raise DemonstrationError(
            "every rollout started in a terminal state: no pairs were demonstrated"
        )
    return Demonstrations(np.array(states, dtype=np.int64), np.array(actions, dtype=np.int64),
                          np.array(ids, dtype=np.int64))  # fmt: skip
