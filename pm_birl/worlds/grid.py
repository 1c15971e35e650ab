"""Grid worlds: an ``n x n`` grid of cells with four move controllers per cell.

Index conventions
-----------------
State ``s = row * size + col``, row 0 at the top, column 0 on the left. Actions
``0 = up`` (row - 1), ``1 = right`` (col + 1), ``2 = down`` (row + 1), ``3 = left``
(col - 1), as in :attr:`GridWorld.ACTIONS`. With probability ``slip`` a move goes in one
of the other three directions, uniformly (``slip / 3`` each); a move into a wall stays
put. Each cell has one of ``n_features`` types (:attr:`GridWorld.cell_type`) and its
features are the one-hot encoding of its type, the same for all four actions, so the
reward of weights ``w`` is ``R[s, a] = w[cell_type[s]]``.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence

import numpy as np
import scipy.sparse as sp
import xarray as xr

from pm_birl._validation import as_finite_float_array, check_int, check_probability, is_int
from pm_birl.errors import ParameterError, WorldError
from pm_birl.worlds.compile import compile_arrays, graph_from_mdp
from pm_birl.worlds.graph import ControllerGraph

__all__ = ["GridWorld", "MAX_WORLD_BYTES", "check_grid_memory", "grid_bytes"]

logger = logging.getLogger(__name__)

#: Largest memory, in bytes, that the arrays of one GridWorld may need (4 GiB).
MAX_WORLD_BYTES = 4 * 2**30


def grid_bytes(size: int, n_features: int) -> int:
    """Bytes the arrays of ``GridWorld(size, n_features)`` need while it is built.

    ``S = size**2`` states, ``A = 4`` actions, ``K = n_features``: the one-hot ``(S, K)``
    and the ``(S, A, K)`` features (held about three times while compiled and copied), and
    ``16 S`` transitions of 8-byte values, rows and columns (COO, then CSR, then copies).
    A planner solve needs ``(S, A, K)`` successor features on top of that.
    """
    S = size * size
    return 8 * S * (n_features + 3 * 4 * n_features + 16 * 3 * 2)


def check_grid_memory(size: int, n_features: int, *, error=ParameterError) -> int:
    """Return :func:`grid_bytes`, refusing a world above :data:`MAX_WORLD_BYTES`.

    Called before anything is allocated, so that ``size = 1000000000`` is refused with the
    memory it would need rather than dying in a ``MemoryError``.
    """
    need = grid_bytes(size, n_features)
    if need > MAX_WORLD_BYTES:
        raise error(
            f"a GridWorld of `size` = {size} ({size * size} states) and `n_features` = "
            f"{n_features} would need about {need / 2**30:.3g} GiB for its arrays, above the "
            f"limit of {MAX_WORLD_BYTES / 2**30:g} GiB (pm_birl.worlds.grid.MAX_WORLD_BYTES)"
        )
    return need


def _check_feature_names(feature_names, K: int) -> tuple[str, ...] | None:
    """``feature_names`` of a grid as ``K`` distinct non-empty strings, or None."""
    if feature_names is None:
        return None
    if isinstance(feature_names, str) or not isinstance(feature_names, Sequence):
        raise ParameterError(
            f"`feature_names` must be a sequence of {K} distinct strings (one per cell type), "
            f"got {feature_names!r:.80}"
        )
    names = list(feature_names)
    bad = [n for n in names if not isinstance(n, str) or not n]
    if bad:
        raise ParameterError(
            f"`feature_names` must hold non-empty strings, got {bad[0]!r:.80} among {names!r:.120}"
        )
    if len(names) != K:
        raise ParameterError(
            f"`feature_names` has {len(names)} names but `n_features` = {K}: give one name "
            "per cell type"
        )
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ParameterError(
            f"`feature_names` must be distinct, but {dupes!r:.80} appear more than once in "
            f"{names!r:.120}"
        )
    return tuple(names)


#: Row and column offsets of the actions up, right, down, left.
_MOVES = np.array([[-1, 0], [0, 1], [1, 0], [0, -1]], dtype=np.int64)


class GridWorld(ControllerGraph):
    """A ``size x size`` grid world with slippery moves and one-hot cell-type features.

    Parameters
    ----------
    size : int, default 8
        Side of the grid (>= 2); ``S = size * size`` states.
    n_features : int, default 4
        Number of cell types ``K`` (>= 1); the features are one-hot, named ``"f0"`` ..
        ``"f{K-1}"`` unless ``feature_names`` names them.
    slip : float, default 0.0
        Probability in ``[0, 1)`` that a move goes in one of the other three directions
        (uniformly) instead of the intended one.
    discount : float, default 0.95
        Discount factor in ``[0, 1)``.
    seed : int or None, default 0
        Seed of :func:`numpy.random.default_rng` that lays out the cell types. Every type
        appears at least once when ``size * size >= n_features``.
    goals : iterable, optional
        Terminal cells, each a state index ``s`` or a ``(row, col)`` pair. A goal has no
        available action and value 0.
    feature_names : sequence of str, optional
        ``K`` distinct non-empty names of the cell types, e.g. ``["water", "grass",
        "road", "goal"]``: the world's :attr:`feature_names` and so the ``feature`` coords
        of the models built on it (the names of ``w`` in every posterior).

    Raises
    ------
    ParameterError
        For a bad ``size``, ``n_features``, ``slip``, ``seed`` or ``feature_names`` (not
        ``K`` distinct non-empty strings), or a ``size`` and
        ``n_features`` whose arrays would need more than :data:`MAX_WORLD_BYTES` (the
        message says how much), checked before anything is allocated.
    WorldError
        For a discount outside ``[0, 1)`` or a goal outside the grid.

    Notes
    -----
    The compiled arrays are built with vectorised NumPy; the networkx
    :class:`~networkx.MultiDiGraph` (:attr:`graph`) is built on first access. Its
    vertices are the states ``s`` with attributes ``x = (row, col)`` and ``features``
    (the one-hot row); each non-goal cell has four edges, keyed by the action name, from
    the cell to the cell the move aims at (the cell itself at a wall), with attributes
    ``action``, ``probability`` (all the mass on that target, slips that land there
    included) and ``outcomes`` (the other cells reached by slipping).

    Examples
    --------
    >>> world = GridWorld(size=4, n_features=2, slip=0.1, seed=1)
    >>> world.n_states, world.n_actions, world.n_features
    (16, 4, 2)
    >>> world.state(1, 2), world.position(6)
    (6, (1, 2))
    """

    #: Names of the action slots 0..3.
    ACTIONS: tuple[str, ...] = ("up", "right", "down", "left")

    def __init__(
        self,
        size: int = 8,
        n_features: int = 4,
        slip: float = 0.0,
        discount: float = 0.95,
        seed: int | None = 0,
        *,
        goals: Iterable | None = None,
        feature_names: Sequence[str] | None = None,
    ) -> None:
        size = check_int("size", size, lower=2)
        K = check_int("n_features", n_features, lower=1)
        feature_names = _check_feature_names(feature_names, K)
        slip = check_probability("slip", slip, open_high=True)
        if seed is not None:
            seed = check_int("seed", seed, lower=0)
        check_grid_memory(size, K)
        S = size * size
        goal_idx = self._goal_indices(goals, size)

        # cell types: uniform at random, then K distinct cells get the K types
        rng = np.random.default_rng(seed)
        cell_type = rng.integers(K, size=S)
        if S >= K:
            cell_type[rng.choice(S, size=K, replace=False)] = np.arange(K)
        cell_type.setflags(write=False)
        onehot = np.zeros((S, K))
        onehot[np.arange(S), cell_type] = 1.0

        # targets[s, d]: the cell a move in direction d leads to (walls clip it)
        row, col = np.divmod(np.arange(S), size)
        tr = np.clip(row[:, None] + _MOVES[:, 0], 0, size - 1)
        tc = np.clip(col[:, None] + _MOVES[:, 1], 0, size - 1)
        targets = tr * size + tc  # (S, 4)
        move = np.full((4, 4), slip / 3.0)  # move[a, d]: P(direction d | action a)
        np.fill_diagonal(move, 1.0 - slip)
        live = np.ones(S, dtype=bool)
        live[goal_idx] = False
        s_live = np.flatnonzero(live)
        rows = np.broadcast_to(
            (s_live[:, None] * 4 + np.arange(4))[:, :, None], (s_live.size, 4, 4)
        )
        cols = np.broadcast_to(targets[s_live][:, None, :], (s_live.size, 4, 4))
        vals = np.broadcast_to(move[None], (s_live.size, 4, 4))
        transitions = sp.coo_array((vals.ravel(), (rows.ravel(), cols.ravel())), shape=(S * 4, S))
        mdp, onehot = compile_arrays(
            transitions,
            onehot,
            discount,
            action_mask=np.broadcast_to(live[:, None], (S, 4)),
            terminal=~live,
            feature_names=feature_names,
        )
        self._setup(mdp, goals=goal_idx, vertex_features=onehot, action_names=self.ACTIONS)
        self._size = size
        self._slip = slip
        self._seed = seed
        self._cell_type = cell_type
        self._targets = targets
        logger.debug("built %r", self)

    @staticmethod
    def _goal_indices(goals, size: int) -> np.ndarray:
        if goals is None:
            return np.zeros(0, dtype=np.int64)
        if not isinstance(goals, Iterable):  # one goal
            goals = [goals]
        out = []
        S = size * size
        for g in goals:
            if is_int(g):
                if not 0 <= g < S:
                    raise WorldError(
                        f"goal state {g!r} is outside the grid: expected 0 <= s < {S}"
                    )
                out.append(int(g))
            elif isinstance(g, tuple | list) and len(g) == 2 and all(is_int(x) for x in g):
                r, c = g
                if not (0 <= r < size and 0 <= c < size):
                    raise WorldError(
                        f"goal cell {tuple(g)!r} is outside the grid: expected (row, col) with "
                        f"0 <= row, col < {size}"
                    )
                out.append(int(r) * size + int(c))
            else:
                raise WorldError(
                    f"`goals` must hold state indices s or (row, col) pairs of ints, got {g!r}"
                )
        return np.unique(np.asarray(out, dtype=np.int64))

    @classmethod
    def from_arrays(cls, *args, **kwargs):
        """Not available on a grid: use :meth:`ControllerGraph.from_arrays`."""
        raise TypeError(
            "GridWorld is built from its size, slip and seed; use "
            "ControllerGraph.from_arrays to build a world from arrays"
        )

    # --- grid API -------------------------------------------------------------------
    @property
    def size(self) -> int:
        """Side of the grid."""
        return self._size

    @property
    def slip(self) -> float:
        """Probability that a move slips into one of the other three directions."""
        return self._slip

    @property
    def seed(self) -> int | None:
        """Seed of the cell-type layout."""
        return self._seed

    @property
    def cell_type(self) -> np.ndarray:
        """Type ``0 .. K-1`` of each cell, shape ``(S,)`` (read-only)."""
        return self._cell_type

    @property
    def features(self) -> xr.DataArray:
        """The features, dims ``("state", "action", "feature")``, shape ``(S, 4, K)``.

        With extra coordinates ``row`` and ``col`` along ``state`` and ``action_name``
        along ``action``.
        """
        row, col = np.divmod(np.arange(self.n_states), self._size)
        return (
            super()
            .features.assign_coords(row=("state", row), col=("state", col))
            .assign_coords(action_name=("action", list(self.ACTIONS)))
        )

    @property
    def state_labels(self) -> list[tuple[int, int]]:
        """The ``(row, col)`` of each state: ``state_labels[s] == position(s)``."""
        row, col = np.divmod(np.arange(self.n_states), self._size)
        return list(zip(row.tolist(), col.tolist(), strict=True))

    def state_index(self, label) -> int:
        """The state of cell ``label = (row, col)``, or ``label`` itself if it is a state index.

        Raises
        ------
        WorldError
            For a cell outside the grid or a label that is neither form.
        """
        if is_int(label):
            return self.vertex_index(label)
        if isinstance(label, tuple | list) and len(label) == 2:
            return self.state(*label)
        raise WorldError(
            f"{label!r:.80} is not a state of the grid: expected a (row, col) pair of ints or "
            f"a state index 0 <= s < {self.n_states}"
        )

    def position(self, s: int) -> tuple[int, int]:
        """The ``(row, col)`` of state ``s``."""
        if not is_int(s) or not 0 <= s < self.n_states:
            raise WorldError(
                f"`s` = {s!r} is not a state: expected an int 0 <= s < {self.n_states}"
            )
        r, c = divmod(int(s), self._size)
        return r, c

    def state(self, row: int, col: int) -> int:
        """The state ``s = row * size + col`` of cell ``(row, col)``."""
        for name, v in (("row", row), ("col", col)):
            if not is_int(v) or not 0 <= v < self._size:
                raise WorldError(
                    f"`{name}` = {v!r} is outside the grid: expected an int "
                    f"0 <= {name} < {self._size}"
                )
        return int(row) * self._size + int(col)

    def reward_grid(self, w) -> np.ndarray:
        """The state reward ``features[s] @ w`` laid out on the grid.

        Parameters
        ----------
        w : array_like, shape (K,) or (n, K)
            Reward weights, or ``n`` draws of them.

        Returns
        -------
        ndarray, shape (size, size) or (n, size, size)
            ``out[..., row, col]`` is the reward of cell ``(row, col)``.
        """
        w = as_finite_float_array("w", w, ndim=(1, 2), error=ParameterError)
        if w.shape[-1] != self.n_features:
            raise ParameterError(
                f"`w` must have shape (K,) or (n, K) with K = {self.n_features} (one weight per "
                f"feature {list(self.feature_names)}), got shape {w.shape}"
            )
        r = w[..., self._cell_type]  # one-hot features: features[s] @ w == w[cell_type[s]]
        return r.reshape(w.shape[:-1] + (self._size, self._size))

    def __repr__(self) -> str:
        goals = [self.position(int(g)) for g in self._goal_idx]
        extra = f", goals={goals}" if goals else ""
        names = self.feature_names
        if names != tuple(f"f{k}" for k in range(self.n_features)):
            extra += f", feature_names={list(names)}"
        return (
            f"GridWorld(size={self._size}, n_features={self.n_features}, slip={self._slip}, "
            f"discount={self.discount}, seed={self._seed}{extra})"
        )

    # --- lazy graph -----------------------------------------------------------------
    def _build_graph(self):
        size = self._size
        return graph_from_mdp(
            self.mdp,
            vertex_features=self._vertex_features,
            targets=self._targets,
            edge_key=self.ACTIONS.__getitem__,
            vertex_attrs=lambda s: {"x": divmod(s, size)},
        )
