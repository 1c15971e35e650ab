"""Demonstrations from tables: a pandas DataFrame (or CSV) of (trajectory, step, state, action).

:meth:`Demonstrations.from_dataframe <pm_birl.Demonstrations.from_dataframe>` and
:meth:`~pm_birl.Demonstrations.from_csv` call :func:`table_arrays`, which reads the columns,
maps state and action labels to indices through the world's labels, checks the steps and
orders the rows by ``(trajectory, step)``. Everything is checked here, with errors that name
the column, the row and the value, before anything is built.

Labels
------
A world's labels are its ``state_labels`` and ``action_labels`` (a
:class:`~pm_birl.ControllerGraph`'s vertices and action names; a
:class:`~pm_birl.GridWorld`'s ``(row, col)`` cells and ``"up"``, ``"right"``, ``"down"``,
``"left"``). A world without them (a :class:`~pm_birl.mdp.CompiledMDP`) takes indices only.
With ``labels="auto"`` a column whose every value is a label of the world is mapped through
the labels; otherwise a column of integers holds the indices themselves.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from typing import Any

import numpy as np
import pandas as pd

from pm_birl._validation import is_int
from pm_birl.errors import DemonstrationError

__all__ = ["LABEL_MODES", "table_arrays"]

#: How :func:`table_arrays` reads the state and action columns.
LABEL_MODES = ("auto", "index", "label")

#: How many labels or columns a message lists before it says how many there are.
_SHOWN = 8


def _listing(values: Sequence) -> str:
    values = list(values)
    head = ", ".join(repr(v) for v in values[:_SHOWN])
    return f"{head}, ... ({len(values)} in all)" if len(values) > _SHOWN else head


def _py(value):
    """A NumPy scalar as the Python value it holds, for messages (``0``, not ``np.int64(0)``)."""
    return value.item() if isinstance(value, np.generic) else value


def _article(kind: str) -> str:
    return f"an {kind}" if kind[0] in "aeiou" else f"a {kind}"


def _column_name(column) -> str:
    return repr(column) if isinstance(column, str) else repr(tuple(column))


def _columns(df: pd.DataFrame, arg: str, column) -> list[Hashable]:
    """The column name(s) ``column`` of argument ``arg``, each present in ``df``."""
    names = list(column) if isinstance(column, tuple | list) else [column]
    if not names:
        raise DemonstrationError(f"`{arg}` must name a column of the DataFrame, got {column!r}")
    for name in names:
        try:
            present = name in df.columns
        except TypeError:
            present = False
        if not present:
            raise DemonstrationError(
                f"`{arg}` = {column!r}: the DataFrame has no column {name!r}; its columns are "
                f"{_listing(df.columns)}"
            )
    return names


def _values(df: pd.DataFrame, arg: str, column) -> np.ndarray:
    """The values of ``column`` (or tuples of several columns), nulls refused."""
    names = _columns(df, arg, column)
    for name in names:
        null = df[name].isna().to_numpy()
        if null.any():
            i = int(np.flatnonzero(null)[0])
            raise DemonstrationError(
                f"column {name!r} (`{arg}`) is missing a value at row {_py(df.index[i])!r}; every "
                "row needs a value"
            )
    if len(names) == 1:
        return df[names[0]].to_numpy()
    out = np.empty(len(df), dtype=object)
    for i, row in enumerate(zip(*(df[n].tolist() for n in names), strict=True)):
        out[i] = row  # one by one: a slice assignment would unpack the tuples
    return out


def _as_ints(values: np.ndarray) -> np.ndarray | None:
    """``values`` as int64 if every one is an integer (integral floats too), else None."""
    if values.dtype.kind in "iu":
        return values.astype(np.int64)
    if values.dtype.kind == "f":
        if np.all(np.isfinite(values)) and np.all(values == np.round(values)):
            return values.astype(np.int64)
        return None
    if values.dtype.kind == "O" and all(is_int(v) for v in values):
        return values.astype(np.int64)
    return None


def _integral(value) -> bool:
    return is_int(value) or (isinstance(value, float | np.floating) and float(value).is_integer())


def _known(index: dict, value) -> bool:
    try:
        return _key(value) in index
    except TypeError:
        return False


def _key(value):
    """A hashable form of a label (lists and arrays become tuples)."""
    if isinstance(value, list | np.ndarray):
        return tuple(value.tolist() if isinstance(value, np.ndarray) else value)
    return value


def _map_column(
    df: pd.DataFrame, arg: str, column, labels: list | None, n: int, mode: str, kind: str
) -> np.ndarray:
    """The index of each row's state (``kind="state"``) or action, shape ``(N,)``."""
    values = _values(df, arg, column)
    ints = _as_ints(values)
    where = f"column {_column_name(column)} (`{arg}`)"
    index = None if labels is None else {_key(lab): i for i, lab in enumerate(labels)}
    if mode != "index" and index is not None:
        out = np.empty(len(values), dtype=np.int64)
        unknown = None
        for i, v in enumerate(values):
            try:
                out[i] = index[_key(v)]
            except (KeyError, TypeError):
                unknown = i
                break
        if unknown is None:
            return out
        if mode == "label" or ints is None:
            if mode == "auto":  # the first value that is neither a label nor an integer
                unknown = next(
                    i
                    for i in range(unknown, len(values))
                    if not _known(index, values[i]) and not _integral(values[i])
                )
            v = values[unknown]
            also = "" if mode == "label" else f", or {kind} indices 0 <= {kind} < {n}"
            raise DemonstrationError(
                f"{where}: {_py(v)!r} at row {_py(df.index[unknown])!r} is not "
                f"{_article(kind)} label of the world; its {kind} labels are "
                f"{_listing(labels)}{also}"
            )
    elif mode == "label":
        raise DemonstrationError(
            f"{where}: `labels` = 'label', but the world has no {kind} labels; give {kind} "
            f"indices 0 <= {kind} < {n} with `labels` = 'auto' or 'index'"
        )
    if ints is None:
        bad = next(i for i, v in enumerate(values) if not _integral(v))
        raise DemonstrationError(
            f"{where}: {_py(values[bad])!r} at row {_py(df.index[bad])!r} is not {_article(kind)} "
            f"index "
            f"(expected integers 0 <= {kind} < {n})"
        )
    out_of_range = (ints < 0) | (ints >= n)
    if out_of_range.any():
        i = int(np.flatnonzero(out_of_range)[0])
        raise DemonstrationError(
            f"{where}: {kind} index {int(ints[i])} at row {_py(df.index[i])!r} is out of range "
            f"(expected 0 <= {kind} < {n})"
        )
    return ints


def _trajectory_ids(df: pd.DataFrame, column) -> np.ndarray:
    """Trajectory ids as int64 >= 0: kept if they are, else codes of the sorted ids."""
    values = _values(df, "trajectory", column)
    ints = _as_ints(values)
    if ints is not None and (ints >= 0).all():
        return ints
    try:
        codes, _ = pd.factorize(values, sort=True)
    except TypeError:  # ids that do not sort: the order of first appearance
        codes, _ = pd.factorize(values, sort=False)
    return codes.astype(np.int64)


def _steps(df: pd.DataFrame, column) -> np.ndarray:
    values = _values(df, "step", column)
    ints = _as_ints(values)
    if ints is None:
        bad = next(i for i, v in enumerate(values) if not _integral(v))
        raise DemonstrationError(
            f"column {column!r} (`step`): {_py(values[bad])!r} at row {_py(df.index[bad])!r} "
            "is not an integer step"
        )
    return ints


def _check_steps(
    df: pd.DataFrame, column, traj: np.ndarray, steps: np.ndarray, order: np.ndarray, raw
) -> None:
    """Refuse a duplicate or a gap among the steps of one trajectory (rows in ``order``)."""
    t, st = traj[order], steps[order]
    same = t[1:] == t[:-1]
    gap = st[1:] - st[:-1]
    dup = np.flatnonzero(same & (gap == 0))
    if dup.size:
        j = int(dup[0])
        raise DemonstrationError(
            f"column {column!r} (`step`): trajectory {_py(raw[order[j]])!r} has step "
            f"{int(st[j])} twice (rows {_py(df.index[order[j]])!r} and "
            f"{_py(df.index[order[j + 1]])!r}); each step of a trajectory must appear once"
        )
    holes = np.flatnonzero(same & (gap != 1))
    if holes.size:
        j = int(holes[0])
        raise DemonstrationError(
            f"column {column!r} (`step`): trajectory {_py(raw[order[j]])!r} jumps from step "
            f"{int(st[j])} to step {int(st[j + 1])} (rows {_py(df.index[order[j]])!r} and "
            f"{_py(df.index[order[j + 1]])!r}); the steps of a trajectory must be consecutive "
            "integers"
        )


def _world_labels(world, kind: str) -> list | None:
    labels = getattr(world, f"{kind}_labels", None)
    return None if labels is None else list(labels)


def table_arrays(
    df,
    world,
    n_states: int,
    n_actions: int,
    *,
    state,
    action,
    trajectory=None,
    step=None,
    labels: str = "auto",
) -> dict[str, Any]:
    """The state, action and trajectory arrays of a DataFrame, ordered by ``(trajectory, step)``.

    Parameters are those of :meth:`Demonstrations.from_dataframe
    <pm_birl.Demonstrations.from_dataframe>`; ``n_states`` and ``n_actions`` are the
    world's ``S`` and ``A``.

    Returns
    -------
    dict
        ``states``, ``actions``, ``trajectory`` (int64 arrays of shape ``(N,)``, in
        ``(trajectory, step)`` order) and ``step`` (int64 ``(N,)``, each row's step: the
        ``step`` column's value, else its position in its trajectory).

    Raises
    ------
    DemonstrationError
        For an argument that is not a DataFrame, no rows, a missing column, a missing
        value, an unknown label (the column, row, value and the valid labels listed), an
        index out of range, a non-integer step, or a duplicate or gap among the steps of
        a trajectory, or a ``labels`` that is not one of :data:`LABEL_MODES`.
    """
    if not isinstance(df, pd.DataFrame):
        raise DemonstrationError(
            f"`df` must be a pandas DataFrame with one row per (state, action) step, got "
            f"{type(df).__name__}"
        )
    if not isinstance(labels, str) or labels not in LABEL_MODES:
        raise DemonstrationError(f"`labels` must be one of {LABEL_MODES}, got {labels!r}")
    if len(df) == 0:
        raise DemonstrationError("`df` has no rows: give at least one (state, action) step")
    for arg, column in (("trajectory", trajectory), ("step", step)):
        if column is not None and isinstance(column, tuple | list):
            raise DemonstrationError(f"`{arg}` must name one column, got {column!r}")
    states = _map_column(
        df, "state", state, _world_labels(world, "state"), n_states, labels, "state"
    )
    actions = _map_column(
        df, "action", action, _world_labels(world, "action"), n_actions, labels, "action"
    )
    N = len(df)
    if trajectory is None:
        traj = np.zeros(N, dtype=np.int64) if step is not None else np.arange(N, dtype=np.int64)
        raw = traj
    else:
        traj = _trajectory_ids(df, trajectory)
        raw = _values(df, "trajectory", trajectory)
    if step is None:
        order = np.argsort(traj, kind="stable")
        t = traj[order]
        first = np.searchsorted(t, t, side="left")
        steps = np.empty(N, dtype=np.int64)
        steps[order] = np.arange(N) - first
    else:
        steps = _steps(df, step)
        order = np.lexsort((steps, traj))
        _check_steps(df, step, traj, steps, order, raw)
    return {
        "states": states[order],
        "actions": actions[order],
        "trajectory": traj[order],
        "step": steps[order],
    }
