"""nutpie's compiled model, with its C entry points cached on disk across processes.

:func:`nutpie.compile_pymc_model` spends most of a fresh process's compile time (about 11 s
of 12 s on the standard 8x8 task, 5.5 s of 6 s for a 4-parameter normal model) in numba
compiling the two ``cfunc`` wrappers that nuts-rs calls: the wrappers close over the model's
shared arrays and a per-compile random record layout, so numba cannot cache them, and every
compile re-optimises the whole logp graph, which PyTensor has already loaded from its own
disk cache, into the wrapper. :func:`compile_nutpie` builds the same
:class:`nutpie.compile_pymc.CompiledPyMCModel` with wrappers that close over nothing: their
source is generated from the model's shapes and dtypes only, the shared arrays are read from
nutpie's ``user_data`` record at run time (record fields named ``s0, s1, ...`` in the order
of the compiled function's inputs), and they are registered under a key made of PyTensor's
own cache key of the logp (and expand) graph, the generated source and the versions of
nutpie and numba, in PyTensor's numba cache directory. A second compile of a model of the
same graph, in any process, loads them in milliseconds.

The model is identical to nutpie's: the same PyTensor functions (nutpie's
``_make_functions``), the same initial points, the same ``with_data`` and the same error
codes, so ``nutpie.sample`` draws the same values for a seed (tested). Where PyTensor cannot
cache a graph (an Op without a numba cache key), or nutpie's internals are not those this
module was written against, :func:`compile_nutpie` falls back to
:func:`nutpie.compile_pymc_model` and says so in the log.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Iterable
from typing import Any

import numpy as np
import pymc as pm

__all__ = ["compile_nutpie"]

logger = logging.getLogger(__name__)

#: Bumped when the generated wrappers change in a way their source does not show.
_WRAPPER_VERSION = 1


def _internals():
    """nutpie's private helpers this module builds on, or None if they moved."""
    try:
        import nutpie.compile_pymc as cp

        needed = (
            "_make_functions",
            "_wrap_with_lock",
            "make_user_data",
            "address_as_void_pointer",
            "_prepare_dims_and_coords",
            "CompiledPyMCModel",
        )
        if all(hasattr(cp, name) for name in needed):
            return cp
    except ImportError:  # pragma: no cover - nutpie is a dependency
        pass
    return None  # pragma: no cover - depends on the installed nutpie


def _graph_key(fn) -> str | None:
    """PyTensor's disk-cache key of a compiled numba function's graph, or None."""
    from pytensor.link.numba.cache import CACHED_SRC_FUNCTIONS

    jit_fn = getattr(getattr(fn, "vm", None), "jit_fn", None)
    py_func = getattr(jit_fn, "py_func", None)
    if py_func is None:
        return None
    return CACHED_SRC_FUNCTIONS.get(py_func)


def _unpack_lines(fn, keys: dict, shared: dict) -> tuple[list[str], list[str]]:
    """Source lines that read each shared input of ``fn`` from the user-data record."""
    lines, names = [], []
    for i, var in enumerate(fn.get_shared()):
        key = keys[var]
        arr = shared[key]
        dims = ", ".join(f"sh['shape']['{key}'][{d}]" for d in range(arr.ndim))
        shape = f"({dims},)" if arr.ndim else "()"
        lines.append(
            f"    a{i} = carray(voidptr(sh['data']['{key}'][()]), "
            f"int(sh['size']['{key}'][()]), np.{arr.dtype.name}).reshape({shape})"
        )
        names.append(f"a{i}")
    return lines, names


def _logp_source(n_dim: int, unpack: list[str], args: str) -> str:
    # The same contract as nutpie's own wrapper: 0 ok, -1 wrong size, 1 an exception in the
    # graph (e.g. a pm_birl check), 3 a non-finite gradient, 4 a non-finite logp.
    return "\n".join(
        [
            "def logp_wrapper(dim, x_, out_, logp_, user_data_):",
            f"    if dim != {n_dim}:",
            "        return -1",
            "    sh = carray(user_data_, (), RECORD)['shared']",
            *unpack,
            f"    x = carray(x_, ({n_dim},))",
            f"    out = carray(out_, ({n_dim},))",
            "    logp = carray(logp_, ())",
            "    try:",
            f"        logp_val, grad = inner({args})",
            "    except Exception:",
            "        return 1",
            "    logp[()] = logp_val",
            "    out[...] = grad",
            "    if not np.all(np.isfinite(out)):",
            "        return 3",
            "    if not np.isfinite(logp_val):",
            "        return 4",
            "    return 0",
        ]
    )


def _expand_source(n_dim: int, n_expanded: int, unpack: list[str], args: str) -> str:
    return "\n".join(
        [
            "def expand_wrapper(dim, expanded, x_, out_, user_data_):",
            f"    if dim != {n_dim}:",
            "        return -1",
            f"    if expanded != {n_expanded}:",
            "        return -1",
            "    sh = carray(user_data_, (), RECORD)['shared']",
            *unpack,
            f"    x = carray(x_, ({n_dim},))",
            f"    out = carray(out_, ({n_expanded},))",
            "    try:",
            f"        (values,) = inner({args})",
            "    except Exception:",
            "        return -2",
            "    out[...] = values",
            "    return 0",
        ]
    )


def _cached_cfunc(cp, fn, source: str, name: str, signature, record, graph_key: str):
    import numba
    import nutpie
    from pytensor.link.numba.cache import compile_numba_function_src

    key = hashlib.sha256(
        "|".join(
            [
                str(_WRAPPER_VERSION),
                graph_key,
                source,
                str(record.descr),
                nutpie.__version__,
                numba.__version__,
            ]
        ).encode()
    ).hexdigest()
    env = {
        # numba rebuilds a cached function's environment from this module on load.
        "__name__": __name__,
        "np": np,
        "carray": numba.carray,
        "voidptr": cp.address_as_void_pointer,
        "RECORD": record,
        "inner": fn.vm.jit_fn,
    }
    py_func = compile_numba_function_src(source, name, global_env=env, cache_key=key)
    return numba.cfunc(signature, cache=True)(py_func)


def compile_nutpie(
    model: pm.Model,
    *,
    var_names: Iterable[str] | None = None,
    initial_points: dict | None = None,
) -> Any:
    """Compile ``model`` for :func:`nutpie.sample`, reusing compiled code across processes.

    The same as ``nutpie.compile_pymc_model(model, var_names=var_names,
    initial_points=initial_points)`` (numba backend, support-point initial values jittered
    by U(-1, 1), as nutpie does), except that the two C entry points are cached on disk:
    the first compile of a graph costs what nutpie's does, every later one, in this or any
    other process, about a second.

    Parameters
    ----------
    model : pm.Model
    var_names : iterable of str, optional
        Variables to store in the trace (default all).
    initial_points : dict, optional
        Initial values, as for :func:`nutpie.compile_pymc_model`.

    Returns
    -------
    nutpie.compile_pymc.CompiledPyMCModel
        Takes ``with_data(...)`` and :func:`nutpie.sample` like nutpie's own.
    """
    import numba
    import nutpie
    from pymc.initial_point import make_initial_point_fn
    from pytensor import config

    cp = _internals()
    if cp is None or not config.numba__cache:  # pragma: no cover - depends on the install
        logger.info("compile_nutpie: nutpie's own compile (no disk cache available)")
        return nutpie.compile_pymc_model(model, var_names=var_names, initial_points=initial_points)

    initial_point_fn = cp._wrap_with_lock(
        make_initial_point_fn(
            model=model,
            overrides=initial_points,
            default_strategy="support_point",
            jitter_rvs=set(model.free_RVs),
            return_transformed=True,
        )
    )
    (n_dim, n_expanded, logp_fn, expand_fn, init_fn, shape_info, reparameterized) = (
        cp._make_functions(
            model,
            mode="NUMBA",
            compute_grad=True,
            join_expanded=True,
            pymc_initial_point_fn=initial_point_fn,
            var_names=var_names,
        )
    )
    logp_key, expand_key = _graph_key(logp_fn), _graph_key(expand_fn)
    if logp_key is None or expand_key is None:
        logger.info("compile_nutpie: the graph is not disk-cacheable; nutpie's own compile")
        return nutpie.compile_pymc_model(model, var_names=var_names, initial_points=initial_points)

    shared, keys = {}, {}
    for var in [*logp_fn.get_shared(), *expand_fn.get_shared()]:
        if var in keys:
            continue
        key = f"s{len(keys)}"
        value = np.array(var.get_value(), order="C", copy=True)
        value.flags.writeable = False
        shared[key] = value
        keys[var] = key
    user_data = cp.make_user_data(keys, shared)
    record = user_data.dtype

    f64p = numba.types.CPointer(numba.types.double)
    u64, i64, voidptr = numba.types.uint64, numba.types.int64, numba.types.voidptr
    unpack, args = _unpack_lines(logp_fn, keys, shared)
    logp_c = _cached_cfunc(
        cp,
        logp_fn,
        _logp_source(n_dim, unpack, ", ".join(["x", *args])),
        "logp_wrapper",
        i64(u64, f64p, f64p, f64p, voidptr),
        record,
        logp_key,
    )
    unpack, args = _unpack_lines(expand_fn, keys, shared)
    expand_c = _cached_cfunc(
        cp,
        expand_fn,
        _expand_source(n_dim, n_expanded, unpack, ", ".join(["x", *args])),
        "expand_wrapper",
        i64(u64, u64, f64p, f64p, voidptr),
        record,
        expand_key,
    )
    dims, coords = cp._prepare_dims_and_coords(model, shape_info, reparameterized)
    return cp.CompiledPyMCModel(
        _n_dim=n_dim,
        dims=dims,
        _coords=coords,
        _shapes={name: tuple(shape) for name, _, shape in zip(*shape_info, strict=True)},
        compiled_logp_func=logp_c,
        compiled_expand_func=expand_c,
        initial_point_func=init_fn,
        shared_data=shared,
        shared_var_keys=keys,
        user_data=user_data,
        n_expanded=n_expanded,
        shape_info=shape_info,
        logp_func=logp_fn,
        expand_func=expand_fn,
        reparameterized_names=reparameterized,
    )
