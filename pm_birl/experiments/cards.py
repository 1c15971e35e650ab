"""Model cards: an experiment written down as a TOML file.

A card fixes every setting of an experiment and where its picture goes; ``pm-birl fit
CARD`` runs one. A card with ``[world] kind = "navigation"`` describes a
:class:`~pm_birl.experiments.navigation.NavigationExperiment` (learning a navigation
behaviour on a controller graph; its tables are
:data:`~pm_birl.experiments.navigation.CARD_TABLES`, read by
:func:`~pm_birl.experiments.navigation.experiment_from_tables`, plus ``[output] png``).
A card with ``[world] kind = "airport"`` describes an
:class:`~pm_birl.experiments.airport.AirportExperiment` (the busy-airport behaviours
learned in a moving crowd and run closed-loop, ``models/airport*.toml``; its tables are
:data:`~pm_birl.experiments.airport.CARD_TABLES`, read by
:func:`~pm_birl.experiments.airport.experiment_from_tables`, plus ``[output] png``).
Every other card describes a :class:`~pm_birl.experiments.GridworldExperiment`; its
tables and keys (every key is optional unless marked *required*; an absent key takes the
:class:`~pm_birl.experiments.GridworldExperiment` default shown):

``[world]``
    ``kind`` (*required*, ``"gridworld"``, ``"navigation"`` or ``"airport"``), ``size``
    (int >= 2, 8), ``n_features`` (int >= 1, 4), ``slip`` (number in [0, 1), 0.1),
    ``discount`` (number in [0, 1), 0.95), ``seed`` (int >= 0, 0).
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

The tables and keys are :data:`pm_birl.experiments.gridworld.CARD_TABLES`, each key
validated by the field it sets (:mod:`pm_birl.experiments.schema`: a card is the same
schema as the experiment, read from TOML tables). Integers must be written as integers
(``size = 8``, not ``8.0``); a number may be written as an integer (``slip = 0``).
Anything else -- an unknown table or key, a value
of the wrong type or out of range, an unsupported ``kind`` or ``likelihood``, a file
that is not TOML -- raises :class:`CardError`, whose message names the file, the
``table.key``, the value and what is allowed.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import tomli_w

from pm_birl.errors import CardError, ParameterError
from pm_birl.experiments.airport import AirportExperiment
from pm_birl.experiments.gridworld import LIKELIHOODS, GridworldExperiment
from pm_birl.experiments.navigation import NavigationExperiment
from pm_birl.experiments.schema import not_allowed

__all__ = [
    "CardError",
    "Card",
    "WORLD_KINDS",
    "LIKELIHOODS",
    "read_card",
    "load_card",
    "dump_card",
]

#: Supported ``world.kind`` values, and the configuration each card kind describes (see
#: ``docs/behaviours.md`` and ``models/nav-*.toml`` for the navigation cards).
EXPERIMENTS: dict[str, type[GridworldExperiment | NavigationExperiment | AirportExperiment]] = {
    "gridworld": GridworldExperiment,
    "navigation": NavigationExperiment,
    "airport": AirportExperiment,
}
#: The experiments a card can describe.
Experiment = GridworldExperiment | NavigationExperiment | AirportExperiment
WORLD_KINDS = tuple(EXPERIMENTS)


@dataclass(frozen=True)
class Card:
    """A model card read by :func:`read_card`.

    Attributes
    ----------
    path : pathlib.Path
        The card file.
    experiment : GridworldExperiment, NavigationExperiment or AirportExperiment
        The experiment it describes (a navigation experiment for ``kind = "navigation"``,
        an airport experiment for ``kind = "airport"``).
    png : pathlib.Path or None
        ``[output] png``, as written (relative paths are relative to the current
        directory when the picture is written); None when absent.
    """

    path: Path
    experiment: Experiment
    png: Path | None = None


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


def _kind(src: str, data: dict[str, Any]) -> str:
    """``world.kind``, checked before the card's tables are."""
    world = data.get("world", {})
    if not isinstance(world, dict):
        raise CardError(f"{src}: {not_allowed('world', world, 'the table [world]')}")
    if "kind" not in world:
        raise CardError(
            f"{src}: world.kind is missing: a model card must give [world] kind, one of "
            f"{list(WORLD_KINDS)}"
        )
    kind = world["kind"]
    if not isinstance(kind, str) or kind not in EXPERIMENTS:
        raise CardError(f"{src}: {not_allowed('world.kind', kind, f'one of {list(WORLD_KINDS)}')}")
    return kind


def _output_png(src: str, output) -> Path | None:
    if not isinstance(output, dict) or "png" not in output:
        return None  # a bad [output] table is reported by the experiment's tables
    value = output["png"]
    if not isinstance(value, str) or not value.strip():
        raise CardError(
            f"{src}: {not_allowed('output.png', value, 'a non-empty string (a file path)')}"
        )
    return Path(value)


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
    experiment = EXPERIMENTS[_kind(src, data)].from_tables(data, source=src)
    return Card(path=path, experiment=experiment, png=_output_png(src, data.get("output")))


def load_card(path: str | PathLike[str]) -> Experiment:
    """The experiment of a model card; :func:`read_card` for the output options too.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    GridworldExperiment, NavigationExperiment or AirportExperiment

    Raises
    ------
    CardError
        See :func:`read_card`.
    """
    return read_card(path).experiment


def dump_card(exp: Experiment, *, png: str | PathLike[str] | None = None) -> str:
    """The TOML text of a card that :func:`load_card` reads back as ``exp``.

    Settings that are None (an optional setting left at its default) are left out, and so
    are a grid-world experiment's settings of another likelihood or method at their
    defaults; the TOML is written by ``tomli_w``.

    Parameters
    ----------
    exp : GridworldExperiment, NavigationExperiment or AirportExperiment
    png : str or path-like, optional
        ``[output] png``.

    Returns
    -------
    str
    """
    if not isinstance(exp, Experiment):
        raise ParameterError(
            "`exp` must be a GridworldExperiment, a NavigationExperiment or an "
            f"AirportExperiment, got {type(exp).__name__}"
        )
    tables = exp.to_tables()
    if png is not None:
        tables["output"] = {"png": os.fspath(png)}
    return tomli_w.dumps(tables)
