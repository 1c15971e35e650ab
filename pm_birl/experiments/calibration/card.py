"""A calibration: simulation-based calibration (SBC) of one likelihood and one sampler, as a card.

A :class:`Calibration` names the likelihood (``boltzmann``, ``preference``,
``trajectory``), the fitting method (``nuts``, ``policy_walk``), the world, the amount of
data, ``beta`` and the prior, the number of simulations, the sampler settings, the seed
and a **variant**: ``"none"`` fits the model that simulated the data (the ranks must be
uniform); the others fit a deliberately wrong model, for the power check (the ranks must
not be uniform):

* ``"double_beta"``: the fit assumes twice the simulating ``beta``;
* ``"wrong_discount"``: the fit plans with ``fit_discount`` instead of the world's discount
  (Boltzmann and trajectory likelihoods);
* ``"drop_half"``: the fit silently sees only the first half of the data (Boltzmann pairs,
  preference pairs; not the trajectory likelihood, whose simulation is one expert choice);
* ``"no_likelihood"``: the fit drops the likelihood and samples the prior (NUTS only).

A calibration card is a TOML file::

    [calibration]
    name = "boltzmann"
    simulations = 200
    seed = 0
    variant = "none"       # or double_beta, wrong_discount, drop_half, no_likelihood
    max_draws = 99         # L: posterior draws kept per simulation, at most
    bins = 10              # of the chi-square test and the rank histograms

    [model]
    likelihood = "boltzmann"
    method = "nuts"
    beta = 2.0
    prior = "normal"
    prior_scale = 1.0

    [world]
    size = 3
    n_features = 2
    slip = 0.1
    discount = 0.9

    [data]
    n_demos = 20           # Boltzmann: demonstrated pairs

    [sampler]
    draws = 300
    tune = 300
    chains = 2

Every check runs when the card is read, before any model is built:
:func:`load_calibration` raises :class:`~pm_birl.errors.CardError` naming the file and the
``table.key``; keyword construction raises :class:`~pm_birl.errors.ParameterError`.
"""

from __future__ import annotations

import os
import tomllib
from os import PathLike
from pathlib import Path
from typing import Annotated, ClassVar

import tomli_w
from pydantic import Strict, model_validator

from pm_birl._validation import MAX_MAGNITUDE
from pm_birl.errors import CardError, ParameterError
from pm_birl.experiments.schema import (
    UNIT,
    Config,
    Expect,
    FitOptions,
    choice,
    integer,
    number,
    optional,
    same_names,
)
from pm_birl.priors import PRIORS

__all__ = ["LIKELIHOODS", "METHODS_OF", "VARIANTS", "Calibration", "load_calibration"]

#: The likelihoods a calibration can simulate from and fit.
LIKELIHOODS = ("boltzmann", "preference", "trajectory")
#: Likelihood -> the fitting methods that give posterior draws to rank (Markov chains).
METHODS_OF = {
    "boltzmann": ("nuts", "policy_walk"),
    "preference": ("nuts",),
    "trajectory": ("nuts", "policy_walk"),
}
#: ``"none"`` (the right model) and the deliberately wrong fits of the power check.
VARIANTS = ("none", "double_beta", "wrong_discount", "drop_half", "no_likelihood")
#: Variant -> the likelihoods it applies to.
_VARIANT_LIKELIHOODS = {
    "none": LIKELIHOODS,
    "double_beta": LIKELIHOODS,
    "wrong_discount": ("boltzmann", "trajectory"),
    "drop_half": ("boltzmann", "preference"),
    "no_likelihood": LIKELIHOODS,
}
_SCALE = number(f"a finite number > 0 and <= {MAX_MAGNITUDE:g}", gt=0.0, le=MAX_MAGNITUDE)
_COUNT = integer(1)


class Calibration(Config):
    """One simulation-based calibration (see the module notes).

    Parameters
    ----------
    name : str, default "calibration"
        Name of the calibration (and of its directory, ``calibrate-NAME``).
    likelihood : {"boltzmann", "preference", "trajectory"}
    method : {"nuts", "policy_walk"}, default "nuts"
        ``policy_walk`` for the Boltzmann and trajectory likelihoods.
    options : mapping, optional
        The method's own keywords (:func:`pm_birl.fit`, e.g. ``delta`` and ``n_steps`` of
        PolicyWalk).
    variant : {"none", "double_beta", "wrong_discount", "drop_half", "no_likelihood"}
    fit_discount : float, optional
        The discount the ``"wrong_discount"`` fit plans with; None: half the world's
        discount (0.9 for a world of discount 0). Not 0: a grid world's rewards depend on
        the state only, so at discount 0 every action of a state has the same ``Q*`` and
        the fit would simply drop the likelihood.
    simulations : int, default 200
        N, the number of simulations.
    seed : int, default 0
        Simulation ``i`` draws everything from ``SeedSequence(seed, spawn_key=(i,))``.
    max_draws : int, default 99
        L, the thinned posterior draws kept per simulation at most (ranks in ``0..L``).
    bins : int, default 10
        Bins of the chi-square test and of the rank histograms.
    size, n_features, slip, discount
        The grid world (one layout per simulation, from its seed).
    n_demos : int, default 20
        Boltzmann: demonstrated state-action pairs, states uniform over the live states.
    n_trajectories, horizon : int, default 8, 6
        Preference: uniformly random rollouts of ``horizon`` steps that the pairs compare;
        trajectory: candidate rollouts (the expert's choice among them is simulated).
    n_pairs : int, default 20
        Preference: pairs compared (random distinct trajectories, outcome simulated).
    beta : float, default 2.0
        The simulating rationality (the fit's too, but for ``"double_beta"``).
    prior : {"normal", "laplace", "uniform"}, default "normal"
    prior_scale : float, default 1.0
    draws, tune, chains : int, default 300, 300, 2
    """

    name: Annotated[str, Strict(), Expect("a non-empty string without '/'")] = "calibration"
    likelihood: choice(LIKELIHOODS)
    method: choice(("nuts", "policy_walk")) = "nuts"
    options: FitOptions = ()
    variant: choice(VARIANTS) = "none"
    fit_discount: optional(UNIT, "half the world's discount, or 0.9 for discount 0") = None
    simulations: _COUNT = 200
    seed: integer(0) = 0
    max_draws: integer(2) = 99
    bins: integer(2) = 10
    size: integer(2, 12) = 3
    n_features: _COUNT = 2
    slip: UNIT = 0.1
    discount: UNIT = 0.9
    n_demos: _COUNT = 20
    n_trajectories: integer(2) = 8
    horizon: _COUNT = 6
    n_pairs: _COUNT = 20
    beta: _SCALE = 2.0
    prior: choice(tuple(PRIORS)) = "normal"
    prior_scale: _SCALE = 1.0
    draws: _COUNT = 300
    tune: integer(0) = 300
    chains: _COUNT = 2

    card_tables: ClassVar[dict] = {
        "calibration": same_names("name", "simulations", "seed", "variant", "fit_discount",
                                  "max_draws", "bins"),
        "model": same_names("likelihood", "method", "options", "beta", "prior", "prior_scale"),
        "world": same_names("size", "n_features", "slip", "discount"),
        "data": same_names("n_demos", "n_trajectories", "horizon", "n_pairs"),
        "sampler": same_names("draws", "tune", "chains"),
    }  # fmt: skip
    card_required: ClassVar[tuple] = (("model", "likelihood"),)

    @model_validator(mode="after")
    def _consistent(self) -> Calibration:
        if not self.name or "/" in self.name:
            raise ParameterError(
                f"`name` must be a non-empty string without '/', got {self.name!r}"
            )
        allowed = METHODS_OF[self.likelihood]
        if self.method not in allowed:
            raise ParameterError(
                f"`method` = {self.method!r} cannot fit the {self.likelihood!r} likelihood in "
                f"a calibration: expected one of {list(allowed)}"
            )
        if self.variant == "drop_half" and self.likelihood == "trajectory":
            raise ParameterError(
                "`variant` = 'drop_half' does not apply to the 'trajectory' likelihood: a "
                "simulation has one expert choice (the model shares its generated set between "
                "expert trajectories, so a second choice could not be stored exactly), and "
                "there is no half of one choice to drop; expected one of "
                f"{[v for v, lk in _VARIANT_LIKELIHOODS.items() if 'trajectory' in lk]}"
            )
        if self.likelihood not in _VARIANT_LIKELIHOODS[self.variant]:
            raise ParameterError(
                f"`variant` = {self.variant!r} does not apply to the {self.likelihood!r} "
                f"likelihood: expected one of "
                f"{[v for v, lk in _VARIANT_LIKELIHOODS.items() if self.likelihood in lk]}"
            )
        if self.variant == "no_likelihood" and self.method != "nuts":
            raise ParameterError(
                f"`variant` = 'no_likelihood' samples the prior with NUTS: it needs "
                f"`method` = 'nuts', got {self.method!r}"
            )
        if self.fit_discount is not None and self.variant != "wrong_discount":
            raise ParameterError(
                f"`fit_discount` = {self.fit_discount!r} is the discount of the "
                f"'wrong_discount' variant: leave it out for `variant` = {self.variant!r}"
            )
        if self.variant == "drop_half" and self.data_size < 2:
            raise ParameterError(
                "`variant` = 'drop_half' keeps half the data: it needs at least 2 "
                f"{'pairs' if self.likelihood == 'preference' else 'demonstrations'}"
            )
        return self

    # --- what the store and the engine read ---------------------------------------------
    @property
    def axis_names(self) -> list[str]:
        """The one axis of a calibration's tasks."""
        return ["simulation"]

    @property
    def data_size(self) -> int:
        """The number of observations of one simulation: pairs, or expert choices."""
        return {"boltzmann": self.n_demos, "preference": self.n_pairs, "trajectory": 1}[
            self.likelihood
        ]

    @property
    def fit_beta(self) -> float:
        """The ``beta`` the fit assumes."""
        return 2.0 * self.beta if self.variant == "double_beta" else self.beta

    @property
    def fit_world_discount(self) -> float:
        """The discount the fit plans with."""
        if self.variant != "wrong_discount":
            return self.discount
        if self.fit_discount is not None:
            return self.fit_discount
        # half the discount (0 would be no likelihood at all on a grid world, whose
        # state-only rewards make every action of a state equal at discount 0)
        return self.discount / 2 if self.discount > 0 else 0.9

    @property
    def fit_size(self) -> int:
        """The observations the fit sees."""
        n = self.data_size
        return n // 2 if self.variant == "drop_half" else n

    def to_toml(self) -> str:
        """The card as TOML text (:func:`load_calibration` reads it back)."""
        tables = self.to_tables()
        if "options" in tables.get("model", {}):
            tables["model"]["options"] = dict(self.options)
        return tomli_w.dumps(tables)


def load_calibration(path: str | PathLike[str]) -> Calibration:
    """Read a calibration card (TOML; see the module notes).

    Parameters
    ----------
    path : path

    Returns
    -------
    Calibration

    Raises
    ------
    CardError
        The file is missing or not TOML, holds an unknown table or key, or a value out of
        its form; the message starts with the file's path and names the ``table.key``.
    """
    path = Path(os.fspath(path))
    source = str(path)
    try:
        with path.open("rb") as fh:
            tables = tomllib.load(fh)
    except FileNotFoundError:
        raise CardError(f"{source}: no such calibration card") from None
    except IsADirectoryError:
        raise CardError(f"{source}: is a directory, not a calibration card") from None
    except OSError as exc:
        raise CardError(
            f"{source}: cannot read the calibration card: {exc.strerror or exc}"
        ) from None
    except tomllib.TOMLDecodeError as exc:
        raise CardError(f"{source}: not a TOML file ({exc})") from None
    except UnicodeDecodeError as exc:
        raise CardError(f"{source}: not a TOML file (not UTF-8 text: {exc})") from None
    return Calibration.from_tables(tables, source=source)
