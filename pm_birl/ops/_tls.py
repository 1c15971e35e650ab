"""Thread-local raw memory for numba code: the storage behind the Ops' policy cache.

nutpie runs chains as threads that share one compiled logp function, so a cache stored
in a global array would be read and written by several chains at once. Instead each
thread owns its cache: a POSIX thread-specific pointer (``pthread_getspecific``) names a
block of ``malloc``-ed memory, created on the thread's first call and freed by
``pthread_key_create``'s destructor when the thread ends. No locks are needed because no
memory is ever shared between threads.

The pthread and libc symbols are bound by name (:class:`numba.types.ExternalFunction`),
so the numba functions that use them stay disk-cacheable; the key is passed as an
argument. On platforms without POSIX threads (Windows) :data:`AVAILABLE` is False and the
Ops solve without a cache.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

import numba
from numba import types
from numba.extending import intrinsic

import pm_birl._numba_cache  # noqa: F401  (numba's cache folder for these kernels)

__all__ = [
    "AVAILABLE",
    "make_key",
    "tls_get",
    "tls_set",
    "alloc",
    "release",
    "f64_view",
    "i64_view",
]

AVAILABLE = sys.platform != "win32"
_KEY_T = types.uint64 if sys.platform == "darwin" else types.uint32

_getspecific = types.ExternalFunction("pthread_getspecific", types.voidptr(_KEY_T))
_setspecific = types.ExternalFunction("pthread_setspecific", types.int32(_KEY_T, types.voidptr))
_calloc = types.ExternalFunction("calloc", types.voidptr(types.intp, types.intp))
_free = types.ExternalFunction("free", types.void(types.voidptr))


@intrinsic
def _ptr_to_int(typingctx, ptr):
    def codegen(context, builder, signature, args):
        return builder.ptrtoint(args[0], context.get_value_type(types.intp))

    return types.intp(ptr), codegen


def _int_to_ptr_intrinsic(pointee):
    ptr_type = types.CPointer(pointee) if pointee is not None else types.voidptr

    @intrinsic
    def _cast(typingctx, addr):
        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(ptr_type))

        return ptr_type(addr), codegen

    return _cast


_as_voidptr = _int_to_ptr_intrinsic(None)
_as_f64ptr = _int_to_ptr_intrinsic(types.float64)
_as_i64ptr = _int_to_ptr_intrinsic(types.int64)

_jit = numba.njit(cache=True, nogil=True)


@_jit
def tls_get(key):
    """Address stored under ``key`` for the calling thread (0 if none)."""
    return _ptr_to_int(_getspecific(key))


@_jit
def tls_set(key, addr):
    """Store ``addr`` under ``key`` for the calling thread; returns pthread's status code."""
    return _setspecific(key, _as_voidptr(addr))


@_jit
def alloc(n_words):
    """Zeroed block of ``n_words`` 8-byte words; returns its address (0 on failure)."""
    return _ptr_to_int(_calloc(n_words, 8))


@_jit
def release(addr):
    """Free a block returned by :func:`alloc`."""
    if addr != 0:
        _free(_as_voidptr(addr))


@_jit
def f64_view(addr, n):
    """The block at ``addr`` as a float64 array of length ``n`` (no copy, no ownership)."""
    return numba.carray(_as_f64ptr(addr), (n,))


@_jit
def i64_view(addr, n):
    """The block at ``addr`` as an int64 array of length ``n`` (no copy, no ownership)."""
    return numba.carray(_as_i64ptr(addr), (n,))


def _create_key(destructor_address: int) -> int:
    libc = ctypes.CDLL(ctypes.util.find_library("c") or None)
    key_ctype = ctypes.c_ulong if sys.platform == "darwin" else ctypes.c_uint
    key = key_ctype(0)
    libc.pthread_key_create.argtypes = [ctypes.POINTER(key_ctype), ctypes.c_void_p]
    libc.pthread_key_create.restype = ctypes.c_int
    status = libc.pthread_key_create(ctypes.byref(key), ctypes.c_void_p(destructor_address))
    if status != 0:
        raise OSError(
            status, "pthread_key_create failed: no thread-local key for the policy cache"
        )
    return int(key.value)


def make_key(destructor) -> int:
    """Create a thread-specific key whose per-thread value is freed by ``destructor``.

    ``destructor`` is a :func:`numba.cfunc` of signature ``void(voidptr)``; it runs when
    a thread that stored a value exits.
    """
    if not AVAILABLE:
        return -1
    return _create_key(destructor.address)
