"""Pairwise preferences over trajectories (B-REX), and the simulators that make them.

A preference ``(i, j)`` says that trajectory ``j`` is preferred to trajectory ``i``. The
Bradley-Terry likelihood (:func:`pm_birl.likelihoods.preferences.preference_model`) needs
only each trajectory's feature counts

.. math:: \\Phi_\\tau = \\sum_{t} \\gamma^t \\, \\phi(s_t, a_t) \\in \\mathbb{R}^K

(undiscounted, ``gamma = 1``, by default), which :class:`Preferences` computes once.

* :func:`rollouts` draws trajectories of mixed quality from reward weights (optimal,
  Boltzmann or epsilon-greedy) or from a given policy;
* :func:`rank_by_return` orders pairs of them by their true return ``w . Phi``.
"""

from __future__ import annotations

import logging
import numbers
from collections.abc import Sequence

import numpy as np
import xarray as xr

from pm_birl._validation import as_finite_float_array, as_index_array, check_weights
from pm_birl.data.demonstrations import Demonstrations, _count_discount
from pm_birl.errors import DemonstrationError, ParameterError
from pm_birl.mdp import CompiledMDP
from pm_birl.planning import as_mdp, boltzmann_policy, optimal_q

__all__ = ["Preferences", "rollouts", "rank_by_return", "TIE_RTOL"]

logger = logging.getLogger(__name__)

#: Two returns closer than ``TIE_RTOL * (1 + max |R|)`` are a tie in :func:`rank_by_return`.
TIE_RTOL = 1e-9


# --- trajectories -----------------------------------------------------------------------
def _as_trajectories(trajectories) -> tuple[list[np.ndarray], np.ndarray]:
    """Trajectories as ``(T_i, 2)`` int64 arrays, and their ids (labels for messages)."""
    if isinstance(trajectories, Demonstrations):
        return trajectories.split(), trajectories.trajectory_ids
    if isinstance(trajectories, np.ndarray | str | bytes) or not isinstance(
        trajectories, Sequence
    ):
        raise DemonstrationError(
            "`trajectories` must be pm_birl.Demonstrations with trajectory ids, or a list of "
            f"sequences of (state, action) pairs, got {type(trajectories).__name__}"
        )
    out = []
    for i, traj in enumerate(trajectories):
        try:
            steps = list(traj)
        except TypeError as exc:
            raise DemonstrationError(
                f"trajectory {i} must be a sequence of (state, action) pairs, got {traj!r:.80}"
            ) from exc
        for t, pair in enumerate(steps):
            ok = (
                isinstance(pair, Sequence | np.ndarray)
                and len(pair) == 2
                and all(isinstance(v, numbers.Integral) and not isinstance(v, bool) for v in pair)
            )
            if not ok:
                raise DemonstrationError(
                    f"trajectory {i}, step {t} is {pair!r:.80}; each step must be a "
                    "(state, action) pair of integers"
                )
        out.append(np.array(steps, dtype=np.int64).reshape(len(steps), 2))
    return out, np.arange(len(out), dtype=np.int64)


def _check_trajectories(mdp: CompiledMDP, trajs: list[np.ndarray], ids: np.ndarray) -> None:
    """Raise a DemonstrationError naming the trajectory and step of the first bad pair."""
    if not trajs:
        raise DemonstrationError("`trajectories` is empty: give at least two trajectories")
    S, A = mdp.n_states, mdp.n_actions
    for traj, tid in zip(trajs, ids, strict=True):
        if traj.shape[0] == 0:
            raise DemonstrationError(
                f"trajectory {int(tid)} is empty: every trajectory needs at least one "
                "(state, action) step"
            )
        s, a = traj[:, 0], traj[:, 1]
        for bad, what, vals, n in (
            ((s < 0) | (s >= S), "state", s, S),
            ((a < 0) | (a >= A), "action", a, A),
        ):
            if bad.any():
                t = int(np.flatnonzero(bad)[0])
                raise DemonstrationError(
                    f"trajectory {int(tid)}, step {t}: {what} {int(vals[t])} is out of range "
                    f"(expected 0 <= {what} < {n})"
                )
        term = mdp.terminal[s]
        if term.any():
            t = int(np.flatnonzero(term)[0])
            raise DemonstrationError(
                f"trajectory {int(tid)}, step {t}: state {int(s[t])} is terminal, where the "
                "episode has ended; no action can be taken there"
            )
        avail = mdp.action_mask[s, a]
        if not avail.all():
            t = int(np.flatnonzero(~avail)[0])
            raise DemonstrationError(
                f"trajectory {int(tid)}, step {t}: action {int(a[t])} is not available in "
                f"state {int(s[t])} (available: "
                f"{np.flatnonzero(mdp.action_mask[s[t]]).tolist()})"
            )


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
        trajs, ids = _as_trajectories(trajectories)
        _check_trajectories(mdp, trajs, ids)
        pair_arr = _as_pairs(pairs, len(trajs))
        counts = _feature_counts(mdp, trajs, gamma)
        for arr in (*trajs, pair_arr, counts):
            arr.setflags(write=False)
        self._trajectories = tuple(trajs)
        self._pairs = pair_arr
        self._counts = counts
        self._feature_names = tuple(mdp.feature_names)
        self._shape = (mdp.n_states, mdp.n_actions, mdp.n_features)
        self._discount = None if discount is None else gamma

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
        other features at the visited pairs raises a :class:`DemonstrationError`.
        """
        mdp = as_mdp(world)
        shape = (mdp.n_states, mdp.n_actions, mdp.n_features)
        if shape != self._shape or tuple(mdp.feature_names) != self._feature_names:
            raise DemonstrationError(
                f"`preferences` were built on a world with (S, A, K) = {self._shape} and "
                f"features {list(self._feature_names)}, but this world has (S, A, K) = "
                f"{shape} and features {list(mdp.feature_names)}"
            )
        ids = np.arange(self.n_trajectories)
        try:
            _check_trajectories(mdp, list(self._trajectories), ids)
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


# --- simulators -------------------------------------------------------------------------
def _check_count(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ParameterError(f"`{name}` must be an integer >= 1, got {value!r}")
    return int(value)


def _levels(name: str, value, *, check) -> list:
    """A scalar or a non-empty sequence of quality parameters (``None`` entries allowed)."""
    if value is None or np.ndim(value) == 0:
        return [None if value is None else check(value)]
    items = list(value)
    if not items:
        raise ParameterError(f"`{name}` must be a number or a non-empty sequence, got []")
    return [None if v is None else check(v) for v in items]


def _check_beta(value) -> float:
    if isinstance(value, bool):
        raise ParameterError(f"`beta` must be a finite number > 0, got {value!r}")
    try:
        b = float(value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"`beta` must be a finite number > 0, got {value!r}") from exc
    if not (np.isfinite(b) and b > 0):
        raise ParameterError(f"`beta` must be a finite number > 0, got {value!r}")
    return b


def _check_epsilon(value) -> float:
    if isinstance(value, bool):
        raise ParameterError(f"`epsilon` must be a number in [0, 1], got {value!r}")
    try:
        e = float(value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"`epsilon` must be a number in [0, 1], got {value!r}") from exc
    if not (0.0 <= e <= 1.0):
        raise ParameterError(f"`epsilon` must be a number in [0, 1], got {value!r}")
    return e


def _given_policy(mdp: CompiledMDP, policy: np.ndarray) -> np.ndarray:
    """A deterministic ``(S,)`` or stochastic ``(S, A)`` policy as ``(S, A)`` probabilities."""
    S, A = mdp.n_states, mdp.n_actions
    live = ~mdp.terminal
    if policy.ndim == 1:
        if policy.shape[0] != S:
            raise ParameterError(
                f"an integer 1-D `policy_or_weights` is a deterministic policy and must have "
                f"shape (S,) = ({S},), got shape {policy.shape}; give reward weights as floats "
                f"of shape (K,) = ({mdp.n_features},)"
            )
        pi = as_index_array(
            "policy_or_weights", policy, upper=A, error=ParameterError, what="action"
        )
        bad = live & ~mdp.action_mask[np.arange(S), pi]
        if bad.any():
            s = int(np.flatnonzero(bad)[0])
            raise ParameterError(
                f"`policy_or_weights`[{s}] = {int(pi[s])} is not an available action in "
                f"state {s} (available: {np.flatnonzero(mdp.action_mask[s]).tolist()})"
            )
        probs = np.zeros((S, A))
        probs[np.arange(S), pi] = 1.0
        probs[~live] = 0.0
        return probs
    probs = as_finite_float_array("policy_or_weights", policy, ndim=2, error=ParameterError)
    if probs.shape != (S, A):
        raise ParameterError(
            f"a stochastic `policy_or_weights` must have shape (S, A) = {(S, A)}, "
            f"got {probs.shape}"
        )
    if (probs < 0).any():
        s, a = (int(x) for x in np.argwhere(probs < 0)[0])
        raise ParameterError(
            f"stochastic `policy_or_weights`[{s}, {a}] = {probs[s, a]} is negative"
        )
    off = (probs > 0) & ~mdp.action_mask & live[:, None]
    if off.any():
        s, a = (int(x) for x in np.argwhere(off)[0])
        raise ParameterError(
            f"stochastic `policy_or_weights`[{s}, {a}] = {probs[s, a]} puts mass on action "
            f"{a}, which is not available in state {s}"
        )
    sums = probs.sum(axis=1)
    bad = live & ~np.isclose(sums, 1.0, rtol=0.0, atol=1e-9)
    if bad.any():
        s = int(np.flatnonzero(bad)[0])
        raise ParameterError(
            f"stochastic `policy_or_weights`[{s}] sums to {float(sums[s])!r}, expected 1 "
            "(rows of non-terminal states are probabilities over the available actions)"
        )
    probs = probs.copy()
    probs[~live] = 0.0
    return probs


def _weight_policies(
    mdp: CompiledMDP, w: np.ndarray, betas: list, epsilons: list
) -> list[np.ndarray]:
    """The ``(S, A)`` action probabilities of each quality level of the weights ``w``."""
    Q = optimal_q(mdp, w)
    live = ~mdp.terminal
    q = np.where(mdp.action_mask, Q, -np.inf)
    greedy = np.zeros(Q.shape)
    greedy[np.arange(mdp.n_states), np.argmax(q, axis=1)] = 1.0
    greedy[~live] = 0.0
    m = mdp.action_mask.astype(np.float64)
    n = m.sum(axis=1, keepdims=True)
    uniform = np.divide(m, n, out=np.zeros_like(m), where=n > 0)
    uniform[~live] = 0.0
    out = []
    for b in betas:
        for e in epsilons:
            if b is not None:
                p = boltzmann_policy(np.where(live[:, None], Q, -np.inf), b, mdp.action_mask)
                p[~live] = 0.0
            elif e is not None:
                p = (1.0 - e) * greedy + e * uniform
            else:
                p = greedy
            out.append(p)
    return out


def rollouts(
    world,
    policy_or_weights,
    *,
    n_trajectories: int,
    horizon: int,
    beta=None,
    epsilon=None,
    start_states=None,
    rng: np.random.Generator | int | None = None,
) -> Demonstrations:
    """Roll out trajectories, of one quality or a mix, through the world's transitions.

    Each trajectory starts in a state drawn uniformly from ``start_states``, takes up to
    ``horizon`` steps, drawing the action from the acting policy and the next state from
    ``P[s, a, .]`` (the CSR row ``s * A + a``), and ends early on reaching a terminal state.

    Parameters
    ----------
    world : world or CompiledMDP
    policy_or_weights : array_like
        What acts:

        * **reward weights**, floats of shape ``(K,)``: the optimal policy of
          ``R = features @ w`` (greedy in ``Q*``, first best action on ties), or the
          Boltzmann policy ``pi(a | s) ∝ exp(beta Q*(s, a))`` when ``beta`` is given, or
          the epsilon-greedy policy (a uniformly random available action with probability
          ``epsilon``, else the greedy one) when ``epsilon`` is given;
        * **a deterministic policy**, integers of shape ``(S,)``, ``pi[s]`` the action slot;
        * **a stochastic policy**, floats of shape ``(S, A)``, rows over the available
          actions summing to 1 (rows of terminal states are ignored).

        A 1-D integer array is read as a policy, a 1-D float array as weights.
    n_trajectories : int
        Number of trajectories (>= 1).
    horizon : int
        Most steps per trajectory (>= 1).
    beta : float or sequence of (float or None), optional
        Rationality of a Boltzmann actor (weights only). A **sequence** gives a batch of
        mixed quality: trajectory ``i`` uses ``beta[i % len(beta)]``, and a ``None`` entry
        is the optimal actor. ``[None, 5.0, 1.0, 0.2]`` with ``n_trajectories=20`` gives
        five trajectories of each, interleaved.
    epsilon : float or sequence of (float or None), optional
        Exploration rate in ``[0, 1]`` of an epsilon-greedy actor (weights only);
        a sequence cycles as for ``beta`` (``epsilon=1`` acts uniformly at random).
        Not allowed together with ``beta``.
    start_states : array_like of int, optional
        Non-terminal states to start from; the world's ``start_states`` by default.
    rng : Generator or int, optional

    Returns
    -------
    Demonstrations
        Trajectory ids ``0 .. n_trajectories - 1``, every trajectory with at least one
        step; trajectory ``i`` was acted by quality level ``i % n_levels``.

    Raises
    ------
    ParameterError
        For bad counts, ``beta``, ``epsilon``, start states (out of range or terminal),
        weights of the wrong shape, a malformed policy, or ``beta`` / ``epsilon`` given with
        a policy or together.
    """
    mdp = as_mdp(world)
    n = _check_count("n_trajectories", n_trajectories)
    T = _check_count("horizon", horizon)
    rng = np.random.default_rng(rng)
    if beta is not None and epsilon is not None:
        raise ParameterError(
            "give `beta` (Boltzmann) or `epsilon` (epsilon-greedy), not both; for a mix of "
            "both kinds, concatenate two calls"
        )
    arr = np.asarray(policy_or_weights)
    is_weights = arr.ndim == 1 and not np.issubdtype(arr.dtype, np.integer)
    if arr.ndim == 1 and arr.dtype == object:
        raise ParameterError(
            "`policy_or_weights` must be a numeric array: weights (K,) floats, a policy (S,) "
            f"ints or (S, A) probabilities, got {policy_or_weights!r:.80}"
        )
    if is_weights:
        w = as_finite_float_array("policy_or_weights", arr, ndim=1, error=ParameterError)
        if w.shape[0] != mdp.n_features:
            raise ParameterError(
                f"reward weights `policy_or_weights` must have shape ({mdp.n_features},), one "
                f"per feature {list(mdp.feature_names)}, got shape {w.shape}"
            )
        betas = _levels("beta", beta, check=_check_beta)
        epsilons = _levels("epsilon", epsilon, check=_check_epsilon)
        policies = _weight_policies(mdp, w, betas, epsilons)
    else:
        if beta is not None or epsilon is not None:
            raise ParameterError(
                "`beta` and `epsilon` apply to reward weights; with a given policy leave them None"
            )
        if arr.ndim not in (1, 2):
            raise ParameterError(
                "`policy_or_weights` must be weights (K,), a policy (S,) or probabilities "
                f"(S, A), got shape {arr.shape}"
            )
        policies = [_given_policy(mdp, arr)]
    if start_states is None:
        starts = mdp.start_states
    else:
        starts = as_index_array(
            "start_states", start_states, upper=mdp.n_states, error=ParameterError, what="state"
        )
        if starts.size == 0:
            raise ParameterError("`start_states` must hold at least one state, got []")
    term = mdp.terminal[starts]
    if term.any():
        i = int(np.flatnonzero(term)[0])
        raise ParameterError(
            f"`start_states`[{i}] = {int(starts[i])} is terminal: a trajectory from it would "
            "have no step"
        )
    cum = [np.cumsum(p, axis=1) for p in policies]
    A = mdp.n_actions
    states, actions, ids = [], [], []
    for i in range(n):
        c = cum[i % len(cum)]
        s = int(starts[rng.integers(starts.size)])
        for _ in range(T):
            if mdp.terminal[s]:
                break
            row = c[s]
            a = int(np.searchsorted(row, rng.random() * row[-1], side="right"))
            states.append(s)
            actions.append(a)
            ids.append(i)
            lo, hi = mdp.indptr[s * A + a], mdp.indptr[s * A + a + 1]
            pc = np.cumsum(mdp.probs[lo:hi])
            j = min(int(np.searchsorted(pc, rng.random() * pc[-1], side="right")), hi - lo - 1)
            s = int(mdp.indices[lo + j])
    return Demonstrations(np.array(states, dtype=np.int64), np.array(actions, dtype=np.int64),
                          np.array(ids, dtype=np.int64))  # fmt: skip


def rank_by_return(
    trajectories,
    w,
    world,
    *,
    n_pairs: int | None = None,
    discount: float | None = None,
    rng: np.random.Generator | int | None = None,
) -> Preferences:
    """Preferences between trajectories ordered by their true return ``w . Phi``.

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
    trajs, ids = _as_trajectories(trajectories)
    _check_trajectories(mdp, trajs, ids)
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
        if (
            isinstance(n_pairs, bool)
            or not isinstance(n_pairs, numbers.Integral)
            or not 1 <= n_pairs <= worse.size
        ):
            raise ParameterError(
                f"`n_pairs` must be an integer in [1, {worse.size}] (the strictly ordered "
                f"pairs; {n_ties} tied pairs are excluded), got {n_pairs!r}"
            )
        keep = np.sort(np.random.default_rng(rng).choice(worse.size, size=n_pairs, replace=False))
        worse, better = worse[keep], better[keep]
    return Preferences(mdp, trajs, np.stack([worse, better], axis=1), discount=discount)
