"""Where numba caches pm_birl's kernels: one user-wide folder per version of their source.

numba's default locator keeps a ``cache=True`` function's machine code beside its source
file (``__pycache__``) and invalidates it by that one file's modification time and size.
For pm_birl both are wrong:

* every new clone, checkout or virtual environment starts with an empty ``__pycache__`` and
  pays the cold compile of every kernel again (minutes on 2 cores);
* a kernel that calls a function of another file keeps its stale machine code when only
  that other file changes (numba keys the cache by the caller's file alone).

:class:`KernelCacheLocator` (registered in front of numba's locators when this module is
imported, which every module with numba kernels does first) sends the kernels of pm_birl's
source files to ``<cache root>/<digest>/``, where ``<digest>`` hashes the source of *every*
pm_birl module that imports numba, and numba's and Python's versions. So an edit to any
kernel file moves every kernel to a fresh folder (no stale cross-file code), and any clone or
environment with the same source and versions reuses the same compiled code. The cache root
is ``$PM_BIRL_NUMBA_CACHE`` if set, else ``$NUMBA_CACHE_DIR/pm_birl`` if numba's own
variable is set, else ``~/.cache/pm_birl/numba`` (``$XDG_CACHE_HOME`` respected). If the
root cannot be written, numba's own locators take over (a cache beside the sources, or none).
"""

from __future__ import annotations

import functools
import hashlib
import os
import sys
from pathlib import Path

import numba
from numba.core.caching import CacheImpl, _CacheLocator

__all__ = ["KernelCacheLocator", "cache_root", "kernel_digest"]

PACKAGE = Path(__file__).resolve().parent


def cache_root() -> Path:
    """The folder that holds one subfolder of compiled kernels per :func:`kernel_digest`."""
    if env := os.environ.get("PM_BIRL_NUMBA_CACHE"):
        return Path(env)
    if env := os.environ.get("NUMBA_CACHE_DIR"):
        return Path(env) / "pm_birl"
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "pm_birl" / "numba"


@functools.cache
def kernel_digest() -> str:
    """Hash of the source of every pm_birl module that uses numba, numba's and Python's
    versions (16 hex digits)."""
    h = hashlib.sha256(f"{numba.__version__}|{sys.version}".encode())
    for path in sorted(PACKAGE.rglob("*.py")):
        text = path.read_bytes()
        if b"import numba" in text or b"from numba" in text:
            h.update(str(path.relative_to(PACKAGE)).encode())
            h.update(text)
    return h.hexdigest()[:16]


class KernelCacheLocator(_CacheLocator):
    """numba cache locator for functions defined in pm_birl's own source files."""

    def __init__(self, py_func, py_file):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        rel = Path(py_file).resolve().relative_to(PACKAGE)
        # one folder per source version; file names keep numba's module-qualname scheme
        self._cache_path = str(cache_root() / kernel_digest() / rel.parent)

    def get_cache_path(self) -> str:
        return self._cache_path

    def get_source_stamp(self) -> str:
        return kernel_digest()

    def get_disambiguator(self) -> str:
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func, py_file):
        try:
            Path(py_file).resolve().relative_to(PACKAGE)
        except (ValueError, OSError, TypeError):
            return None  # not pm_birl's: numba's own locators decide
        self = cls(py_func, py_file)
        try:
            self.ensure_cache_path()
        except OSError:
            return None
        return self


if KernelCacheLocator not in CacheImpl._locator_classes:
    CacheImpl._locator_classes.insert(0, KernelCacheLocator)
