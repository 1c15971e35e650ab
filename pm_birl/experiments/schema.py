"""The one schema of experiment configurations and model cards, on pydantic v2.

An experiment configuration (:class:`~pm_birl.experiments.GridworldExperiment`,
:class:`~pm_birl.experiments.NavigationExperiment`) is a :class:`Config`: a frozen pydantic
model with ``extra="forbid"`` whose fields are typed with the constrained types below
(:func:`integer`, :func:`number`, :func:`choice`, :func:`optional`). Each type carries,
besides pydantic's own constraints, the allowed form as the messages state it
(:class:`Expect`). A model card is the same schema read from TOML tables: a configuration
class says in :attr:`Config.card_tables` which ``table.key`` of a card sets which field, and
:meth:`Config.from_tables` checks the tables, the keys and then the values with the same
validation as keyword construction.

Errors: pydantic's :class:`~pydantic.ValidationError` never leaves this module. A bad
keyword raises :class:`~pm_birl.errors.ParameterError` naming the field, the value and the
expected form; a bad card raises one :class:`~pm_birl.errors.CardError` naming the file,
the ``table.key``, the value (as TOML writes it) and the expected form.
"""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Mapping
from typing import Annotated, Any, ClassVar, Literal, Self

import numpy as np
import tomli_w
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    model_validator,
)

from pm_birl._validation import is_int
from pm_birl.errors import CardError, ParameterError, PMBirlError

__all__ = [
    "Config",
    "ExpertCardConfig",
    "Expect",
    "integer",
    "number",
    "choice",
    "optional",
    "finite_numbers",
    "FitOptions",
    "UNIT",
    "POSITIVE",
    "NON_NEGATIVE",
    "shown",
    "not_allowed",
    "CardValueError",
    "same_names",
]


@dataclasses.dataclass(frozen=True)
class Expect:
    """The allowed form of a field, as error messages state it.

    Attributes
    ----------
    text : str
        The allowed values, e.g. ``"an integer >= 1"``.
    none : str or None
        What None means, when None is allowed (an optional field); a card leaves such a
        key out instead, since TOML has no null.
    """

    text: str
    none: str | None = None

    @property
    def python(self) -> str:
        """The form of a keyword argument."""
        return self.text if self.none is None else f"None ({self.none}) or {self.text}"

    def card(self, default) -> str:
        """The form of a card value (a field whose default is None may be left out)."""
        if self.none is None or default is not None:
            return self.text
        return f"{self.text} (or leave the key out: {self.none})"


def _expect_in(metadata) -> Expect:
    """The last :class:`Expect` of an ``Annotated`` type's (or a field's) metadata."""
    return next(m for m in reversed(metadata) if isinstance(m, Expect))


def integer(lower: int, upper: int | None = None) -> Any:
    """An int (never a bool or a float) in ``[lower, upper]``."""
    bounds = {"ge": lower} if upper is None else {"ge": lower, "le": upper}
    text = f"an integer >= {lower}" if upper is None else f"an integer in [{lower}, {upper}]"
    return Annotated[int, Strict(), Field(**bounds), Expect(text)]


def number(text: str, **bounds: float) -> Any:
    """A finite float (an int is taken, a bool or a string is not) within ``bounds``
    (pydantic's ``gt``, ``ge``, ``lt``, ``le``); ``text`` states the allowed form."""
    return Annotated[float, Strict(), Field(allow_inf_nan=False, **bounds), Expect(text)]


def choice(options: tuple[str, ...], text: str | None = None) -> Any:
    """One of the strings ``options``."""
    return Annotated[Literal[options], Expect(text or f"one of {list(options)}")]


def optional(annotated, meaning: str) -> Any:
    """``annotated`` or None; ``meaning`` says what None stands for."""
    text = _expect_in(annotated.__metadata__).text
    return Annotated[annotated | None, Expect(text, none=meaning)]


def finite_numbers(text: str, **bounds: float) -> Any:
    """A non-empty tuple of finite floats within ``bounds`` (a list or an array is taken)."""
    item = Annotated[float, Strict(), Field(allow_inf_nan=False, **bounds)]
    return Annotated[tuple[item, ...], Field(min_length=1), Expect(text)]


def _sorted_options(v):
    """A mapping (or pairs) of fit options as pairs sorted by name; anything else as given."""
    pairs = list(v.items()) if isinstance(v, dict) else v
    if isinstance(pairs, list | tuple) and all(
        isinstance(p, list | tuple) and len(p) == 2 for p in pairs
    ):
        return tuple(sorted(((k, x) for k, x in pairs), key=lambda p: str(p[0])))
    return v


_OptionValue = (
    bool
    | Annotated[int, Strict()]
    | Annotated[float, Strict(), Field(allow_inf_nan=False)]
    | Annotated[str, Strict()]
)
#: Keywords of a fitting method: a mapping (or pairs) of names to numbers, strings or
#: booleans, stored as pairs sorted by name.
FitOptions = Annotated[
    tuple[tuple[Annotated[str, Strict(), Field(min_length=1)], _OptionValue], ...],
    BeforeValidator(_sorted_options),
    Expect("a mapping of option names to numbers, strings or booleans"),
]


#: A number in ``[0, 1)`` (slip, discount).
UNIT = number("a number in [0, 1)", ge=0.0, lt=1.0)
#: A finite number ``> 0``.
POSITIVE = number("a finite number > 0", gt=0.0)
#: A finite number ``>= 0``.
NON_NEGATIVE = number("a finite number >= 0", ge=0.0)


# --- messages ---------------------------------------------------------------------------
def shown(value) -> str:
    """``value`` as TOML writes it, for messages (a table is ``{...}``)."""
    if isinstance(value, Mapping):
        return "{...}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(shown(v) for v in value) + "]"
    try:
        return tomli_w.dumps({"v": value}).removeprefix("v = ").rstrip("\n")
    except TypeError:  # not a TOML value (a keyword argument of any type)
        return repr(value)


def _type_name(value) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if is_int(value):
        return "an integer"
    if isinstance(value, numbers.Real):
        return "a float"
    for kind, name in ((str, "a string"), (list, "an array"), (Mapping, "a table")):
        if isinstance(value, kind):
            return name
    return type(value).__name__


@dataclasses.dataclass(frozen=True)
class _Problem:
    """The first error of a validation: a field's value, an unknown field, or a
    consistency check between fields (``error``)."""

    field: str | None
    index: int | None = None
    value: Any = None
    error: PMBirlError | None = None
    unknown: bool = False


def _first_problem(exc: ValidationError, data: Mapping[str, Any]) -> _Problem:
    err = exc.errors()[0]
    cause = (err.get("ctx") or {}).get("error")
    if isinstance(cause, PMBirlError):
        return _Problem(None, error=cause)
    loc = err["loc"]
    name = str(loc[0]) if loc else None
    raw = data.get(name) if isinstance(data, Mapping) else None
    index = None
    if len(loc) > 1 and is_int(loc[1]) and isinstance(raw, list | tuple):
        index = int(loc[1])
    return _Problem(name, index, err["input"], unknown=err["type"] == "extra_forbidden")


def _bad_keyword(cls: type[Config], exc: ValidationError, data: Mapping[str, Any]):
    """The :class:`ParameterError` of the first problem; its ``problem`` attribute keeps the
    field, index and value (for :meth:`Config.from_tables`)."""
    p = _first_problem(exc, data)
    if p.error is not None:
        return p.error
    if p.unknown:
        err = ParameterError(
            f"{cls.__name__} has no setting `{p.field}` (got {p.value!r}): expected one of "
            f"{list(cls.model_fields)}"
        )
    else:
        at = "" if p.index is None else f" ({p.field}[{p.index}] = {p.value!r})"
        err = ParameterError(
            f"{cls.__name__} `{p.field}` must be {cls._expected(p.field, False)}, got "
            f"{data[p.field]!r}{at}"
        )
    err.problem = p
    return err


def not_allowed(where: str, value, expected: str) -> str:
    """The message of a bad card entry: ``where`` (``table.key``), the value as TOML writes
    it, its type and the expected form."""
    return f"{where} = {shown(value)} ({_type_name(value)}) is not allowed: expected {expected}"


class CardValueError(Exception):
    """A card entry that the tables of a configuration refuse before validation; turned
    into a :class:`CardError` naming the file by :meth:`Config.from_tables`."""


# --- the configurations -----------------------------------------------------------------
#: A card key: the field it sets, the values it may take (a key that selects a kind and
#: sets no field), or None (a key read elsewhere, such as ``[output] png``).
CardKey = str | tuple[str, ...] | None


def same_names(*names: str) -> dict[str, str]:
    """Card keys named as the fields they set."""
    return {name: name for name in names}


class Config(BaseModel):
    """A frozen, validated experiment configuration (keyword construction only).

    Subclasses declare their fields with the types of this module and may add cross-field
    checks as ``@model_validator(mode="after")`` methods that raise
    :class:`~pm_birl.errors.ParameterError`. NumPy scalars and arrays given as values are
    taken as the Python numbers and lists they hold.

    Raises
    ------
    ParameterError
        On construction, for an unknown keyword or a value outside its field's form (the
        message names the field, the value and the expected form), or from the cross-field
        checks; assignment to a field raises :class:`dataclasses.FrozenInstanceError`.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    #: Card tables: ``{table: {key: CardKey}}`` (see :meth:`from_tables`).
    card_tables: ClassVar[dict[str, dict[str, CardKey]]] = {}
    #: ``(table, key)`` entries that every card must give.
    card_required: ClassVar[tuple[tuple[str, str], ...]] = ()

    def __init__(self, /, *args, **data) -> None:
        if args:
            raise ParameterError(
                f"{type(self).__name__} takes keyword arguments only, got {len(args)} "
                f"positional argument(s) {args!r:.80}"
            )
        try:
            super().__init__(**data)
        except ValidationError as exc:
            raise _bad_keyword(type(self), exc, data) from None

    @model_validator(mode="before")
    @classmethod
    def _plain_python(cls, data):
        """NumPy scalars and arrays become the Python values they hold."""
        if not isinstance(data, Mapping):
            return data
        return {
            k: v.tolist() if isinstance(v, np.ndarray | np.generic) else v for k, v in data.items()
        }

    def __setattr__(self, name: str, value) -> None:
        raise dataclasses.FrozenInstanceError(
            f"cannot assign to field {name!r}: {type(self).__name__} is frozen; use "
            f".replace({name}=...) for a changed copy"
        )

    def settings(self) -> dict[str, Any]:
        """Every field by name, as stored (tuples stay tuples)."""
        return {name: getattr(self, name) for name in type(self).model_fields}

    def replace(self, **changes) -> Self:
        """A copy with ``changes``, validated like keyword construction."""
        return type(self)(**(self.settings() | changes))

    def model_copy(self, *, update: Mapping[str, Any] | None = None, deep: bool = False) -> Self:
        """pydantic's copy, except that ``update`` is validated (see :meth:`replace`)."""
        return self.replace(**update) if update else super().model_copy(deep=deep)

    # --- cards ---------------------------------------------------------------------------
    @classmethod
    def _card_settings(cls, kwargs: dict[str, Any], tables: Mapping[str, Any]) -> dict:
        """Hook: adjust the settings read from a card (raise :class:`CardValueError`)."""
        return kwargs

    @classmethod
    def from_tables(cls, tables: Mapping[str, Any], *, source: str) -> Self:
        """The configuration of a parsed model card (``tomllib.load``).

        Parameters
        ----------
        tables : mapping
            ``{table: {key: value}}``; the keys allowed are those of
            :attr:`card_tables`, each setting the field it names, and the entries of
            :attr:`card_required` must be given. A key left out takes the field's default.
        source : str
            The card's file name, the first word of every message.

        Returns
        -------
        Config

        Raises
        ------
        CardError
            For an unknown table or key, a missing required key, a bad value or settings
            that conflict, naming ``source``, the ``table.key``, the value and the
            allowed form.
        """
        try:
            kwargs, where = cls._card_kwargs(tables)
            kwargs = cls._card_settings(kwargs, tables)
        except CardValueError as exc:
            raise CardError(f"{source}: {exc}") from None
        try:
            return cls(**kwargs)
        except ParameterError as exc:
            raise cls._card_error(exc, where, tables, source) from None

    @classmethod
    def _card_kwargs(cls, tables) -> tuple[dict[str, Any], dict[str, tuple[str, str]]]:
        layout = cls.card_tables
        names = ", ".join(f"[{t}]" for t in layout)
        if not isinstance(tables, Mapping):
            raise CardValueError(f"expected TOML tables, got {type(tables).__name__}")
        for name, table in tables.items():
            if name not in layout:
                what = "table" if isinstance(table, Mapping) else "top-level key"
                entry = f"[{name}]" if isinstance(table, Mapping) else f"{name} = {shown(table)}"
                raise CardValueError(
                    f"unknown {what} {entry}: a model card of {cls.__name__} holds only the "
                    f"tables {names}"
                )
            if not isinstance(table, Mapping):
                raise CardValueError(not_allowed(name, table, f"the table [{name}]"))
            for key, value in table.items():
                if key not in layout[name]:
                    entry = "a table" if isinstance(value, Mapping) else shown(value)
                    raise CardValueError(
                        f"unknown key {name}.{key} = {entry}: the keys of [{name}] are "
                        f"{', '.join(layout[name])}"
                    )
        for t, k in cls.card_required:
            if k not in tables.get(t, {}):
                key = layout[t][k]
                allowed = (
                    f"one of {list(key)}" if isinstance(key, tuple) else cls._expected(key, True)
                )
                raise CardValueError(f"{t}.{k} is missing: a model card must give [{t}] {k}, "
                                     f"{allowed}")  # fmt: skip
        kwargs: dict[str, Any] = {}
        where: dict[str, tuple[str, str]] = {}
        for t, keys in layout.items():
            for k, key in keys.items():
                if k not in tables.get(t, {}):
                    continue
                value = tables[t][k]
                if isinstance(key, tuple):
                    if not isinstance(value, str) or value not in key:
                        raise CardValueError(not_allowed(f"{t}.{k}", value, f"one of {list(key)}"))
                elif key is not None:
                    if key in kwargs and kwargs[key] != value:
                        ft, fk = where[key]
                        raise CardValueError(
                            f"{t}.{k} = {shown(value)} differs from {ft}.{fk} = "
                            f"{shown(kwargs[key])}: both set `{key}`, so give one of them or "
                            "the same value in both"
                        )
                    kwargs[key] = value
                    where.setdefault(key, (t, k))
        return kwargs, where

    @classmethod
    def _expected(cls, field: str, card: bool) -> str:
        info = cls.model_fields[field]
        expect = _expect_in(info.metadata)
        return expect.card(info.default) if card else expect.python

    @classmethod
    def _card_error(cls, exc: ParameterError, where, tables, source: str) -> CardError:
        p = getattr(exc, "problem", None)
        if p is None or p.field not in where:  # settings that conflict
            named = [
                f"{t}.{k} = {shown(tables[t][k])}"
                for field, (t, k) in where.items()
                if f"`{field}`" in str(exc)
            ]
            return CardError(f"{source}: {', '.join(named) or 'the card'}: {exc}")
        t, k = where[p.field]
        at = "" if p.index is None else f"[{p.index}]"
        value = p.value if p.index is not None else tables[t][k]
        return CardError(
            f"{source}: {not_allowed(f'{t}.{k}{at}', value, cls._expected(p.field, True))}"
        )

    def to_tables(self) -> dict[str, dict[str, Any]]:
        """The card tables of this configuration (see :meth:`from_tables`).

        Each field is written once, under its first key; a field that is None is left out
        (an absent key), a selecting key takes its first allowed value, and keys read
        elsewhere are left out.
        """
        out: dict[str, dict[str, Any]] = {}
        done = set()
        for t, keys in self.card_tables.items():
            for k, key in keys.items():
                if isinstance(key, tuple):
                    out.setdefault(t, {})[k] = key[0]
                elif key is not None and key not in done:
                    done.add(key)
                    value = getattr(self, key)
                    if value is not None:
                        out.setdefault(t, {})[k] = (
                            list(value) if isinstance(value, tuple) else value
                        )
        return out


class ExpertCardConfig(Config):
    """A :class:`Config` whose card names its expert: ``[demonstrations] expert`` is
    ``"boltzmann"`` (with ``expert_beta``) or ``"optimal"`` (without), as the navigation
    and airport experiments' cards write it. Subclasses declare the field
    ``expert_beta`` (None for the optimal expert) and map ``demonstrations.expert`` to
    the choice ``("boltzmann", "optimal")`` in their card tables.
    """

    @classmethod
    def _card_settings(cls, kwargs: dict[str, Any], tables: Mapping[str, Any]) -> dict:
        """``demonstrations.expert = "optimal"`` is the expert without ``expert_beta``."""
        demo = tables.get("demonstrations", {})
        if demo.get("expert") == "optimal":
            if "expert_beta" in demo:
                raise CardValueError(
                    not_allowed(
                        "demonstrations.expert_beta", demo["expert_beta"],
                        'no expert_beta with expert = "optimal" (the optimal expert has none)',
                    )
                )  # fmt: skip
            kwargs["expert_beta"] = None
        return kwargs

    def to_tables(self) -> dict[str, dict[str, Any]]:
        """The card tables (:meth:`Config.to_tables`); the optimal expert says so."""
        tables = super().to_tables()
        tables["demonstrations"]["expert"] = "boltzmann" if self.expert_beta else "optimal"
        return tables
