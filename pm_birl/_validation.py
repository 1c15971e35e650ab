"""Small input checks shared by the worlds, the data containers and the model builders.

Each check raises the given :mod:`pm_birl.errors` class with a message that names the
argument, the offending value (or first offending index) and the expected form.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from pm_birl.errors import ParameterError, PMBirlError

__all__ = [
    "as_finite_float_array",
    "as_index_array",
    "MAX_MAGNITUDE",
    "check_discount",
    "check_magnitude",
    "check_positive",
    "check_fraction",
    "check_int",
    "check_stochastic_policy",
    "check_seed",
    "check_probability",
    "check_real",
    "is_int",
    "is_real",
    "check_weights",
]


#: Largest magnitude of a feature, a reward weight, a prior scale or a fixed ``beta``.
#: With each capped at ``C``, ``|Q*| <= K C**2 / (1 - discount)`` and ``1 - discount >=
#: 2**-53`` in float64, so ``beta |Q*| <= K C**3 2**53 ~ K 9e165`` stays far below the
#: float64 limit (~1.8e308) that a larger cap (``C = 1e100`` gives ``1e316``) would cross.
MAX_MAGNITUDE = 1e50


def check_magnitude(name: str, value, *, error: type[PMBirlError] = ParameterError):
    """Return ``value`` (a number or an array), refusing a magnitude above MAX_MAGNITUDE.

    ``value`` is assumed finite (checked before). The message names the argument, the
    first offending value (and index, for an array) and the bound.
    """
    arr = np.abs(np.asarray(value, dtype=np.float64))
    big = arr > MAX_MAGNITUDE
    if big.any():
        where = "" if arr.ndim == 0 else str(list(_first_index(big)))
        shown = np.asarray(value, dtype=np.float64)[_first_index(big) if arr.ndim else ()]
        raise error(
            f"`{name}`{where} = {float(shown):g} is too large: magnitudes must be <= "
            f"{MAX_MAGNITUDE:g} (pm_birl._validation.MAX_MAGNITUDE, the cap on features, "
            "weights, prior scales and beta that keeps beta * Q* finite)"
        )
    return value


def _first_index(mask: np.ndarray) -> tuple[int, ...]:
    return tuple(int(i) for i in np.argwhere(mask)[0])


def as_finite_float_array(
    name: str,
    value,
    *,
    ndim: int | tuple[int, ...] | None = None,
    error: type[PMBirlError] = PMBirlError,
) -> np.ndarray:
    """Return ``value`` as a float64 array, refusing NaN, infinity and a wrong rank."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise error(f"`{name}` must be an array of real numbers, got {value!r:.80}") from exc
    if ndim is not None:
        allowed = (ndim,) if isinstance(ndim, int) else ndim
        if arr.ndim not in allowed:
            forms = " or ".join(f"{d}-D" for d in allowed)
            raise error(f"`{name}` must be a {forms} array, got shape {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = _first_index(bad)
        raise error(
            f"`{name}` must be finite, but {name}{list(idx)} = {arr[idx]} "
            f"({int(bad.sum())} non-finite entries)"
        )
    return np.ascontiguousarray(arr)


def as_index_array(
    name: str,
    value,
    *,
    upper: int,
    error: type[PMBirlError] = PMBirlError,
    what: str = "index",
) -> np.ndarray:
    """Return ``value`` as a 1-D int64 array of indices in ``[0, upper)``.

    Floats that are whole numbers are refused too: an index must be given as an integer
    array, so that a silently truncated ``2.7`` can never become state ``2``.
    """
    arr = np.asarray(value)
    if arr.ndim != 1:
        raise error(f"`{name}` must be a 1-D array of {what}s, got shape {arr.shape}")
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        if arr.dtype == object and all(isinstance(v, numbers.Integral) for v in arr.tolist()):
            arr = arr.astype(np.int64)
        else:
            raise error(
                f"`{name}` must hold integer {what}s, got dtype {arr.dtype} "
                f"(first value {arr.ravel()[0]!r})"
            )
    arr = arr.astype(np.int64, copy=False)
    bad = (arr < 0) | (arr >= upper)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise error(
            f"`{name}`[{i}] = {int(arr[i])} is out of range: expected 0 <= {what} < {upper}"
        )
    return np.ascontiguousarray(arr)


def check_discount(value, *, error: type[PMBirlError] = PMBirlError) -> float:
    """Return ``value`` as a float discount, refusing anything outside ``[0, 1)``."""
    try:
        d = float(value)
    except (TypeError, ValueError) as exc:
        raise error(f"`discount` must be a number in [0, 1), got {value!r}") from exc
    if not (0.0 <= d < 1.0):
        raise error(f"`discount` must lie in [0, 1), got {value!r}")
    return d


def is_int(value) -> bool:
    """Whether ``value`` is an integer (Python or NumPy), booleans excluded."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def is_real(value) -> bool:
    """Whether ``value`` is a finite real number (Python or NumPy), booleans excluded."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def check_weights(name: str, w, feature_names) -> np.ndarray:
    """Reward weights ``w`` as a finite float array with one entry per feature name.

    Always a fresh, writable copy: numba types a read-only array as another type, so a
    caller's read-only ``w`` (e.g. an experiment's ``w_true``) would make every planner
    kernel compile a second time (about 25 s of CPU on a cold cache) for the same values.
    """
    w = np.array(as_finite_float_array(name, w, ndim=1, error=ParameterError))
    check_magnitude(name, w)
    names = list(feature_names)
    if w.shape[0] != len(names):
        raise ParameterError(
            f"`{name}` must have shape ({len(names)},), one weight per feature {names}, "
            f"got shape {w.shape}"
        )
    return w


def check_int(
    name: str,
    value,
    *,
    lower: int,
    error: type[PMBirlError] = ParameterError,
    noun: str = "int",
) -> int:
    """Return ``value`` as an int, refusing anything that is not an integer ``>= lower``.

    The message reads "`name` must be an <noun> >= lower".
    """
    if not is_int(value) or value < lower:
        raise error(f"`{name}` must be an {noun} >= {lower}, got {value!r}")
    return int(value)


def check_seed(name: str, value, *, error: type[PMBirlError] = ParameterError) -> int | None:
    """Return ``value`` as an int seed ``>= 0``, or None; refusing booleans and other types."""
    if value is None:
        return None
    if not is_int(value) or value < 0:
        raise error(f"`{name}` must be None or an int >= 0, got {value!r}")
    return int(value)


def check_positive(name: str, value, *, error: type[PMBirlError] = ParameterError) -> float:
    """Return ``value`` as a float, refusing anything that is not finite and > 0."""
    if isinstance(value, bool):
        raise error(f"`{name}` must be a positive number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise error(f"`{name}` must be a positive number, got {value!r}") from exc
    if not np.isfinite(v) or v <= 0:
        raise error(f"`{name}` must be a finite number > 0, got {value!r}")
    return v


def check_real(
    name: str,
    value,
    *,
    lower: float | None = None,
    strict: bool = False,
    error: type[PMBirlError] = ParameterError,
) -> float:
    """Return ``value`` as a float, refusing booleans, non-numbers, NaN and infinity.

    With ``lower``, the value must be ``>= lower`` (``> lower`` when ``strict``).
    """
    bound = "" if lower is None else f" {'>' if strict else '>='} {lower:g}"
    if not is_real(value) or (lower is not None and (value <= lower if strict else value < lower)):
        raise error(f"`{name}` must be a finite number{bound}, got {value!r}")
    return float(value)


def check_probability(
    name: str,
    value,
    *,
    open_low: bool = False,
    open_high: bool = False,
    error: type[PMBirlError] = ParameterError,
) -> float:
    """Return ``value`` as a float in ``[0, 1]``, each end open when asked (booleans refused)."""
    form = f"{'(' if open_low else '['}0, 1{')' if open_high else ']'}"
    if not (is_real(value) or isinstance(value, float)):  # NaN is out of range, below
        raise error(f"`{name}` must be a number in {form}, got {value!r}")
    v = float(value)
    if not (0.0 <= v <= 1.0) or (open_low and v == 0.0) or (open_high and v == 1.0):
        raise error(f"`{name}` must lie in {form}, got {value!r}")
    return v


#: A row of a stochastic policy sums to one within this absolute tolerance.
POLICY_SUM_TOL = 1e-9


def check_stochastic_policy(
    name: str,
    value,
    *,
    action_mask: np.ndarray,
    terminal: np.ndarray,
    error: type[PMBirlError] = ParameterError,
) -> np.ndarray:
    """Return ``value`` as a stochastic policy: a float64 ``(S, A)`` array, a fresh copy.

    ``value[s, a]`` is the probability of action slot ``a`` in state ``s``; ``action_mask``
    (bool, ``(S, A)``) marks the available actions and ``terminal`` (bool, ``(S,)``) the
    states whose rows are ignored. Every entry must be finite and ``>= 0``; each
    non-terminal row puts no mass on an unavailable action and sums to 1 within
    :data:`POLICY_SUM_TOL`. The copy has the rows of terminal states set to 0.
    """
    S, A = action_mask.shape
    probs = as_finite_float_array(name, value, ndim=2, error=error)
    if probs.shape != (S, A):
        raise error(f"a stochastic `{name}` must have shape (S, A) = {(S, A)}, got {probs.shape}")
    if (probs < 0).any():
        s, a = _first_index(probs < 0)
        raise error(
            f"stochastic `{name}`[{s}, {a}] = {probs[s, a]} is negative: probabilities "
            "must be >= 0"
        )
    live = ~np.asarray(terminal, dtype=bool)
    off = (probs > 0) & ~action_mask & live[:, None]
    if off.any():
        s, a = _first_index(off)
        raise error(
            f"stochastic `{name}`[{s}, {a}] = {probs[s, a]} puts mass on action {a}, which is "
            f"not available in state {s} (unavailable actions have probability 0)"
        )
    sums = probs.sum(axis=1)
    bad = live & (np.abs(sums - 1.0) > POLICY_SUM_TOL)
    if bad.any():
        s = int(np.flatnonzero(bad)[0])
        raise error(
            f"stochastic `{name}`[{s}] sums to {float(sums[s]):.12g}, expected 1 (rows of "
            "non-terminal states are probabilities over the available actions)"
        )
    probs = probs.copy()
    probs[~live] = 0.0
    return probs


def check_fraction(name: str, value, *, error: type[PMBirlError] = ParameterError) -> float:
    """Return ``value`` as a float in ``(0, 1]``."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise error(f"`{name}` must be a number in (0, 1], got {value!r}") from exc
    if not (0.0 < v <= 1.0):
        raise error(f"`{name}` must lie in (0, 1], got {value!r}")
    return v
