"""Demonstrations: state-action pairs, grouped in trajectories, validated once against a world.

A demonstration is a pair ``(s, a)``: the expert took action slot ``a`` in state ``s``.
Pairs carry a trajectory id; pairs drawn by state coverage are each their own trajectory.
The simulators that draw them (:func:`~pm_birl.demonstrate`, :func:`~pm_birl.rollouts`)
are in :mod:`pm_birl.data.rollouts`.
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Sequence
from dataclasses import dataclass
from os import PathLike
from typing import TYPE_CHECKING

import numpy as np
import xarray as xr

from pm_birl._validation import as_index_array, is_real
from pm_birl.data.tables import table_arrays
from pm_birl.data.validation import check_edges, check_pairs
from pm_birl.errors import DemonstrationError, ParameterError
from pm_birl.mdp import CompiledMDP
from pm_birl.planning import as_mdp

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["Demonstrations", "check_trajectories"]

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
        # the compiled worlds these pairs were validated against (see check())
        set_(self, "_checked", None)
        set_(self, "_edges_checked", None)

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

    @classmethod
    def from_dataframe(
        cls,
        df: pd.DataFrame,
        world,
        *,
        state: Hashable | tuple[Hashable, ...] = "state",
        action: Hashable = "action",
        trajectory: Hashable | None = None,
        step: Hashable | None = None,
        labels: str = "auto",
    ) -> Demonstrations:
        """Build from a table of steps, one row per ``(state, action)``, checked against ``world``.

        Parameters
        ----------
        df : pandas.DataFrame
            One row per demonstrated step; other columns are ignored.
        world : world or CompiledMDP
            The world the steps were taken in; its ``state_labels`` and
            ``action_labels`` (when it has them) map labels to indices.
        state : column name or tuple of column names, default "state"
            The column of states: indices ``0 .. S-1`` or the world's state labels (a
            :class:`~pm_birl.ControllerGraph`'s vertices, a
            :class:`~pm_birl.GridWorld`'s ``(row, col)`` cells). A tuple of columns, e.g.
            ``("row", "col")``, makes one label of each row's values.
        action : column name, default "action"
            The column of actions: slots ``0 .. A-1`` or the world's action labels (a
            grid's ``"up"``, ``"right"``, ``"down"``, ``"left"``; a world's
            ``action_names``).
        trajectory : column name, optional
            The trajectory (episode) of each row. Integer ids ``>= 0`` are kept; other ids
            (strings, negative numbers) become ``0, 1, ...`` in their sorted order. Without
            it, every row is its own trajectory, unless ``step`` is given (then all rows
            are one trajectory).
        step : column name, optional
            The time step of each row within its trajectory: integers, consecutive within
            a trajectory (from any first step, e.g. 0 or 1), each once. Without it, rows
            keep their order within their trajectory.
        labels : {"auto", "index", "label"}, default "auto"
            How the state and action columns are read: ``"index"`` takes integers as
            indices, ``"label"`` maps every value through the world's labels, ``"auto"``
            maps a column whose every value is a label and takes a column of integers as
            indices otherwise (for a world whose labels are the indices themselves, both
            readings agree).

        Returns
        -------
        Demonstrations
            Pairs ordered by ``(trajectory, step)``, validated against ``world``
            (:meth:`check`).

        Raises
        ------
        DemonstrationError
            Naming the column, the row (its index label) and the value: ``df`` is not a
            DataFrame or has no rows, a column is missing (the columns are listed), a value
            is missing, a label is unknown (the world's labels are listed, truncated), an
            index is out of range, a step is not an integer, a trajectory repeats or skips
            a step; then, from :meth:`check`, a pair that does not fit the world (a
            terminal state, an unavailable action), named by trajectory and step.

        Examples
        --------
        >>> import pandas as pd, pm_birl
        >>> world = pm_birl.GridWorld(size=3, n_features=2, seed=0)
        >>> df = pd.DataFrame({"episode": [0, 0, 1], "t": [0, 1, 0],
        ...                    "row": [0, 0, 2], "col": [0, 1, 2],
        ...                    "move": ["right", "down", "up"]})
        >>> demos = pm_birl.Demonstrations.from_dataframe(
        ...     df, world, state=("row", "col"), action="move", trajectory="episode", step="t")
        >>> demos.states.tolist(), demos.actions.tolist(), demos.trajectory.tolist()
        ([0, 1, 8], [1, 2, 0], [0, 0, 1])
        """
        mdp = as_mdp(world)
        arrays = table_arrays(
            df,
            world,
            mdp.n_states,
            mdp.n_actions,
            state=state,
            action=action,
            trajectory=trajectory,
            step=step,
            labels=labels,
        )
        demos = cls(arrays["states"], arrays["actions"], trajectory=arrays["trajectory"])
        check_pairs(mdp, demos.states, demos.actions, steps=(demos.trajectory, arrays["step"]))
        return demos._mark_valid(mdp, edges=False)

    @classmethod
    def from_csv(
        cls,
        path: str | PathLike,
        world,
        *,
        state: Hashable | tuple[Hashable, ...] = "state",
        action: Hashable = "action",
        trajectory: Hashable | None = None,
        step: Hashable | None = None,
        labels: str = "auto",
        read_csv: dict | None = None,
    ) -> Demonstrations:
        """Build from a CSV file of steps: :func:`pandas.read_csv`, then :meth:`from_dataframe`.

        Parameters
        ----------
        path : str or path-like
            The CSV file, with a header row naming the columns.
        world, state, action, trajectory, step, labels
            As in :meth:`from_dataframe`. Labels are read as CSV text, so a grid's cells
            are best two columns, ``state=("row", "col")``.
        read_csv : dict, optional
            Keyword arguments of :func:`pandas.read_csv` (e.g. ``{"sep": ";"}``).

        Returns
        -------
        Demonstrations

        Raises
        ------
        DemonstrationError
            If the file cannot be read as CSV (naming the path), or as in
            :meth:`from_dataframe`.
        """
        import pandas as pd

        try:
            df = pd.read_csv(path, **(read_csv or {}))
        except (OSError, ValueError, pd.errors.ParserError) as exc:
            raise DemonstrationError(
                f"`path` = {str(path)!r} cannot be read as CSV: {exc}"
            ) from exc
        return cls.from_dataframe(
            df, world, state=state, action=action, trajectory=trajectory, step=step,
            labels=labels,
        )  # fmt: skip

    def to_dataframe(self, world=None) -> pd.DataFrame:
        """The pairs as a DataFrame with columns ``trajectory``, ``step``, ``state``, ``action``.

        Parameters
        ----------
        world : world, optional
            With a world that has ``state_labels`` / ``action_labels``, the ``state`` and
            ``action`` columns hold its labels (checked against it first); without, the
            indices.

        Returns
        -------
        pandas.DataFrame
            ``N`` rows in stored order; ``step`` is each pair's position in its trajectory.
            ``Demonstrations.from_dataframe(d.to_dataframe(world), world,
            trajectory="trajectory", step="step")`` gives the same pairs back.
        """
        import pandas as pd

        order = np.argsort(self.trajectory, kind="stable")
        t = self.trajectory[order]
        step = np.empty(len(self), dtype=np.int64)
        step[order] = np.arange(len(self)) - np.searchsorted(t, t, side="left")
        states: Sequence = self.states
        actions: Sequence = self.actions
        if world is not None:
            self.check(world)
            for kind in ("state", "action"):
                labels = getattr(world, f"{kind}_labels", None)
                if labels is not None:
                    values = np.empty(len(self), dtype=object)
                    lab = list(labels)
                    for n, idx in enumerate(self.states if kind == "state" else self.actions):
                        values[n] = lab[idx]  # one by one: tuples must stay whole
                    if kind == "state":
                        states = values
                    else:
                        actions = values
        return pd.DataFrame(
            {"trajectory": self.trajectory, "step": step, "state": states, "action": actions}
        )

    def __len__(self) -> int:
        return int(self.states.shape[0])

    @property
    def n_trajectories(self) -> int:
        """Number of distinct trajectory ids."""
        return int(np.unique(self.trajectory).size)

    def check(self, world) -> Demonstrations:
        """Validate the pairs against ``world`` (a world or CompiledMDP) and return ``self``.

        Every pair must fit (:func:`pm_birl.data.validation.check_pairs`): state and action
        in range, the state not terminal, the action available in it. The check runs once
        per compiled world: the pairs are immutable, so checking them again against the
        same :class:`~pm_birl.mdp.CompiledMDP` returns at once.

        Raises
        ------
        DemonstrationError
            Naming the first pair that does not fit, its value and the expected form.
        """
        mdp: CompiledMDP = as_mdp(world)
        if self._checked is not mdp:
            check_pairs(mdp, self.states, self.actions)
            object.__setattr__(self, "_checked", mdp)
        return self

    def _mark_valid(self, mdp: CompiledMDP, *, edges: bool) -> Demonstrations:
        """Record that the pairs fit ``mdp`` (and, with ``edges``, follow its transitions).

        For the simulators, whose trajectories are valid by construction.
        """
        object.__setattr__(self, "_checked", mdp)
        if edges:
            object.__setattr__(self, "_edges_checked", mdp)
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
    if not is_real(discount):
        raise ParameterError(f"`discount` must be None or a number in (0, 1], got {discount!r}")
    d = float(discount)
    if not (0.0 < d <= 1.0):
        raise ParameterError(f"`discount` must be None or lie in (0, 1], got {discount!r}")
    return d


def check_trajectories(world, trajectories, *, name: str = "trajectories") -> Demonstrations:
    """Validate trajectories against ``world``, including that they follow its edges.

    The pairs of one trajectory are those with the same trajectory id, in the order they
    appear in the arrays. Consecutive pairs ``(s_t, a_t), (s_{t+1}, a_{t+1})`` of one
    trajectory must be connected: ``s_{t+1}`` must be a successor of ``(s_t, a_t)`` with a
    positive probability (an entry of CSR row ``s_t * A + a_t``). Like
    :meth:`Demonstrations.check`, the check runs once per compiled world.

    Parameters
    ----------
    world : world or CompiledMDP
    trajectories : Demonstrations
        With trajectory ids.
    name : str
        The argument's name, for error messages.

    Returns
    -------
    Demonstrations
        ``trajectories`` itself.

    Raises
    ------
    DemonstrationError
        If ``trajectories`` is not a :class:`~pm_birl.Demonstrations`, a state or action is
        out of range or unavailable, a pair lies in a terminal state, or a trajectory leaves
        the graph.
    """
    mdp: CompiledMDP = as_mdp(world)
    if not isinstance(trajectories, Demonstrations):
        raise DemonstrationError(
            f"`{name}` must be pm_birl.Demonstrations with trajectory ids, got "
            f"{type(trajectories).__name__}; build one with "
            "pm_birl.Demonstrations.from_trajectories([[(s, a), ...], ...])"
        )
    if trajectories._edges_checked is mdp:
        return trajectories
    try:
        trajectories.check(mdp)
    except DemonstrationError as exc:
        raise DemonstrationError(f"`{name}`: {exc}") from exc
    check_edges(mdp, trajectories.states, trajectories.actions, trajectories.trajectory, name=name)
    return trajectories._mark_valid(mdp, edges=True)
