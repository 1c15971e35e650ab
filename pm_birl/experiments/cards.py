"""Model cards: an experiment written down as a TOML file.

A card fixes every setting of an experiment and where its picture goes; ``pm-birl fit
CARD`` runs one. A card with ``[world] kind = "navigation"`` describes a
:class:`~pm_birl.experiments.navigation.NavigationExperiment` (learning a navigation
behaviour on a controller graph; its tables are those of
:func:`~pm_birl.experiments.navigation.experiment_from_tables`, plus ``[output]
png``). Every other card describes a :class:`~pm_birl.experiments.GridworldExperiment`;
its tables and keys (every key is optional unless marked *required*; an absent key takes
the :class:`~pm_birl.experiments.GridworldExperiment` default shown):

``[world]``
    ``kind`` (*required*, ``"gridworld"`` or ``"navigation"``), ``size`` (int >= 2, 8),
    ``n_features`` (int >= 1, 4), ``slip`` (number in [0, 1), 0.1), ``discount`` (number in [0, 1),
    0.95), ``seed`` (int >= 0, 0).
``[demonstrations]``
    Either ``coverage`` (number in (0, 1], 0.5: the fraction of states with one
    demonstrated action), or ``n_trajectories`` and ``horizon`` (ints >= 1: rollouts of
    the expert); ``expert_beta`` (number > 0: a Boltzmann expert; absent: the optimal
    expert).
    For the preference likelihood: ``rollout_betas`` (array of numbers > 0, the
    rationalities of the ranked rollouts; ``[0.2, 1.0, 5.0, 50.0]``) and ``n_pairs``
    (int >= 1; absent: every strictly ordered pair).
``[model]``
    ``likelihood`` (*required*, ``"boltzmann"``, ``"preference"`` or ``"trajectory"``),
    ``beta`` (number > 0, 5.0), ``prior`` (``"normal"``, ``"laplace"`` or ``"uniform"``;
    ``"normal"``), ``prior_scale`` (number > 0, 1.0), ``normalize`` (``"unit"``, the
    preference likelihood's unit-norm gauge; absent: none).
``[fit]``
    ``method`` (``"nuts"``, ``"policy_walk"``, ``"map"``, ``"advi"`` or ``"avril"``;
    absent: ``"nuts"``, or ``"map"`` for the trajectory likelihood), ``iterations``
    (int >= 1, rounds of the trajectory likelihood's fit; 10) and ``options`` (an inline
    table of the method's keywords, e.g. ``{delta = 0.05, rmax = 3.0}`` for PolicyWalk;
    the method checks them).
``[truth]``
    ``weights`` (array of ``n_features`` numbers; absent: drawn from ``N(0, 1)`` with the
    seed).
``[sampler]``
    ``draws`` (int >= 1, 1000), ``tune`` (int >= 0, 1000), ``chains`` (int >= 1, 4),
    ``cores`` (int >= 1; absent: PyMC's default), ``nuts_sampler`` (``"nutpie"``,
    ``"pymc"``, ``"numpyro"`` or ``"blackjax"``; absent: PyMC's default, nutpie),
    ``mass_matrix`` (nutpie's adaptation, ``"diag"``, ``"low_rank"``, ``"draw_diag"`` or
    ``"flow"``; absent: ``"low_rank"`` with nutpie), ``random_seed`` (int >= 0). The
    experiment has one seed (see :mod:`pm_birl.experiments`): ``random_seed`` and
    ``world.seed`` name the same seed, so either one sets it and, when both are given, they
    must be equal.
``[output]``
    ``png`` (string: path of the reward heatmap, relative to the current directory;
    absent: no picture).

Integers must be written as integers (``size = 8``, not ``8.0``); a number may be
written as an integer (``slip = 0``). Anything else -- an unknown table or key, a value
of the wrong type or out of range, an unsupported ``kind`` or ``likelihood``, a file
that is not TOML -- raises :class:`CardError`, whose message names the file, the
``table.key``, the value and what is allowed.
"""

from __future__ import annotations

import json
import math
import numbers
import os
import re
import tomllib
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

from pm_birl.errors import CardError, ParameterError
from pm_birl.experiments.gridworld import FIELDS, LIKELIHOODS, GridworldExperiment
from pm_birl.experiments.navigation import NavigationExperiment, experiment_from_tables

__all__ = [
    "CardError",
    "Card",
    "WORLD_KINDS",
    "LIKELIHOODS",
    "read_card",
    "load_card",
    "dump_card",
]

#: Supported ``world.kind`` values: ``"navigation"`` cards are read by
#: :func:`pm_birl.experiments.navigation.experiment_from_tables` (see
#: ``docs/behaviours.md`` and ``models/nav-*.toml``).
WORLD_KINDS = ("gridworld", "navigation")


#: The tables of a card; for each, its keys mapped to the experiment field they set
#: (None: a key that selects the kind of world, likelihood or output).
_TABLES: dict[str, dict[str, str | None]] = {
    "world": {
        "kind": None,
        "size": "size",
        "n_features": "n_features",
        "slip": "slip",
        "discount": "discount",
        "seed": "seed",
    },
    "demonstrations": {
        "coverage": "coverage",
        "n_trajectories": "n_trajectories",
        "horizon": "horizon",
        "expert_beta": "expert_beta",
        "rollout_betas": "rollout_betas",
        "n_pairs": "n_pairs",
    },
    "model": {
        "likelihood": "likelihood",
        "beta": "beta",
        "prior": "prior",
        "prior_scale": "prior_scale",
        "normalize": "normalize",
    },
    "fit": {"method": "method", "iterations": "iterations", "options": "fit_options"},
    "truth": {"weights": "w_true"},
    "sampler": {
        "draws": "draws",
        "tune": "tune",
        "chains": "chains",
        "cores": "cores",
        "nuts_sampler": "nuts_sampler",
        "mass_matrix": "mass_matrix",
        "random_seed": "seed",
    },
    "output": {"png": None},
}
_REQUIRED = {("world", "kind"): WORLD_KINDS, ("model", "likelihood"): LIKELIHOODS}
#: Settings that :func:`dump_card` leaves out at their defaults (they belong to one
#: likelihood or method).
_QUIET = ("method", "fit_options", "rollout_betas", "n_pairs", "normalize", "iterations")
_DEFAULTS = {f: GridworldExperiment.__dataclass_fields__[f].default for f in _QUIET}


@dataclass(frozen=True)
class Card:
    """A model card read by :func:`read_card`.

    Attributes
    ----------
    path : pathlib.Path
        The card file.
    experiment : GridworldExperiment or NavigationExperiment
        The experiment it describes (a navigation experiment for ``kind = "navigation"``).
    png : pathlib.Path or None
        ``[output] png``, as written (relative paths are relative to the current
        directory when the picture is written); None when absent.
    """

    path: Path
    experiment: GridworldExperiment | NavigationExperiment
    png: Path | None = None


def _tables_list() -> str:
    return ", ".join(f"[{t}]" for t in _TABLES)


def _type_name(value) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, numbers.Integral):
        return "an integer"
    if isinstance(value, numbers.Real):
        return "a float"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


def _shown(value) -> str:
    """``value`` as it is written in TOML, for messages."""
    if isinstance(value, dict):
        return "{...}"
    try:
        return _toml_value(value)
    except TypeError:  # pragma: no cover - tomllib gives only TOML types
        return repr(value)


def _fail(src: str, table: str, key: str, value, expected: str) -> CardError:
    return CardError(
        f"{src}: {table}.{key} = {_shown(value)} ({_type_name(value)}) is not allowed: "
        f"expected {expected}"
    )


def _expected(field: str) -> str:
    """What a card may give for ``field``: an absent key stands for None (TOML has no null)."""
    if field == "coverage":
        return "a number in (0, 1]"
    match = re.fullmatch(r"None (?:\((.*?)\) )?or (.*)", FIELDS[field].expected)
    if match is None:
        return FIELDS[field].expected
    meaning, text = match.groups()
    return f"{text} (or leave the key out{': ' + meaning if meaning else ''})"


def _field_value(src: str, table: str, key: str, field: str, value):
    if field == "w_true":
        if not isinstance(value, list) or not value:
            raise _fail(src, table, key, value, "a non-empty array of numbers, one per feature")
        for i, x in enumerate(value):
            if isinstance(x, bool) or not isinstance(x, numbers.Real) or not math.isfinite(x):
                raise CardError(
                    f"{src}: {table}.{key}[{i}] = {_shown(x)} ({_type_name(x)}) is not allowed: "
                    "expected a finite number (every weight is a number)"
                )
    try:
        return FIELDS[field](field, value)
    except ParameterError:
        raise _fail(src, table, key, value, _expected(field)) from None


def _read_toml(path: Path) -> dict[str, Any]:
    src = str(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise CardError(f"{src}: no such model card file") from None
    except IsADirectoryError:
        raise CardError(f"{src}: is a directory, not a model card file") from None
    except OSError as exc:
        raise CardError(f"{src}: cannot read the model card: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise CardError(f"{src}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:  # pragma: no cover - tomllib reports these itself
        raise CardError(f"{src}: not valid UTF-8 TOML: {exc}") from None


def read_card(path: str | PathLike[str]) -> Card:
    """Read and check a model card.

    Parameters
    ----------
    path : str or path-like
        A TOML file in the format of :mod:`pm_birl.experiments.cards`.

    Returns
    -------
    Card
        The experiment and the output options.

    Raises
    ------
    CardError
        For anything in the file that is not a supported setting (see the module notes);
        the message names the file, the ``table.key``, the value and the allowed values.
    """
    path = Path(os.fspath(path))
    src = str(path)
    data = _read_toml(path)
    world = data.get("world")
    if isinstance(world, dict) and world.get("kind") == "navigation":
        return _navigation_card(path, data)

    for name, table in data.items():
        if name not in _TABLES:
            what = "table" if isinstance(table, dict) else "top-level key"
            shown = f"[{name}]" if isinstance(table, dict) else f"{name} = {_shown(table)}"
            raise CardError(
                f"{src}: unknown {what} {shown}: a model card holds only the tables "
                f"{_tables_list()}"
            )
        if not isinstance(table, dict):
            raise CardError(
                f"{src}: {name} = {_shown(table)} ({_type_name(table)}) is not allowed: "
                f"expected the table [{name}]"
            )
        for key, value in table.items():
            if key not in _TABLES[name]:
                shown = "a table" if isinstance(value, dict) else _shown(value)
                raise CardError(
                    f"{src}: unknown key {name}.{key} = {shown}: the keys of [{name}] are "
                    f"{', '.join(_TABLES[name])}"
                )

    for (name, key), allowed in _REQUIRED.items():
        table = data.get(name, {})
        if key not in table:
            raise CardError(
                f"{src}: {name}.{key} is missing: a model card must say "
                f"[{name}] {key} = one of {list(allowed)}"
            )
        if not isinstance(table[key], str) or table[key] not in allowed:
            raise _fail(src, name, key, table[key], f"one of {list(allowed)}")

    kwargs: dict[str, Any] = {}
    where: dict[str, str] = {}
    for name, table in data.items():
        for key, value in table.items():
            field = _TABLES[name][key]
            if field is None:
                continue
            converted = _field_value(src, name, key, field, value)
            if field in kwargs and kwargs[field] != converted:
                raise CardError(
                    f"{src}: {name}.{key} = {_shown(value)} differs from {where[field]} = "
                    f"{_shown(kwargs[field])}: the experiment has one seed, so give one of them "
                    "or the same value in both"
                )
            kwargs[field] = converted
            where[field] = f"{name}.{key}"

    demos = data.get("demonstrations", {})
    if "n_trajectories" in demos:
        if "coverage" in demos:
            raise CardError(
                f"{src}: demonstrations.coverage = {_shown(demos['coverage'])} and "
                f"demonstrations.n_trajectories = {_shown(demos['n_trajectories'])} are two "
                "different designs: give either coverage, or n_trajectories and horizon"
            )
        if "horizon" not in demos:
            raise CardError(
                f"{src}: demonstrations.n_trajectories = {_shown(demos['n_trajectories'])} needs "
                "demonstrations.horizon, an int >= 1 (steps per rollout)"
            )
        kwargs["coverage"] = None
    elif "horizon" in demos:
        raise CardError(
            f"{src}: demonstrations.horizon = {_shown(demos['horizon'])} applies to trajectories "
            "only: give demonstrations.n_trajectories too, or remove horizon"
        )
    n_features = kwargs.get("n_features", GridworldExperiment.n_features)
    weights = kwargs.get("w_true")
    if weights is not None and len(weights) != n_features:
        raise CardError(
            f"{src}: truth.weights = {_shown(list(weights))} has {len(weights)} weights: expected "
            f"one per feature, world.n_features = {n_features}"
        )
    try:
        experiment = GridworldExperiment(**kwargs)
    except ParameterError as exc:  # settings that only conflict with each other
        raise CardError(f"{src}: {exc}") from None

    return Card(path=path, experiment=experiment, png=_output_png(src, data.get("output", {})))


def _output_png(src: str, output: dict) -> Path | None:
    for key in output:
        if key != "png":
            raise CardError(
                f"{src}: unknown key output.{key} = {_shown(output[key])}: the keys of "
                "[output] are png"
            )
    if "png" not in output:
        return None
    value = output["png"]
    if not isinstance(value, str) or not value.strip():
        raise _fail(src, "output", "png", value, "a non-empty string (a file path)")
    return Path(value)


def _navigation_card(path: Path, data: dict[str, Any]) -> Card:
    """A ``kind = "navigation"`` card: its ``[output]`` here, the rest by the navigation
    experiment's own reader."""
    src = str(path)
    output = data.get("output", {})
    if not isinstance(output, dict):
        raise CardError(
            f"{src}: output = {_shown(output)} ({_type_name(output)}) is not allowed: "
            "expected the table [output]"
        )
    png = _output_png(src, output)
    return Card(path=path, experiment=experiment_from_tables(data, source=src), png=png)


def load_card(path: str | PathLike[str]) -> GridworldExperiment | NavigationExperiment:
    """The experiment of a model card; :func:`read_card` for the output options too.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    GridworldExperiment or NavigationExperiment

    Raises
    ------
    CardError
        See :func:`read_card`.
    """
    return read_card(path).experiment


def _toml_value(value) -> str:
    if isinstance(value, bool):  # pragma: no cover - no boolean settings
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"no TOML form for {value!r}")  # pragma: no cover


def dump_card(exp: GridworldExperiment, *, png: str | PathLike[str] | None = None) -> str:
    """The TOML text of a card that :func:`load_card` reads back as ``exp``.

    Settings that are None (an optional setting left at its default) are left out.

    Parameters
    ----------
    exp : GridworldExperiment
    png : str or path-like, optional
        ``[output] png``.

    Returns
    -------
    str
    """
    if not isinstance(exp, GridworldExperiment):
        raise ParameterError(f"`exp` must be a GridworldExperiment, got {type(exp).__name__}")
    fixed = {("world", "kind"): WORLD_KINDS[0]}
    lines: list[str] = []
    for name, keys in _TABLES.items():
        body = []
        for key, field in keys.items():
            if key == "random_seed":  # world.seed already holds the one seed
                continue
            if field is None:
                value = fixed.get((name, key))
                if name == "output" and png is not None:
                    value = os.fspath(png)
            else:
                value = getattr(exp, field)
                if field in _QUIET and value == _DEFAULTS[field]:
                    continue  # a setting of another likelihood or method, at its default
            if field == "fit_options":
                inner = ", ".join(f"{k} = {_toml_value(v)}" for k, v in value)
                body.append(f"{key} = {{{inner}}}")
            elif value is not None:
                body.append(f"{key} = {_toml_value(value)}")
        if body:
            lines += [f"[{name}]", *body, ""]
    return "\n".join(lines)
