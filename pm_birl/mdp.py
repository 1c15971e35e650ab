"""Compiled MDP arrays: the bottom layer that the planner and the Ops work on.

Every world (a controller graph, a grid) compiles to one :class:`CompiledMDP`. The
planner knows these arrays, never the worlds.

Index conventions
-----------------
``S`` states, ``A`` action slots per state, ``K`` features. State-action pair
``(s, a)`` is row ``r = s * A + a`` of a CSR matrix of shape ``(S * A, S)``:

* ``indptr[r] : indptr[r + 1]`` delimit the successors of row ``r``;
* ``indices[j]`` is a successor state ``s'`` and ``probs[j] = P[s, a, s']``.

``action_mask[s, a]`` is True when action slot ``a`` exists in state ``s`` (a vertex of a
controller graph has as many actions as outgoing controllers); the row of an unavailable
pair is empty. ``terminal[s]`` marks absorbing goal states: the episode ends on arrival,
so a terminal state has value 0 (a goal reward belongs on the edges into it) and its rows
are empty. Every other available row sums to one. The reward is linear in the features,
``R[s, a] = features[s, a, :] @ w``, and

.. math:: Q(s, a) = R(s, a) + \\gamma \\sum_{s'} P(s' \\mid s, a) \\max_{b} Q(s', b).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
import xarray as xr

from pm_birl._validation import as_finite_float_array, check_discount, check_magnitude
from pm_birl.errors import WorldError

__all__ = ["CompiledMDP", "MDPArrays", "ROW_SUM_TOL"]

#: Largest deviation from 1 allowed in the sum of a transition row.
ROW_SUM_TOL = 1e-9


class MDPArrays(NamedTuple):
    """The arrays of one :class:`CompiledMDP` in the one order every planner kernel takes.

    A numba kernel receives this tuple (numba types a NamedTuple of arrays as a record
    of arrays), so no kernel has its own positional order of world arrays.

    Attributes
    ----------
    indptr : ndarray of int64, shape (S * A + 1,)
    indices : ndarray of int64, shape (nnz,)
    probs : ndarray of float64, shape (nnz,)
    features : ndarray of float64, shape (S, A, K)
    action_mask : ndarray of bool, shape (S, A)
    terminal : ndarray of bool, shape (S,)
    discount : float
    """

    indptr: np.ndarray
    indices: np.ndarray
    probs: np.ndarray
    features: np.ndarray
    action_mask: np.ndarray
    terminal: np.ndarray
    discount: float


@dataclass(frozen=True, eq=False)
class CompiledMDP:
    """Planner arrays of one world, validated on construction.

    Parameters
    ----------
    indptr : ndarray of int64, shape (S * A + 1,)
        CSR row pointers of the transition matrix, row ``s * A + a``.
    indices : ndarray of int64, shape (nnz,)
        Successor states.
    probs : ndarray of float64, shape (nnz,)
        Transition probabilities ``P[s, a, s']``.
    features : ndarray of float64, shape (S, A, K)
        ``features[s, a, k]`` is feature ``k`` of taking action ``a`` in state ``s``.
    discount : float
        Discount factor in ``[0, 1)``.
    action_mask : ndarray of bool, shape (S, A), optional
        Available actions; all available by default.
    terminal : ndarray of bool, shape (S,), optional
        Absorbing goal states; none by default.
    feature_names : sequence of str, optional
        One name per feature; ``"f0", "f1", ...`` by default.
    start_states : ndarray of int64, optional
        States that episodes start from (used by metrics and trajectory sampling);
        every non-terminal state by default.

    Raises
    ------
    WorldError
        For any malformed array (see :mod:`pm_birl.errors`), a feature of magnitude above
        :data:`~pm_birl._validation.MAX_MAGNITUDE`, and a world whose every state is
        terminal.
    """

    indptr: np.ndarray
    indices: np.ndarray
    probs: np.ndarray
    features: np.ndarray
    discount: float
    action_mask: np.ndarray | None = None
    terminal: np.ndarray | None = None
    feature_names: Sequence[str] | None = None
    start_states: np.ndarray | None = None
    _csr: sp.csr_array | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        features = as_finite_float_array("features", self.features, ndim=3, error=WorldError)
        check_magnitude("features", features, error=WorldError)
        S, A, K = features.shape
        if S == 0 or A == 0 or K == 0:
            raise WorldError(
                f"`features` must have shape (S, A, K) with S, A, K >= 1, got {features.shape}"
            )
        set_(self, "features", features)
        set_(self, "discount", check_discount(self.discount, error=WorldError))

        mask = (
            np.ones((S, A), dtype=bool)
            if self.action_mask is None
            else np.asarray(self.action_mask)
        )
        if mask.shape != (S, A) or mask.dtype != bool:
            raise WorldError(
                f"`action_mask` must be a boolean array of shape (S, A) = {(S, A)}, "
                f"got {mask.dtype} array of shape {mask.shape}"
            )
        term = np.zeros(S, dtype=bool) if self.terminal is None else np.asarray(self.terminal)
        if term.shape != (S,) or term.dtype != bool:
            raise WorldError(
                f"`terminal` must be a boolean array of shape (S,) = {(S,)}, "
                f"got {term.dtype} array of shape {term.shape}"
            )
        set_(self, "action_mask", np.ascontiguousarray(mask))
        set_(self, "terminal", np.ascontiguousarray(term))

        indptr = np.asarray(self.indptr)
        indices = np.asarray(self.indices)
        if (
            indptr.ndim != 1
            or indptr.shape[0] != S * A + 1
            or not np.issubdtype(indptr.dtype, np.integer)
        ):
            raise WorldError(
                f"`indptr` must be an integer array of shape (S * A + 1,) = ({S * A + 1},), "
                f"got {indptr.dtype} array of shape {indptr.shape}"
            )
        indptr = indptr.astype(np.int64)  # before np.diff: an unsigned diff wraps instead of < 0
        if indptr[0] != 0 or np.any(np.diff(indptr) < 0):
            raise WorldError("`indptr` must start at 0 and never decrease")
        nnz = int(indptr[-1])
        if (
            indices.ndim != 1
            or indices.shape[0] != nnz
            or not np.issubdtype(indices.dtype, np.integer)
        ):
            raise WorldError(
                f"`indices` must be an integer array of shape (indptr[-1],) = ({nnz},), "
                f"got {indices.dtype} array of shape {indices.shape}"
            )
        probs = as_finite_float_array("probs", self.probs, ndim=1, error=WorldError)
        if probs.shape[0] != nnz:
            raise WorldError(f"`probs` must have shape ({nnz},) like `indices`, got {probs.shape}")
        bad = (indices < 0) | (indices >= S)
        if bad.any():
            j = int(np.flatnonzero(bad)[0])
            raise WorldError(
                f"`indices`[{j}] = {int(indices[j])} is not a state: expected 0 <= s' < {S}"
            )
        if (probs < 0).any():
            j = int(np.flatnonzero(probs < 0)[0])
            row = int(np.searchsorted(indptr, j, side="right") - 1)
            raise WorldError(
                f"transition probability P[s={row // A}, a={row % A}, s'={int(indices[j])}] "
                f"= {probs[j]} is negative"
            )
        set_(self, "indptr", np.ascontiguousarray(indptr, dtype=np.int64))
        set_(self, "indices", np.ascontiguousarray(indices, dtype=np.int64))
        set_(self, "probs", probs)

        counts = np.diff(self.indptr).reshape(S, A)
        rows = np.repeat(np.arange(S * A), counts.ravel())
        sums = np.bincount(rows, weights=probs, minlength=S * A).reshape(S, A)
        live = mask & ~term[:, None]
        wrong = live & (np.abs(sums - 1.0) > ROW_SUM_TOL)
        if wrong.any():
            s, a = _first(wrong)
            raise WorldError(
                f"transition row P[s={s}, a={a}, :] sums to {sums[s, a]:.12g}; every available "
                f"action of a non-terminal state must sum to 1 (tolerance {ROW_SUM_TOL})"
            )
        stray = ~live & (counts > 0)
        if stray.any():
            s, a = _first(stray)
            why = "terminal" if term[s] else "unavailable (action_mask is False)"
            raise WorldError(
                f"transition row P[s={s}, a={a}, :] has {counts[s, a]} entries but the pair is "
                f"{why}; its row must be empty"
            )
        dead = ~term & ~mask.any(axis=1)
        if dead.any():
            s = int(np.flatnonzero(dead)[0])
            raise WorldError(
                f"state {s} has no outgoing edge (no available action) and is not terminal; "
                "give it a controller or mark it terminal"
            )
        if term.all():
            # nothing to decide: no demonstration, rollout or policy exists in such a world,
            # so it is refused here, once, rather than in every function that takes a world
            raise WorldError(
                f"`terminal` marks all {S} states terminal: a world needs at least one "
                "non-terminal state (with an available action) to act in"
            )

        names = (
            [f"f{k}" for k in range(K)] if self.feature_names is None else list(self.feature_names)
        )
        if len(names) != K or len(set(names)) != K or not all(isinstance(n, str) for n in names):
            raise WorldError(
                f"`feature_names` must be {K} distinct strings (one per feature), got {names!r}"
            )
        set_(self, "feature_names", tuple(names))

        if self.start_states is None:
            starts = np.flatnonzero(~term).astype(np.int64)
        else:
            starts = np.asarray(self.start_states)
            if starts.ndim != 1 or starts.size == 0 or not np.issubdtype(starts.dtype, np.integer):
                raise WorldError(
                    f"`start_states` must be a non-empty 1-D integer array, got {starts!r:.80}"
                )
            bad = (starts < 0) | (starts >= S)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise WorldError(
                    f"`start_states`[{i}] = {int(starts[i])} is not a state (0 <= s < {S})"
                )
            starts = starts.astype(np.int64)
        set_(self, "start_states", np.ascontiguousarray(starts))
        for name in (
            "indptr",
            "indices",
            "probs",
            "features",
            "action_mask",
            "terminal",
            "start_states",
        ):
            # a private copy: the checks above may have returned the caller's own array, which
            # must neither be frozen here nor be able to change the validated MDP later
            arr = np.array(getattr(self, name), copy=True)
            arr.setflags(write=False)
            set_(self, name, arr)

    # --- shapes -----------------------------------------------------------------------
    @property
    def n_states(self) -> int:
        """Number of states ``S``."""
        return self.features.shape[0]

    @property
    def n_actions(self) -> int:
        """Number of action slots ``A`` per state."""
        return self.features.shape[1]

    @property
    def n_features(self) -> int:
        """Number of reward features ``K``."""
        return self.features.shape[2]

    @property
    def nnz(self) -> int:
        """Number of stored transitions."""
        return int(self.indptr[-1])

    # --- views ------------------------------------------------------------------------
    @property
    def arrays(self) -> MDPArrays:
        """The planner arrays as one :class:`MDPArrays` tuple (read-only views)."""
        return MDPArrays(
            self.indptr,
            self.indices,
            self.probs,
            self.features,
            self.action_mask,
            self.terminal,
            float(self.discount),
        )

    def transition_matrix(self) -> sp.csr_array:
        """The transitions as a SciPy CSR array of shape ``(S * A, S)``."""
        if self._csr is None:
            m = sp.csr_array(
                (self.probs, self.indices, self.indptr),
                shape=(self.n_states * self.n_actions, self.n_states),
            )
            object.__setattr__(self, "_csr", m)
        return self._csr

    def reward(self, w) -> np.ndarray:
        """Reward ``R[s, a] = features[s, a] @ w`` for weights ``w`` of shape ``(K,)``."""
        w = as_finite_float_array("w", w, ndim=1, error=WorldError)
        if w.shape[0] != self.n_features:
            raise WorldError(
                f"`w` must have shape ({self.n_features},) (one weight per feature), got {w.shape}"
            )
        return self.features @ w

    def features_xarray(self) -> xr.DataArray:
        """The features as a DataArray with dims ``("state", "action", "feature")``."""
        return xr.DataArray(
            self.features,
            dims=("state", "action", "feature"),
            coords={
                "state": np.arange(self.n_states),
                "action": np.arange(self.n_actions),
                "feature": list(self.feature_names),
            },
            name="features",
        )

    def __repr__(self) -> str:
        return (
            f"CompiledMDP(n_states={self.n_states}, n_actions={self.n_actions}, "
            f"n_features={self.n_features}, nnz={self.nnz}, discount={self.discount}, "
            f"n_terminal={int(self.terminal.sum())})"
        )


def _first(mask: np.ndarray) -> tuple[int, int]:
    s, a = np.argwhere(mask)[0]
    return int(s), int(a)
