"""Saving and loading fit results: one netCDF file (HDF5 through h5netcdf) per result.

A saved result is the result's :class:`xarray.DataTree` written with
``DataTree.to_netcdf(engine="h5netcdf")`` (every group: ``posterior``,
``log_likelihood``, ``sample_stats``, ``optimization``, ...), so that xarray and ArviZ
read it without pm_birl (``xarray.open_datatree(path)``). What is not in the DataTree
sits in the root group's attributes, all netCDF-safe (strings and numbers):

==========================  =================================================================
``pm_birl_format_version``  :data:`FORMAT_VERSION`, the version of this layout (an int)
``pm_birl_version``         the ``pm_birl.__version__`` that wrote it
``pm_birl_method``          :attr:`FitResult.method`
``pm_birl_seconds``         :attr:`FitResult.seconds`
``pm_birl_diagnosis``       :meth:`Diagnosis.to_dict` as JSON, or ``"null"``
``pm_birl_config``          :attr:`FitResult.config` as JSON, or ``"null"``
==========================  =================================================================

Attributes of the result's own groups and variables that netCDF cannot hold (None, bools,
lists, dicts) are written as JSON strings, and their names are listed (as JSON) in the
attribute ``pm_birl_json_attrs`` of the same group or variable, so :func:`load` gives them
back as they were.

**Format versions.**

* **0**: a result's DataTree written as it is (``idata.to_netcdf(path,
  engine="h5netcdf")``, e.g. the DataTree of ``pymc.sample`` on a pm_birl model), before
  pm_birl could save; read with the method from ``idata.attrs["method"]`` (or
  ``posterior.attrs["method"]``; ``"nuts"`` for a ``pymc.sample`` DataTree with the
  ``diverging`` statistic), ``sample_dims`` attributes as lists, the diagnosis recomputed
  with :func:`~pm_birl.diagnostics.diagnose` when the result has ``sample_stats`` (an
  MCMC fit), the seconds from ``posterior.attrs["sampling_time"]`` (NaN when absent) and
  no configuration or version.
* **1**: the layout above (pm_birl 0.1).

:func:`load` upgrades every older version to the current one and refuses a newer or
unknown version with :class:`ResultFormatError`.
"""

from __future__ import annotations

import json
import logging
import math
import numbers
import os
import sys
import uuid
from collections.abc import Callable, Mapping
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from pm_birl.diagnostics import Diagnosis, diagnose
from pm_birl.errors import ParameterError

__all__ = ["FORMAT_VERSION", "ResultFormatError", "read", "write"]

logger = logging.getLogger(__name__)

#: The layout :func:`save` writes; :func:`load` reads this and every older version.
FORMAT_VERSION = 1

#: netCDF engine of every read and write (h5py's bundled HDF5; no C netCDF library).
ENGINE = "h5netcdf"

_PREFIX = "pm_birl_"
_FORMAT = _PREFIX + "format_version"
_VERSION = _PREFIX + "version"
_METHOD = _PREFIX + "method"
_SECONDS = _PREFIX + "seconds"
_DIAGNOSIS = _PREFIX + "diagnosis"
_CONFIG = _PREFIX + "config"
_JSON_ATTRS = _PREFIX + "json_attrs"
_ROOT_KEYS = (_FORMAT, _VERSION, _METHOD, _SECONDS, _DIAGNOSIS, _CONFIG)


class ResultFormatError(ParameterError):
    """A file is not a saved pm_birl result, or was written by a format version this
    pm_birl cannot read (newer than :data:`FORMAT_VERSION`, or unknown)."""


def _package_version() -> str:
    # The parent package is always imported before any of its modules, so this reads
    # ``pm_birl.__version__`` without an import (which would make an import circle with
    # the facade's TYPE_CHECKING imports).
    return str(sys.modules["pm_birl"].__version__)


# --- netCDF-safe attributes -------------------------------------------------------------
def _netcdf_safe(value: Any) -> bool:
    """True for the attribute values netCDF holds and gives back unchanged."""
    if isinstance(value, bool | np.bool_):
        return False
    if isinstance(value, str | numbers.Integral | numbers.Real):
        return True
    return isinstance(value, np.ndarray) and value.ndim == 1 and value.dtype.kind in "iuf"


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple | set | frozenset):
        return list(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def _to_json(value: Any, *, what: str) -> str:
    try:
        return json.dumps(value, default=_json_default, allow_nan=True)
    except (TypeError, ValueError) as exc:
        raise ParameterError(
            f"cannot save {what}: a value of type {type(value).__name__} is neither "
            f"netCDF nor JSON serialisable ({exc})"
        ) from None


def _encode_attrs(attrs: Mapping[Any, Any], *, where: str) -> dict[str, Any]:
    """``attrs`` with every value netCDF cannot hold JSON-encoded and listed."""
    if _JSON_ATTRS in attrs:
        raise ParameterError(f"cannot save {where}: its attribute {_JSON_ATTRS!r} is reserved")
    out: dict[str, Any] = {}
    encoded = []
    for key, value in attrs.items():
        key = str(key)
        if _netcdf_safe(value):
            out[key] = value
        else:
            out[key] = _to_json(value, what=f"attribute {key!r} of {where}")
            encoded.append(key)
    if encoded:
        out[_JSON_ATTRS] = json.dumps(encoded)
    return out


def _decode_attrs(attrs: Mapping[Any, Any], *, where: str) -> dict[str, Any]:
    out = {str(k): v for k, v in attrs.items()}
    for key in json.loads(out.pop(_JSON_ATTRS, "[]")):
        out[key] = json.loads(out[key])
    return out


def _map_attrs(tree: xr.DataTree, convert: Callable[..., dict[str, Any]]) -> xr.DataTree:
    """A copy of ``tree`` with ``convert`` applied to the attrs of every group and variable."""
    nodes = {}
    for node in tree.subtree:
        path = node.path
        ds = node.to_dataset(inherit=False).copy()
        for name in ds.variables:
            ds[name].attrs = convert(ds[name].attrs, where=f"variable {name!r} of {path!r}")
        ds.attrs = convert(ds.attrs, where=f"group {path!r}")
        nodes[path] = ds
    return xr.DataTree.from_dict(nodes)


# --- the diagnosis ----------------------------------------------------------------------
def _diagnosis_to_json(diagnosis: Diagnosis | None) -> str:
    return json.dumps(None if diagnosis is None else diagnosis.to_dict())


def _diagnosis_from_json(text: str, *, path: Path) -> Diagnosis | None:
    raw = json.loads(text)
    if raw is None:
        return None
    try:
        return Diagnosis.from_dict(raw)
    except (TypeError, ValueError, KeyError) as exc:
        raise ResultFormatError(
            f"`path` = {str(path)!r}: its {_DIAGNOSIS!r} attribute is not a diagnosis ({exc})"
        ) from None


# --- write ------------------------------------------------------------------------------
def write(
    path: str | PathLike[str],
    idata: xr.DataTree,
    *,
    method: str,
    seconds: float,
    diagnosis: Diagnosis | None,
    config: Mapping[str, Any] | None,
    version: str | None,
) -> Path:
    """Write a result's DataTree and its metadata to one netCDF file (format
    :data:`FORMAT_VERSION`); :meth:`pm_birl.FitResult.save` is the public face.

    Parameters
    ----------
    path : str or path-like
        The file (by convention ``.nc``); its directory must exist. An existing file is
        replaced; the new one is written to a temporary file next to it first and renamed,
        so a failed write leaves the old file as it was.
    idata : xarray.DataTree
        The result; it must have a ``posterior`` group.
    method : str
    seconds : float
    diagnosis : Diagnosis or None
    config : mapping or None
        JSON-serialisable (numbers, strings, lists, dicts, None; NumPy scalars and arrays
        are converted).
    version : str or None
        The pm_birl version that made the result; ``pm_birl.__version__`` when None.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ParameterError
        If ``idata`` has no ``posterior`` group, ``config`` or an attribute cannot be
        written as JSON, a root attribute uses the reserved prefix ``pm_birl_``, or the
        directory of ``path`` does not exist.
    """
    if "posterior" not in idata.children:
        raise ParameterError(
            f"`result` has no 'posterior' group (groups: {sorted(idata.children)}); only "
            "a fit result can be saved"
        )
    reserved = sorted(str(k) for k in idata.attrs if str(k).startswith(_PREFIX))
    if reserved:
        raise ParameterError(
            f"cannot save `result`: its root attributes {reserved} use the reserved prefix "
            f"{_PREFIX!r}"
        )
    if config is not None and not isinstance(config, Mapping):
        raise ParameterError(
            f"`config` must be a mapping (e.g. a dict) or None, got {type(config).__name__}"
        )
    out = Path(path)
    if not out.parent.is_dir():
        raise ParameterError(
            f"cannot save to `path` = {str(out)!r}: directory {str(out.parent)!r} does not exist"
        )
    tree = _map_attrs(idata, _encode_attrs)
    tree.attrs.update(
        {
            _FORMAT: FORMAT_VERSION,
            _VERSION: version if version is not None else _package_version(),
            _METHOD: str(method),
            _SECONDS: float(seconds),
            _DIAGNOSIS: _diagnosis_to_json(diagnosis),
            _CONFIG: _to_json(None if config is None else dict(config), what="`config`"),
        }
    )
    # not tempfile.mkstemp: its file is private (mode 0600); HDF5 creates this one with
    # the user's umask, like any file they write
    tmp = out.with_name(f".{out.name}.{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp")
    try:
        tree.to_netcdf(tmp, engine=ENGINE)
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    logger.info("saved the %s result to %s", method, out)
    return out


def _method_of(tree: xr.DataTree) -> str:
    method = tree.attrs.get("method", tree["posterior"].attrs.get("method"))
    if isinstance(method, str):
        return method
    if "sample_stats" in tree.children and "diverging" in tree["sample_stats"].data_vars:
        return "nuts"  # pymc.sample's DataTree: NUTS is the only sampler with divergences
    raise ResultFormatError(
        "a result saved without pm_birl's attributes (format 0) must name its method in "
        "`attrs['method']` at its root or on its posterior, as pm_birl.fit's DataTrees "
        "do, or be a NUTS run of pymc.sample (sample_stats 'diverging'); this one is "
        "neither"
    )


# --- load ---------------------------------------------------------------------------------
def _upgrade_0(tree: xr.DataTree) -> xr.DataTree:
    """Format 0 (a bare DataTree) -> 1: the root attributes from the tree itself."""
    method = _method_of(tree)
    raw = tree["posterior"].attrs.get("sampling_time")
    seconds = (
        float(raw) if isinstance(raw, numbers.Real) and not isinstance(raw, bool) else math.nan
    )
    diagnosis = None
    if "sample_stats" in tree.children:  # an MCMC fit: recompute what fit would have said
        names = ["w"] if "w" in tree["posterior"].data_vars else None
        diagnosis = diagnose(tree, var_names=names)
    tree = tree.copy()
    for node in tree.subtree:  # netCDF gives lists back as arrays; ArviZ wants lists of str
        dims = node.attrs.get("sample_dims")
        if isinstance(dims, np.ndarray | tuple | list):
            node.attrs["sample_dims"] = [str(d) for d in dims]
    tree.attrs.update(
        {
            _FORMAT: 1,
            _VERSION: "unknown",
            _METHOD: method,
            _SECONDS: seconds,
            _DIAGNOSIS: _diagnosis_to_json(diagnosis),
            _CONFIG: "null",
        }
    )
    return tree


#: Upgrade of each older format version to the next one.
_UPGRADES: dict[int, Callable[[xr.DataTree], xr.DataTree]] = {0: _upgrade_0}


def _format_version(tree: xr.DataTree, path: Path) -> int:
    if _FORMAT not in tree.attrs:
        return 0
    raw = tree.attrs[_FORMAT]
    if not isinstance(raw, numbers.Integral) or isinstance(raw, bool | np.bool_):
        raise ResultFormatError(
            f"`path` = {str(path)!r} has format version {raw!r}; expected an integer "
            f"0 .. {FORMAT_VERSION}"
        )
    version = int(raw)
    if version > FORMAT_VERSION:
        raise ResultFormatError(
            f"`path` = {str(path)!r} was saved in result format version {version} (by "
            f"pm_birl {tree.attrs.get(_VERSION, 'unknown')}); this pm_birl "
            f"{_package_version()} reads versions 0 .. {FORMAT_VERSION}: upgrade pm_birl"
        )
    if version < 0 or (version < FORMAT_VERSION and version not in _UPGRADES):
        raise ResultFormatError(
            f"`path` = {str(path)!r} has an unknown result format version {version}; "
            f"expected 0 .. {FORMAT_VERSION}"
        )
    return version


def read(path: str | PathLike[str]) -> dict[str, Any]:
    """Read a result written by :func:`write` (any earlier format version too);
    :func:`pm_birl.load` is the public face.

    Parameters
    ----------
    path : str or path-like
        A file written by :func:`write` (:meth:`pm_birl.FitResult.save`), or a fit's DataTree
        written as it is with ``idata.to_netcdf(path, engine="h5netcdf")`` (format 0,
        see the module notes).

    Returns
    -------
    dict
        The fields of a :class:`~pm_birl.fitting.result.FitResult`: ``idata`` (every
        group, in memory; the file is closed), ``diagnosis``, ``method``, ``seconds``,
        ``config`` and ``version`` (the pm_birl version that saved it; ``"unknown"`` for
        format 0).

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    ResultFormatError
        If the file is not netCDF, has no ``posterior`` group, or was written by a newer
        or unknown format version.
    """
    src = Path(path)
    if not src.is_file():
        raise FileNotFoundError(f"no saved result at `path` = {str(src)!r}")
    try:
        with xr.open_datatree(src, engine=ENGINE) as opened:
            tree = opened.load().copy()
    except (OSError, ValueError) as exc:
        raise ResultFormatError(
            f"`path` = {str(src)!r} is not a netCDF file of a saved result ({exc})"
        ) from None
    if "posterior" not in tree.children:
        raise ResultFormatError(
            f"`path` = {str(src)!r} holds no 'posterior' group (groups: "
            f"{sorted(tree.children)}); it is not a saved fit result"
        )
    version = _format_version(tree, src)
    tree = _map_attrs(tree, _decode_attrs)
    while version < FORMAT_VERSION:
        tree = _UPGRADES[version](tree)
        version = int(tree.attrs[_FORMAT])
    meta = {key: tree.attrs.pop(key) for key in _ROOT_KEYS}
    return {
        "idata": tree,
        "diagnosis": _diagnosis_from_json(meta[_DIAGNOSIS], path=src),
        "method": str(meta[_METHOD]),
        "seconds": float(meta[_SECONDS]),
        "config": json.loads(meta[_CONFIG]),
        "version": str(meta[_VERSION]),
    }
