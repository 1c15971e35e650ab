"""Pairwise preferences over trajectories (B-REX), and their ranking by true return.

A preference ``(i, j)`` says that trajectory ``j`` is preferred to trajectory ``i``. The
Bradley-Terry likelihood (:func:`pm_birl.likelihoods.preferences.preference_model`) needs
only each trajectory's feature counts

.. math:: \\Phi_\\tau = \\sum_{t} \\gamma^t \\, \\phi(s_t, a_t) \\in \\mathbb{R}^K

(undiscounted, ``gamma = 1``, by default), which :class:`Preferences` computes once.

* :func:`~pm_birl.data.rollouts.rollouts` (re-exported here) draws trajectories of mixed
  quality from reward weights (optimal, Boltzmann or epsilon-greedy) or from a given policy;
* :func:`rank_by_return` orders pairs of them by their true return ``w . Phi``.
"""

from __future__ import annotations

import logging

import numpy as np
import xarray as xr

from pm_birl._validation import as_index_array, check_weights, is_int
from pm_birl.data.demonstrations import Demonstrations, _count_discount
from pm_birl.data.rollouts import rollouts
from pm_birl.data.validation import as_step_lists, check_step_lists
from pm_birl.errors import DemonstrationError, ParameterError
from pm_birl.mdp import CompiledMDP
from pm_birl.planning import as_mdp

__all__ = ["Preferences", "rollouts", "rank_by_return", "TIE_RTOL"]

logger = logging.getLogger(__name__)

#: Two returns closer than ``TIE_RTOL * (1 + max |R|)`` are a tie in :func:`rank_by_return`.
TIE_RTOL = 1e-9


# --- trajectories -----------------------------------------------------------------------
def _valid_steps(mdp: CompiledMDP, trajectories) -> list[np.ndarray]:
    """``trajectories`` (Demonstrations or lists of steps) as ``(T_i, 2)`` int64 arrays,
    checked against ``mdp`` (once: Demonstrations already checked against it are not)."""
    if isinstance(trajectories, Demonstrations):
        trajs = trajectories.split()
        if trajectories._checked is not mdp:
            check_step_lists(mdp, trajs, trajectories.trajectory_ids)
            trajectories._mark_valid(mdp, edges=False)
        return trajs
    trajs = as_step_lists(trajectories)
    check_step_lists(mdp, trajs, np.arange(len(trajs), dtype=np.int64))
    return trajs


def _feature_counts(mdp: CompiledMDP, trajs: list[np.ndarray], gamma: float) -> np.ndarray:
    counts = np.empty((len(trajs), mdp.n_features))
    for i, traj in enumerate(trajs):
        phi = mdp.features[traj[:, 0], traj[:, 1]]  # (T, K)
        if gamma != 1.0:
            phi = phi * (gamma ** np.arange(traj.shape[0], dtype=np.float64))[:, None]
        counts[i] = phi.sum(axis=0)
    return counts


def _as_pairs(pairs, n_trajectories: int) -> np.ndarray:
    arr = np.asarray(pairs)
    if arr.size == 0:
        raise DemonstrationError(
            "`pairs` is empty: give at least one preference (i, j), 'trajectory j is "
            "preferred to trajectory i'"
        )
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise DemonstrationError(
            f"`pairs` must have shape (n_pairs, 2), rows (worse, better), got shape {arr.shape}"
        )
    flat = as_index_array(
        "pairs", arr.ravel(), upper=np.iinfo(np.int64).max, error=DemonstrationError,
        what="trajectory index",
    )  # fmt: skip
    flat = flat.reshape(-1, 2)
    bad = flat >= n_trajectories
    if bad.any():
        p, c = (int(x) for x in np.argwhere(bad)[0])
        raise DemonstrationError(
            f"`pairs`[{p}, {c}] = {int(flat[p, c])} refers to a missing trajectory: there are "
            f"{n_trajectories} trajectories (0 <= index < {n_trajectories})"
        )
    same = flat[:, 0] == flat[:, 1]
    if same.any():
        p = int(np.flatnonzero(same)[0])
        raise DemonstrationError(
            f"`pairs`[{p}] = ({int(flat[p, 0])}, {int(flat[p, 1])}) compares a trajectory with "
            "itself; a preference needs two different trajectories"
        )
    return np.ascontiguousarray(flat)


class Preferences:
    """Pairwise preferences ``(i, j)``, "trajectory ``j`` is preferred to ``i``".

    Parameters
    ----------
    world : world or CompiledMDP
        The trajectories are validated against it and their features read from it.
    trajectories : Demonstrations or sequence of sequences of (int, int)
        Either :class:`~pm_birl.Demonstrations` whose trajectory ids group the pairs
        (trajectory index ``i`` is the ``i``-th smallest id, the order of
        :meth:`Demonstrations.split`), or a list whose element ``i`` is the sequence of
        ``(state, action)`` steps of trajectory ``i``.
    pairs : array_like of int, shape (n_pairs, 2)
        Row ``p = (i, j)``: trajectory ``j`` is preferred to trajectory ``i`` (worse
        first, better second). Repeated and contradictory pairs are kept: they are
        repeated or noisy comparisons, which the Bradley-Terry likelihood handles.
    discount : float, optional
        Weight ``discount**t`` of step ``t`` in the feature counts, in ``(0, 1]``;
        ``None`` (default) for undiscounted sums, as in B-REX.

    Attributes
    ----------
    trajectories : tuple of ndarray of int64, each (T_i, 2)
        Read-only ``(state, action)`` steps of each trajectory.
    pairs : ndarray of int64, shape (n_pairs, 2)
        Read-only ``(worse, better)`` trajectory indices.
    feature_counts : ndarray of float64, shape (n_trajectories, K)
        ``Phi[i, k] = sum_t discount**t features[s_t, a_t, k]``, read-only.
    feature_names : tuple of str
    discount : float or None

    Raises
    ------
    DemonstrationError
        If there are no trajectories or no pairs; a trajectory is empty, has a state or
        action out of range, an action unavailable in its state or a step in a terminal
        state (the message names the trajectory and the step); a pair refers to a missing
        trajectory or compares a trajectory with itself.
    ParameterError
        If ``discount`` is not ``None`` or a number in ``(0, 1]``.
    """

    def __init__(self, world, trajectories, pairs, *, discount: float | None = None) -> None:
        mdp = as_mdp(world)
        gamma = _count_discount(discount)
        trajs = _valid_steps(mdp, trajectories)
        self._fill(mdp, trajs, _as_pairs(pairs, len(trajs)), gamma, discount)

    @classmethod
    def _of_valid(
        cls, mdp: CompiledMDP, trajs: list[np.ndarray], pairs: np.ndarray, discount
    ) -> Preferences:
        """Preferences of trajectories and pairs already checked against ``mdp``."""
        obj = cls.__new__(cls)
        obj._fill(mdp, trajs, pairs, _count_discount(discount), discount)
        return obj

    def _fill(self, mdp: CompiledMDP, trajs, pairs: np.ndarray, gamma: float, discount) -> None:
        counts = _feature_counts(mdp, trajs, gamma)
        trajs = [np.array(t, copy=True) for t in trajs]
        pairs = np.array(pairs, copy=True)
        for arr in (*trajs, pairs, counts):
            arr.setflags(write=False)
        self._trajectories = tuple(trajs)
        self._pairs = pairs
        self._counts = counts
        self._feature_names = tuple(mdp.feature_names)
        self._shape = (mdp.n_states, mdp.n_actions, mdp.n_features)
        self._discount = None if discount is None else gamma
        self._mdp = mdp  # checked against it already: check(mdp) returns at once

    # --- the data -----------------------------------------------------------------------
    @property
    def trajectories(self) -> tuple[np.ndarray, ...]:
        return self._trajectories

    @property
    def pairs(self) -> np.ndarray:
        return self._pairs

    @property
    def feature_counts(self) -> np.ndarray:
        return self._counts

    @property
    def feature_names(self) -> tuple[str, ...]:
        return self._feature_names

    @property
    def discount(self) -> float | None:
        return self._discount

    @property
    def n_trajectories(self) -> int:
        return len(self._trajectories)

    @property
    def n_pairs(self) -> int:
        return int(self._pairs.shape[0])

    def __len__(self) -> int:
        return self.n_pairs

    @property
    def worse(self) -> np.ndarray:
        """Index of the less preferred trajectory of each pair, shape ``(n_pairs,)``."""
        return self._pairs[:, 0]

    @property
    def better(self) -> np.ndarray:
        """Index of the preferred trajectory of each pair, shape ``(n_pairs,)``."""
        return self._pairs[:, 1]

    @property
    def phi_worse(self) -> np.ndarray:
        """Feature counts of the less preferred trajectories, shape ``(n_pairs, K)``."""
        return self._counts[self.worse]

    @property
    def phi_better(self) -> np.ndarray:
        """Feature counts of the preferred trajectories, shape ``(n_pairs, K)``."""
        return self._counts[self.better]

    def returns(self, w) -> np.ndarray:
        """Return ``R(tau_i) = w . Phi_i`` of each trajectory, shape ``(n_trajectories,)``."""
        return self._counts @ check_weights("w", w, self._feature_names)

    def check(self, world) -> Preferences:
        """Check that ``world`` is the world of these preferences; return ``self``.

        The trajectories are validated against ``world`` and their feature counts
        recomputed from its features; a world of another shape, other feature names or
        other features at the visited pairs raises a :class:`DemonstrationError`. Against
        the compiled world the preferences were built on, it returns at once.
        """
        mdp = as_mdp(world)
        if mdp is self._mdp:
            return self
        shape = (mdp.n_states, mdp.n_actions, mdp.n_features)
        if shape != self._shape or tuple(mdp.feature_names) != self._feature_names:
            raise DemonstrationError(
                f"`preferences` were built on a world with (S, A, K) = {self._shape} and "
                f"features {list(self._feature_names)}, but this world has (S, A, K) = "
                f"{shape} and features {list(mdp.feature_names)}"
            )
        ids = np.arange(self.n_trajectories)
        try:
            check_step_lists(mdp, list(self._trajectories), ids)
        except DemonstrationError as exc:
            raise DemonstrationError(f"`preferences` do not fit this world: {exc}") from exc
        gamma = 1.0 if self._discount is None else self._discount
        again = _feature_counts(mdp, list(self._trajectories), gamma)
        if not np.array_equal(again, self._counts):
            i = int(np.flatnonzero((again != self._counts).any(axis=1))[0])
            raise DemonstrationError(
                f"`preferences` do not match this world: trajectory {i} has feature counts "
                f"{self._counts[i].tolist()} in the world the preferences were built on, "
                f"{again[i].tolist()} in this one"
            )
        return self

    def to_xarray(self) -> xr.Dataset:
        """The preferences as a Dataset.

        Dims ``trajectory``, ``pair`` and ``feature`` (coords: the feature names);
        variables ``feature_counts`` (trajectory, feature), ``length`` (trajectory),
        ``worse`` and ``better`` (pair, trajectory indices).
        """
        return xr.Dataset(
            {
                "feature_counts": (("trajectory", "feature"), self._counts),
                "length": ("trajectory", np.array([t.shape[0] for t in self._trajectories])),
                "worse": ("pair", self.worse),
                "better": ("pair", self.better),
            },
            coords={
                "trajectory": np.arange(self.n_trajectories),
                "pair": np.arange(self.n_pairs),
                "feature": list(self._feature_names),
            },
            attrs={"discount": "none" if self._discount is None else self._discount},
        )

    def __repr__(self) -> str:
        lengths = [t.shape[0] for t in self._trajectories]
        disc = "None" if self._discount is None else f"{self._discount:g}"
        return (
            f"Preferences(n_pairs={self.n_pairs}, n_trajectories={self.n_trajectories}, "
            f"steps={min(lengths)}..{max(lengths)}, n_features={len(self._feature_names)}, "
            f"discount={disc})"
        )


def rank_by_return(
    trajectories,
    w,
    world,
    *,
    n_pairs: int | None = None,
    discount: float | None = None,
    rng: np.random.Generator | int | None = None,
) -> Preferences:
    """Preferences between trajectories ordered by their true return ``w · Phi``.

    Parameters
    ----------
    trajectories : Demonstrations or sequence of sequences of (int, int)
        As in :class:`Preferences`.
    w : array_like, shape (K,)
        True reward weights.
    world : world or CompiledMDP
    n_pairs : int, optional
        Keep a random sample (without replacement) of this many of the strictly ordered
        pairs; all of them by default.
    discount : float, optional
        Discount of the feature counts (and so of the returns), as in :class:`Preferences`.
    rng : Generator or int, optional
        Used only to sample ``n_pairs``.

    Returns
    -------
    Preferences
        One pair ``(i, j)`` per unordered pair of trajectories ``i != j`` whose returns
        differ, the lower return first: ``R_i < R_j``. Pairs are in increasing order of
        ``(min(i, j), max(i, j))``.

    Notes
    -----
    **Ties.** A tie is not a strict preference, so two trajectories whose returns differ by
    at most ``TIE_RTOL * (1 + max |R|)`` give no pair. The number of ties excluded is
    logged (``logging.INFO`` on ``pm_birl.data.preferences``). If every pair ties, a
    :class:`DemonstrationError` is raised: there is nothing to learn from.

    Raises
    ------
    DemonstrationError
        For bad trajectories (see :class:`Preferences`), fewer than two trajectories, or
        when every pair ties.
    ParameterError
        For bad weights or ``discount``, or an ``n_pairs`` that is not an integer in
        ``[1, number of strictly ordered pairs]``.
    """
    mdp = as_mdp(world)
    gamma = _count_discount(discount)
    trajs = _valid_steps(mdp, trajectories)
    if len(trajs) < 2:
        raise DemonstrationError(
            f"`trajectories` holds {len(trajs)} trajectory; ranking needs at least two"
        )
    w = check_weights("w", w, mdp.feature_names)
    R = _feature_counts(mdp, trajs, gamma) @ w
    i, j = np.triu_indices(len(trajs), k=1)
    tol = TIE_RTOL * (1.0 + float(np.max(np.abs(R))))
    strict = np.abs(R[i] - R[j]) > tol
    n_ties = int((~strict).sum())
    if not strict.any():
        raise DemonstrationError(
            f"every one of the {i.size} pairs of trajectories ties in return (within {tol:.3g}):"
            " no strict preference can be formed"
        )
    if n_ties:
        logger.info(
            "rank_by_return: %d of %d pairs tie in return (within %.3g) and were excluded",
            n_ties, i.size, tol,
        )  # fmt: skip
    i, j = i[strict], j[strict]
    worse = np.where(R[i] < R[j], i, j)
    better = np.where(R[i] < R[j], j, i)
    if n_pairs is not None:
        if not is_int(n_pairs) or not 1 <= n_pairs <= worse.size:
            raise ParameterError(
                f"`n_pairs` must be an integer in [1, {worse.size}] (the strictly ordered "
                f"pairs; {n_ties} tied pairs are excluded), got {n_pairs!r}"
            )
        keep = np.sort(np.random.default_rng(rng).choice(worse.size, size=n_pairs, replace=False))
        worse, better = worse[keep], better[keep]
    return Preferences._of_valid(mdp, trajs, np.stack([worse, better], axis=1), discount)
