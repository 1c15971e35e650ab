"""A study: many fits of one kind, described by one frozen, validated configuration (a card).

A :class:`Study` names fixed :class:`TaskSettings`, the **axes** (settings that vary, each
with its values) and the **methods** (what fits: a likelihood and a fitting method, with
settings of their own). The tasks are the product of the axes' values times the
replicates (:func:`~pm_birl.experiments.study.tasks.expand`).

A study card is a TOML file::

    [study]
    name = "survey"
    replicates = 10        # the `replicate` axis, always last
    seed = 0               # the one seed of the study

    [settings]             # every task's fixed settings (TaskSettings fields)
    size = 8
    beta = 5.0

    [axes]                 # the settings that vary; `method` is required
    method = ["birl", "brex", "avril"]
    n_features = [2, 4, 8]
    coverage = [0.25, 0.5, 0.75, 1.0]

    [methods.policy_walk]  # optional: override (or define) a method
    draws = 2000

Every check runs when the study is built, before any world is made or model compiled: an
unknown table, key or axis, an empty axis, a bad value (named by ``axes.NAME[i]``), an
unknown method, a likelihood/method combination that cannot run, and settings that do
not fit together (e.g. both ``coverage`` and ``n_trajectories``, ``n_trajectories`` with
the pairs design, or a combination of axis values whose world would not fit in memory)
raise :class:`~pm_birl.errors.ParameterError` (keyword construction) or
:class:`~pm_birl.errors.CardError` (a card: the message starts with the file's path).
A method's own ``options`` are checked by the method, when its first task fits: a
rejected option makes those tasks fail (recorded with the error), not the study.
"""

from __future__ import annotations

import itertools
import os
import tomllib
from collections.abc import Mapping
from os import PathLike
from pathlib import Path
from typing import Annotated, Any, ClassVar

import numpy as np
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
    finite_numbers,
    integer,
    number,
    optional,
    shown,
)
from pm_birl.fitting.fit import METHODS
from pm_birl.priors import PRIORS

__all__ = [
    "AXES",
    "DESIGNS",
    "METHOD_PRESETS",
    "PREFERENCE_SOURCES",
    "MethodSpec",
    "Study",
    "TaskSettings",
    "load_study",
]

#: How Boltzmann and trajectory methods see "coverage": ``"pairs"`` (a ``coverage`` fraction
#: of the states, each with one isolated expert action) or ``"trajectories"`` (whole expert
#: trajectories of ``horizon`` steps, drawn until that fraction of the states is visited).
DESIGNS = ("pairs", "trajectories")
#: Where the preference methods' ranked trajectories come from: ``"ranked"`` (rollouts of
#: the mixed rationalities ``rollout_betas``) or ``"random"`` (the uniform random policy).
PREFERENCE_SOURCES = ("ranked", "random")
#: Likelihood -> the fitting methods that run on it.
METHODS_OF = {
    "boltzmann": METHODS,
    "preference": ("nuts", "map", "advi"),
    "trajectory": ("map", "nuts", "advi", "policy_walk"),
}
_SCALE = number(f"a finite number > 0 and <= {MAX_MAGNITUDE:g}", gt=0.0, le=MAX_MAGNITUDE)
_COUNT = integer(1)
_FRACTION = number("a number in (0, 1]", gt=0.0, le=1.0)


class TaskSettings(Config):
    """The settings of one study task that do not belong to a method.

    Parameters
    ----------
    size : int, default 8
        Side of the grid world.
    n_features : int, default 4
        Cell types (reward weights) of the grid world.
    slip, discount : float, default 0.1, 0.95
    coverage : float or None, default 0.5
        Fraction of the (non-terminal) states the data cover, in ``(0, 1]`` (see
        :data:`DESIGNS`); None with ``n_trajectories``.
    n_trajectories : int, optional
        The amount of data as a number of trajectories of ``horizon`` steps (expert
        trajectories, or ranked rollouts for the preference methods) instead of
        ``coverage``; needs ``design = "trajectories"``.
    horizon : int, default 20
        Steps per trajectory (trajectory design, preference rollouts).
    design : {"pairs", "trajectories"}, default "pairs"
    preferences : {"ranked", "random"}, default "ranked"
    rollout_betas : sequence of float, default (0.2, 1.0, 5.0, 50.0)
        Rationalities of the ranked rollouts (rollout ``i`` uses ``rollout_betas[i % len]``).
    n_pairs : int, optional
        Preferences kept (a random sample of the ordered pairs); None for all of them.
    expert_beta : float, optional
        Rationality of a Boltzmann expert; None for the optimal expert.
    beta : float, default 5.0
        Rationality assumed by the likelihoods (and of the data's Boltzmann expert when
        ``expert_beta`` is set to it).
    prior : {"normal", "laplace", "uniform"}, default "normal"
    prior_scale : float, default 1.0
    draws, tune, chains : int, default 1000, 1000, 4
        MCMC settings (NUTS, PolicyWalk).
    cores : int, optional
        Chains run in parallel inside one task; None for PyMC's default.
    """

    size: integer(2) = 8
    n_features: _COUNT = 4
    slip: UNIT = 0.1
    discount: UNIT = 0.95
    coverage: optional(_FRACTION, "with n_trajectories") = 0.5
    n_trajectories: optional(_COUNT, "the amount of data is `coverage`") = None
    horizon: _COUNT = 20
    design: choice(DESIGNS) = "pairs"
    preferences: choice(PREFERENCE_SOURCES) = "ranked"
    rollout_betas: finite_numbers("a non-empty 1-D sequence of finite numbers > 0", gt=0.0) = (
        0.2,
        1.0,
        5.0,
        50.0,
    )
    n_pairs: optional(_COUNT, "every strictly ordered pair") = None
    expert_beta: optional(_SCALE, "the optimal expert") = None
    beta: _SCALE = 5.0
    prior: choice(tuple(PRIORS)) = "normal"
    prior_scale: _SCALE = 1.0
    draws: _COUNT = 1000
    tune: integer(0) = 1000
    chains: _COUNT = 4
    cores: optional(_COUNT, "PyMC's default") = None

    @model_validator(mode="after")
    def _consistent(self) -> TaskSettings:
        from pm_birl.worlds.grid import check_grid_memory

        check_grid_memory(self.size, self.n_features)
        if (self.coverage is None) == (self.n_trajectories is None):
            raise ParameterError(
                f"give the amount of data as either `coverage` (got {self.coverage!r}) or "
                f"`n_trajectories` (got {self.n_trajectories!r}), not both or neither: set "
                "the other to None"
            )
        if self.n_trajectories is not None and self.design != "trajectories":
            raise ParameterError(
                f"`n_trajectories` = {self.n_trajectories} counts trajectories: it needs "
                f"`design` = 'trajectories', got {self.design!r}"
            )
        return self


class MethodSpec(Config):
    """What fits in one method of a study: a likelihood, a fitting method and their settings.

    ``draws``, ``tune``, ``chains``, ``prior`` and ``prior_scale`` override the study's
    :class:`TaskSettings` for this method (None: the study's value). ``options`` are the
    method's own keywords (:func:`pm_birl.fit`, e.g. ``delta`` and ``n_steps`` for
    PolicyWalk), checked by the method; ``iterations`` are the rounds of the
    trajectory-sample fit.
    """

    likelihood: choice(tuple(METHODS_OF))
    method: choice(METHODS)
    options: FitOptions = ()
    iterations: _COUNT = 10
    draws: optional(_COUNT, "the study's") = None
    tune: optional(integer(0), "the study's") = None
    chains: optional(_COUNT, "the study's") = None
    prior: optional(choice(tuple(PRIORS)), "the study's") = None
    prior_scale: optional(_SCALE, "the study's") = None

    @model_validator(mode="after")
    def _runs(self) -> MethodSpec:
        allowed = METHODS_OF[self.likelihood]
        if self.method not in allowed:
            raise ParameterError(
                f"`method` = {self.method!r} cannot fit the {self.likelihood!r} likelihood: "
                f"expected one of {list(allowed)}"
            )
        return self

    @property
    def is_mcmc(self) -> bool:
        """Whether the draws form Markov chains (NUTS, PolicyWalk)."""
        return self.method in ("nuts", "policy_walk")


#: The methods a study can name without defining them: the survey's BIRL (Boltzmann
#: likelihood, NUTS), B-REX (Bradley--Terry preferences, NUTS) and AVRIL, and every other
#: method and likelihood of :func:`pm_birl.fit` and :func:`pm_birl.fit_trajectory_birl`.
METHOD_PRESETS: dict[str, dict[str, Any]] = {
    "birl": {"likelihood": "boltzmann", "method": "nuts"},
    "policy_walk": {
        "likelihood": "boltzmann",
        "method": "policy_walk",
        "prior": "uniform",
        "prior_scale": 2.0,
        "options": {"delta": 0.05, "n_steps": 50},
    },
    "map": {"likelihood": "boltzmann", "method": "map"},
    "advi": {"likelihood": "boltzmann", "method": "advi", "options": {"n": 10_000}},
    "avril": {"likelihood": "boltzmann", "method": "avril", "options": {"reward": "linear"}},
    "brex": {"likelihood": "preference", "method": "nuts"},
    "brex_map": {"likelihood": "preference", "method": "map"},
    "brex_advi": {"likelihood": "preference", "method": "advi", "options": {"n": 10_000}},
    "trajectory": {"likelihood": "trajectory", "method": "map"},
    "trajectory_nuts": {"likelihood": "trajectory", "method": "nuts"},
}

#: Settings a study may vary (``method`` is required; ``replicate`` comes from
#: ``replicates``).
AXES = ("method",) + tuple(name for name in TaskSettings.model_fields if name != "cores")


def _plain(value):
    """NumPy arrays and scalars as the Python lists and numbers they hold."""
    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def _as_tuple(name: str, values) -> tuple:
    values = _plain(values)  # e.g. coverage = np.linspace(0.25, 1.0, 4)
    if isinstance(values, str | bytes) or not isinstance(values, list | tuple):
        raise ParameterError(
            f"`axes.{name}` must be a non-empty list of values, got {shown(values)}"
        )
    if not values:
        raise ParameterError(f"`axes.{name}` is empty: give at least one value")
    out = tuple(tuple(v) if isinstance(v, list) else v for v in values)
    seen = set()
    for i, v in enumerate(out):
        if v is None:
            raise ParameterError(
                f"`axes.{name}[{i}]` = None: an axis value cannot be None (a study card, "
                f"which has no null, could not hold it); leave `{name}` out of the axes for "
                "its default"
            )
        key = repr(v)
        if key in seen:
            raise ParameterError(f"`axes.{name}[{i}]` = {shown(v)} repeats an earlier value")
        seen.add(key)
    return out


class Study(Config):
    """A study: fixed settings, axes and methods (see the module notes).

    Parameters
    ----------
    name : str
        Name of the study (and of its result files).
    axes : mapping of str to list
        The varying settings in order, each with its values: ``method`` (labels of
        :data:`METHOD_PRESETS` or of ``methods``) and any of the :class:`TaskSettings`
        fields. The tasks are the product of the values, times ``replicates``.
    replicates : int, default 1
        Replicates of every configuration (the last axis, ``replicate``): each draws its
        own world layout, true reward and data.
    seed : int, default 0
        The one seed: every world, reward, data set and fit derives its stream from it,
        the replicate and the settings that make it (see
        :mod:`~pm_birl.experiments.study.tasks`).
    fixed : mapping, optional
        The fixed :class:`TaskSettings` of every task (the card's ``[settings]`` table;
        the defaults for the rest).
    methods : mapping of str to mapping, optional
        Method labels defined or overridden here: ``{label: {likelihood, method, options,
        iterations, draws, tune, chains, prior, prior_scale}}``; a preset label's entry
        updates the preset.

    Raises
    ------
    ParameterError
        For anything that cannot run (see the module notes), before any fit.
    """

    name: Annotated[str, Strict(), Expect("a non-empty string without '/'")] = "study"
    axes: Annotated[
        tuple[tuple[str, tuple], ...],
        Expect("a mapping of axis names to non-empty lists of values"),
    ]
    replicates: _COUNT = 1
    seed: integer(0) = 0
    fixed: Annotated[
        tuple[tuple[str, Any], ...], Expect("a mapping of TaskSettings names to values")
    ] = ()
    methods: Annotated[
        tuple[tuple[str, MethodSpec], ...],
        Expect("a mapping of method labels to mappings of MethodSpec settings"),
    ] = ()

    card_tables: ClassVar[dict] = {}

    @model_validator(mode="before")
    @classmethod
    def _pairs(cls, data):
        if not isinstance(data, Mapping):
            return data
        data = dict(data)
        if "axes" not in data:
            raise ParameterError(
                "`axes` is missing: give the settings that vary, `method` at least, e.g. "
                "axes={'method': ['birl', 'avril']}"
            )
        axes = data.get("axes")
        if isinstance(axes, Mapping):
            data["axes"] = tuple((str(k), _as_tuple(str(k), v)) for k, v in axes.items())
        fixed = data.get("fixed")
        if isinstance(fixed, Mapping):
            names = (
                set(fixed) | {n for n, _ in data["axes"]} if isinstance(axes, Mapping) else set()
            )

            def implied(k) -> bool:  # None as a card says it: by leaving the key out
                field = TaskSettings.model_fields.get(str(k))
                return (field is not None and field.default is None) or (
                    k == "coverage" and "n_trajectories" in names
                )

            data["fixed"] = tuple(
                (str(k), tuple(v) if isinstance(v, list) else v)
                for k, v in ((k, _plain(v)) for k, v in fixed.items())
                if not (v is None and implied(k))
            )
        methods = data.get("methods")
        if isinstance(methods, Mapping):
            data["methods"] = tuple(_method_spec(str(k), v) for k, v in methods.items())
        return data

    @model_validator(mode="after")
    def _valid(self) -> Study:
        if not self.name or "/" in self.name:
            raise ParameterError(
                f"`name` must be a non-empty string without '/', got {self.name!r}"
            )
        names = [n for n, _ in self.axes]
        if "cores" in names:
            raise ParameterError(
                "`axes.cores`: cores is a machine setting, not an axis: set it in `settings`"
            )
        unknown = [n for n in names if n not in AXES]
        if unknown:
            raise ParameterError(
                f"unknown axis `axes.{unknown[0]}`: a study can vary {list(AXES)} (and "
                "`replicate`, set by `replicates`)"
            )
        if "method" not in names:
            raise ParameterError("`axes.method` is missing: name the methods to compare")
        fixed = dict(self.fixed)
        both = [n for n in names if n in fixed]
        if both:
            raise ParameterError(
                f"`{both[0]}` is both a fixed setting (`settings.{both[0]}` = "
                f"{shown(fixed[both[0]])}) and an axis (`axes.{both[0]}`): give it in one place"
            )
        if "coverage" in fixed | dict(self.axes) and "n_trajectories" in fixed | dict(self.axes):
            where = {
                n: "axes" if n in names else "settings" for n in ("coverage", "n_trajectories")
            }
            raise ParameterError(
                f"both `{where['coverage']}.coverage` and `{where['n_trajectories']}."
                "n_trajectories` are given: the amount of data is either a fraction of the "
                "states (coverage) or a number of trajectories (n_trajectories), give one"
            )
        for i, label in enumerate(dict(self.axes)["method"]):
            if not isinstance(label, str) or label not in self.method_specs:
                raise ParameterError(
                    f"`axes.method[{i}]` = {shown(label)} is not a method: expected one of "
                    f"{sorted(self.method_specs)} (or define it in `methods`, a card's "
                    "[methods.LABEL] table)"
                )
        try:
            TaskSettings(**self._fixed_with({}))
        except ParameterError as exc:
            try:  # fixed settings that need an axis (e.g. its smaller size)
                TaskSettings(**self._fixed_with(self._first_values()))
            except ParameterError:
                raise ParameterError(f"`settings` (the fixed settings): {exc}") from None
        for axis, values in self.axes:  # each value on its own
            if axis == "method":
                continue
            for i, v in enumerate(values):
                try:
                    TaskSettings(**self._fixed_with({axis: v}))
                except ParameterError as exc:
                    try:  # a value that needs the other axes (e.g. a smaller n_features)
                        TaskSettings(**self._fixed_with(self._first_values() | {axis: v}))
                    except ParameterError:
                        raise ParameterError(f"`axes.{axis}[{i}]` = {shown(v)}: {exc}") from None
        for combo in self.configurations():  # every combination of the axes
            try:
                settings = self.task_settings(combo)
            except ParameterError as exc:
                where = ", ".join(f"{k} = {shown(v)}" for k, v in combo.items())
                raise ParameterError(
                    f"`axes`: the combination {where} cannot run: {exc}"
                ) from None
            self._check_method(self.method_specs[combo["method"]], settings, combo)
        return self

    def _first_values(self) -> dict[str, Any]:
        return {n: v[0] for n, v in self.axes if n != "method"}

    def _fixed_with(self, values: Mapping[str, Any]) -> dict[str, Any]:
        out = dict(self.fixed) | dict(values)
        if "n_trajectories" in out and "coverage" not in out:
            out["coverage"] = None
        if "n_trajectories" in out and "design" not in out:
            out["design"] = "trajectories"
        return out

    @staticmethod
    def _check_method(spec: MethodSpec, settings: TaskSettings, combo) -> None:
        where = ", ".join(f"{k}={v!r}" for k, v in combo.items())
        if spec.method == "policy_walk" and spec.likelihood == "boltzmann":
            prior = spec.prior or settings.prior
            if prior != "uniform" and "rmax" not in dict(spec.options):
                raise ParameterError(
                    f"method {combo['method']!r} ({where}): PolicyWalk with the {prior!r} "
                    "prior needs `rmax` in its options (the lattice fills [-rmax, rmax]^K); "
                    "use prior = 'uniform' or give options.rmax"
                )

    # --- views -------------------------------------------------------------------------
    @property
    def method_specs(self) -> dict[str, MethodSpec]:
        """Every method label this study can name: the presets updated by ``methods``."""
        out = {label: MethodSpec(**preset) for label, preset in METHOD_PRESETS.items()}
        out.update(dict(self.methods))
        return out

    @property
    def axis_names(self) -> tuple[str, ...]:
        """The axes in order, ``replicate`` last."""
        return tuple(n for n, _ in self.axes) + ("replicate",)

    @property
    def coords(self) -> dict[str, tuple]:
        """Each axis's values, ``replicate`` = ``0 .. replicates - 1`` last."""
        return dict(self.axes) | {"replicate": tuple(range(self.replicates))}

    def configurations(self) -> list[dict[str, Any]]:
        """Every combination of the axes' values (without the replicate), in card order."""
        names = [n for n, _ in self.axes]
        return [
            dict(zip(names, vs, strict=True))
            for vs in itertools.product(*dict(self.axes).values())
        ]

    def task_settings(self, combo: Mapping[str, Any]) -> TaskSettings:
        """The :class:`TaskSettings` of one combination of the axes (``method`` aside),
        with the method's overrides."""
        spec = self.method_specs[combo["method"]]
        values = self._fixed_with({k: v for k, v in combo.items() if k != "method"})
        for name in ("draws", "tune", "chains", "prior", "prior_scale"):
            value = getattr(spec, name)
            if value is not None:
                values[name] = value
        return TaskSettings(**values)

    @property
    def n_tasks(self) -> int:
        """Number of tasks: the product of the axes' lengths times ``replicates``."""
        n = self.replicates
        for _, values in self.axes:
            n *= len(values)
        return n

    def to_tables(self) -> dict[str, Any]:
        """The card of this study (see :func:`load_study`)."""
        out: dict[str, Any] = {
            "study": {"name": self.name, "replicates": self.replicates, "seed": self.seed}
        }
        if self.fixed:
            out["settings"] = {k: list(v) if isinstance(v, tuple) else v for k, v in self.fixed}
        out["axes"] = {
            k: [list(v) if isinstance(v, tuple) else v for v in vs] for k, vs in self.axes
        }
        if self.methods:
            out["methods"] = {
                label: {
                    k: (dict(v) if k == "options" else v)
                    for k, v in spec.settings().items()
                    # options always: an empty table clears a preset's options
                    if k == "options" or (v is not None and not (k == "iterations" and v == 10))
                }
                for label, spec in self.methods
            }
        return out

    def to_toml(self) -> str:
        """The card as TOML text."""
        return tomli_w.dumps(self.to_tables())


def _method_spec(label: str, value) -> tuple[str, MethodSpec]:
    if not isinstance(value, Mapping):
        raise ParameterError(
            f"`methods.{label}` must be a table of method settings, got {shown(value)}"
        )
    base = dict(METHOD_PRESETS.get(label, {}))
    if "likelihood" in value and "method" not in value and label in METHOD_PRESETS:
        base.pop("method")
    missing = [k for k in ("likelihood", "method") if k not in base | dict(value)]
    if missing:
        raise ParameterError(
            f"`methods.{label}` needs `{missing[0]}`: a label that is not one of "
            f"{sorted(METHOD_PRESETS)} defines its `likelihood` (one of {list(METHODS_OF)}) "
            f"and its `method` (one of {list(METHODS)})"
        )
    try:
        return label, MethodSpec(**(base | dict(value)))
    except ParameterError as exc:
        raise ParameterError(f"`methods.{label}`: {exc}") from None


_TABLES = {
    "study": ("name", "replicates", "seed"),
    "settings": None,
    "axes": None,
    "methods": None,
}


def load_study(path: str | PathLike[str]) -> Study:
    """Read a study card (TOML; see the module notes).

    Raises
    ------
    CardError
        The file is missing or not TOML, holds an unknown table or key, or describes a study
        that cannot run; the message starts with the file's path (as given) and names the
        entry.
    """
    path = Path(os.fspath(path))
    source = str(path)
    try:
        with path.open("rb") as fh:
            tables = tomllib.load(fh)
    except FileNotFoundError:
        raise CardError(f"{source}: no such study card") from None
    except IsADirectoryError:
        raise CardError(f"{source}: is a directory, not a study card") from None
    except OSError as exc:
        raise CardError(f"{source}: cannot read the study card: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise CardError(f"{source}: not a TOML file ({exc})") from None
    except UnicodeDecodeError as exc:  # tomllib decodes the bytes as UTF-8 first
        raise CardError(f"{source}: not a TOML file (not UTF-8 text: {exc})") from None
    for name, body in tables.items():
        if name not in _TABLES:
            raise CardError(
                f"{source}: unknown table [{name}]: a study card holds only the tables "
                f"{', '.join(f'[{t}]' for t in _TABLES)}"
            )
        if not isinstance(body, Mapping):
            raise CardError(f"{source}: {name} = {shown(body)} must be the table [{name}]")
    study = tables.get("study", {})
    for key in study:
        if key not in _TABLES["study"]:
            raise CardError(
                f"{source}: unknown key study.{key} = {shown(study[key])}: the keys of "
                f"[study] are {', '.join(_TABLES['study'])}"
            )
    if "axes" not in tables:
        raise CardError(f"{source}: the table [axes] is missing: a study must vary `method`")
    try:
        return Study(
            **study,
            axes=tables["axes"],
            fixed=tables.get("settings", {}),
            methods=tables.get("methods", {}),
        )
    except ParameterError as exc:
        raise CardError(f"{source}: {exc}") from None
