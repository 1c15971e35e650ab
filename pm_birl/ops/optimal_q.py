"""The ``OptimalQ`` Op: reward weights ``w[k]`` to optimal action values ``Q*[s, a]``.

``Q* = psi^{pi*} @ w`` where ``psi^{pi*}[s, a, k]`` are the successor features of the
optimal policy (:mod:`pm_birl.planning.kernels`). The policy is piecewise constant in
``w``, so almost everywhere (away from ties between actions)

.. math:: \\frac{\\partial Q^*(s, a)}{\\partial w_k} = \\psi^{\\pi^*}(s, a, k),

and the pullback of a cotangent ``gQ[s, a]`` is ``sum_{s, a} gQ[s, a] psi[s, a, :]``. The Op
returns ``psi`` as a second output so that the pullback reuses it instead of solving again.

The world enters as inputs (features, CSR transitions, masks), not as constants, so one
compiled model serves every world of the same shape (``pm.set_data``). Evaluations go
through the per-thread policy cache of :mod:`pm_birl.ops.policy_cache`.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np
import pytensor.tensor as pt
from numba import types
from pytensor.gradient import DisconnectedType, disconnected_type, grad_not_implemented
from pytensor.graph import Apply, Op
from pytensor.link.numba.dispatch.basic import numba_njit, register_funcify_and_cache_key
from pytensor.tensor.type import tensor

from pm_birl._numba_cache import kernel_digest  # also numba's cache folder for the kernels
from pm_birl._validation import check_discount, check_int, check_positive
from pm_birl.errors import WorldError
from pm_birl.mdp import CompiledMDP, MDPArrays
from pm_birl.ops import _tls, policy_cache
from pm_birl.planning import DENSE_MAX_STATES

__all__ = ["OptimalQ", "MDPTensors", "mdp_tensors", "optimal_q", "optimal_q_and_psi"]

_INPUTS = ("w", "features", "indptr", "indices", "probs", "action_mask", "terminal")
_SPEC = {
    "w": ("float64", 1),
    "features": ("float64", 3),
    "indptr": ("int64", 1),
    "indices": ("int64", 1),
    "probs": ("float64", 1),
    "action_mask": ("bool", 2),
    "terminal": ("bool", 1),
}
_SAFE_CASTS = {("float64", d) for d in ("float32", "int8", "int16", "int32", "int64", "uint8")} | {
    ("int64", d) for d in ("int8", "int16", "int32", "uint8", "uint16", "uint32")
}


@numba.njit(cache=True, nogil=True)
def _check_shapes(w, features, indptr, indices, probs, action_mask, terminal):
    """Raise :class:`~pm_birl.errors.WorldError` where the input lengths disagree.

    ``features (S, A, K)`` fixes the rest: ``w (K,)``, ``indptr (S*A+1,)``, ``probs`` as
    long as ``indices``, ``action_mask (S, A)``, ``terminal (S,)``. Constant time; the
    contents are checked by :func:`~pm_birl.planning.checks.check_world`.
    """
    S, A, K = features.shape
    if w.shape[0] != K:
        raise WorldError("w has length " + str(w.shape[0]) + "; features has K = " + str(K))
    if indptr.shape[0] != S * A + 1:
        raise WorldError(
            "transition_indptr has length "
            + str(indptr.shape[0])
            + "; it must be S * A + 1 = "
            + str(S * A + 1)
            + " for features of shape (S, A, K) = ("
            + str(S)
            + ", "
            + str(A)
            + ", "
            + str(K)
            + ")"
        )
    if probs.shape[0] != indices.shape[0]:
        raise WorldError(
            "transition_probs has length " + str(probs.shape[0]) + "; it must equal the length "
            "of transition_indices, " + str(indices.shape[0])
        )
    if action_mask.shape[0] != S or action_mask.shape[1] != A:
        raise WorldError(
            "action_mask has shape ("
            + str(action_mask.shape[0])
            + ", "
            + str(action_mask.shape[1])
            + "); it must be (S, A) = ("
            + str(S)
            + ", "
            + str(A)
            + ")"
        )
    if terminal.shape[0] != S:
        raise WorldError(
            "terminal has length " + str(terminal.shape[0]) + "; it must be S = " + str(S)
        )


class OptimalQ(Op):
    """Optimal action values and successor features of the linear reward ``features @ w``.

    Inputs (in order): ``w (K,)``, ``features (S, A, K)``, ``indptr (S*A+1,)`` int64,
    ``indices (nnz,)`` int64, ``probs (nnz,)``, ``action_mask (S, A)`` bool,
    ``terminal (S,)`` bool; see :mod:`pm_birl.mdp` for their conventions.

    Outputs: ``Q (S, A)`` with ``Q[s, a] = Q*(s, a)`` for available pairs and 0 for
    unavailable pairs and terminal states (not ``-inf``, so products and gradients stay
    finite: mask them downstream), and ``psi (S, A, K)``, the successor features of the
    optimal policy.

    The Op is a generalised ufunc of signature :attr:`gufunc_signature`, so
    ``pytensor.graph.replace.vectorize_graph`` batches it (as a ``Blockwise``) over draws
    of ``w`` of shape ``(D, K)``, or over a batch of worlds of one shape.

    Parameters
    ----------
    discount : float
        Discount factor in ``[0, 1)``.
    cache : bool
        Use the per-thread policy cache (default). ``False`` solves from scratch on every
        evaluation (for benchmarks and checks).
    dense_max_states : int
        Worlds with at most this many states are evaluated by a dense LU solve.
    tol : float
        Tolerance of the iterative evaluation of larger worlds.
    """

    __props__ = ("discount", "cache", "dense_max_states", "tol")
    gufunc_signature = "(k),(s,a,k),(p),(n),(n),(s,a),(s)->(s,a),(s,a,k)"

    def __init__(
        self,
        discount: float,
        *,
        cache: bool = True,
        dense_max_states: int = DENSE_MAX_STATES,
        tol: float = 1e-12,
    ):
        self.discount = check_discount(discount, error=WorldError)
        self.cache = bool(cache)
        self.dense_max_states = check_int("dense_max_states", dense_max_states, lower=0)
        self.tol = check_positive("tol", tol)

    def make_node(self, *inputs) -> Apply:
        if len(inputs) != len(_INPUTS):
            raise TypeError(f"OptimalQ takes {len(_INPUTS)} inputs {_INPUTS}, got {len(inputs)}")
        converted = []
        for name, value in zip(_INPUTS, inputs, strict=True):
            dtype, ndim = _SPEC[name]
            var = pt.as_tensor_variable(value)
            if var.type.ndim != ndim:
                raise TypeError(
                    f"OptimalQ: `{name}` must be {ndim}-D, got {var.type.ndim}-D ({var.type})"
                )
            if var.type.dtype != dtype:
                if (dtype, var.type.dtype) not in _SAFE_CASTS:
                    raise TypeError(
                        f"OptimalQ: `{name}` must have dtype {dtype}, got {var.type.dtype}"
                    )
                var = pt.cast(var, dtype)
            converted.append(var)
        features = converted[1]
        S, A, K = features.type.shape
        return Apply(
            self,
            converted,
            [tensor(dtype="float64", shape=(S, A)), tensor(dtype="float64", shape=(S, A, K))],
        )

    def perform(self, node, inputs, output_storage) -> None:
        w, features, indptr, indices, probs, action_mask, terminal = inputs
        _check_shapes(w, features, indptr, indices, probs, action_mask, terminal)
        m = MDPArrays(indptr, indices, probs, features, action_mask, terminal, self.discount)
        use_cache = self.cache and _tls.AVAILABLE
        Q, psi = policy_cache.solve(
            policy_cache.key(), use_cache, m, w, self.dense_max_states, self.tol
        )
        output_storage[0][0] = Q
        output_storage[1][0] = psi

    def infer_shape(self, node, shapes):
        S, A, K = shapes[1]
        return [(S, A), (S, A, K)]

    def connection_pattern(self, node):
        # w and features reach both outputs; the integer and boolean structure does not
        # carry gradients; probs reach them (gradient not implemented).
        return [[True, True], [True, True], [False, False], [False, False], [True, True],
                [False, False], [False, False]]  # fmt: skip

    def pullback(self, inputs, outputs, cotangents):
        w = inputs[0]
        psi = outputs[1]
        gQ = cotangents[0]
        if isinstance(gQ.type, DisconnectedType):
            # psi is piecewise constant in w: its derivative is zero almost everywhere.
            gw = pt.zeros_like(w)
        else:
            gw = pt.tensordot(gQ, psi, axes=[[0, 1], [0, 1]])
        return [
            gw,
            grad_not_implemented(self, 1, inputs[1], "dQ*/dfeatures needs an adjoint solve"),
            disconnected_type(),
            disconnected_type(),
            grad_not_implemented(self, 4, inputs[4], "dQ*/dtransitions needs an adjoint solve"),
            disconnected_type(),
            disconnected_type(),
        ]


_solve_symbol = types.ExternalFunction(policy_cache.SOLVE_SYMBOL, policy_cache.SOLVE_SIGNATURE)


@register_funcify_and_cache_key(OptimalQ)
def _numba_funcify_optimal_q(op: OptimalQ, node=None, **kwargs):
    policy_cache.register_symbol()  # before the graph that calls it is linked
    key = policy_cache.key()
    use_cache = 1 if (op.cache and _tls.AVAILABLE) else 0
    discount, dense_max, tol = op.discount, op.dense_max_states, op.tol
    solve = _solve_symbol
    ptr = _tls._as_voidptr
    check_shapes = _check_shapes
    raise_world_error = policy_cache.raise_world_error

    @numba_njit
    def optimal_q_numba(w, features, indptr, indices, probs, action_mask, terminal):
        check_shapes(w, features, indptr, indices, probs, action_mask, terminal)
        w = np.ascontiguousarray(w)
        features = np.ascontiguousarray(features)
        indptr = np.ascontiguousarray(indptr)
        indices = np.ascontiguousarray(indices)
        probs = np.ascontiguousarray(probs)
        action_mask = np.ascontiguousarray(action_mask)
        terminal = np.ascontiguousarray(terminal)
        S, A, K = features.shape
        Q = np.empty((S, A))
        psi = np.empty((S, A, K))
        code = solve(
            key, use_cache, ptr(w.ctypes.data), ptr(features.ctypes.data), S, A, K,
            ptr(indptr.ctypes.data), ptr(indices.ctypes.data), indices.shape[0],
            ptr(probs.ctypes.data), ptr(action_mask.ctypes.data), ptr(terminal.ctypes.data),
            discount, dense_max, tol, ptr(Q.ctypes.data), ptr(psi.ctypes.data),
        )  # fmt: skip
        if code != 0:
            raise_world_error(code, S, A, K, indices.shape[0])
        return Q, psi

    props = f"{discount!r}_{use_cache}_{dense_max}_{tol!r}_{key}"
    # kernel_digest: the helpers inlined here (_check_shapes, raise_world_error) change it too
    cache_key = f"pm_birl.OptimalQ_{policy_cache.SOLVE_SYMBOL}_{props}_{kernel_digest()}"
    return optimal_q_numba, cache_key


class MDPTensors(NamedTuple):
    """Symbolic (or constant) planner arrays of one world, the data inputs of :class:`OptimalQ`."""

    features: pt.TensorVariable
    indptr: pt.TensorVariable
    indices: pt.TensorVariable
    probs: pt.TensorVariable
    action_mask: pt.TensorVariable
    terminal: pt.TensorVariable
    discount: float


def mdp_tensors(mdp: CompiledMDP) -> MDPTensors:
    """Constant tensors of a :class:`CompiledMDP` (model builders use ``pm.Data`` instead)."""
    return MDPTensors(
        features=pt.as_tensor_variable(mdp.features),
        indptr=pt.as_tensor_variable(mdp.indptr),
        indices=pt.as_tensor_variable(mdp.indices),
        probs=pt.as_tensor_variable(mdp.probs),
        action_mask=pt.as_tensor_variable(mdp.action_mask),
        terminal=pt.as_tensor_variable(mdp.terminal),
        discount=mdp.discount,
    )


def _as_tensors(mdp) -> MDPTensors:
    if isinstance(mdp, MDPTensors):
        return mdp
    if isinstance(mdp, CompiledMDP):
        return mdp_tensors(mdp)
    inner = getattr(mdp, "mdp", None)
    if isinstance(inner, CompiledMDP):
        return mdp_tensors(inner)
    raise TypeError(
        f"`mdp` must be MDPTensors, a CompiledMDP or a pm_birl world, got {type(mdp).__name__}"
    )


def optimal_q_and_psi(
    w, mdp, *, cache: bool = True
) -> tuple[pt.TensorVariable, pt.TensorVariable]:
    """Symbolic ``Q*[s, a]`` and successor features ``psi[s, a, k]`` of ``features @ w``.

    Parameters
    ----------
    w : TensorLike, shape (K,)
        Reward weights.
    mdp : MDPTensors, CompiledMDP or world
        The planner arrays; a CompiledMDP or world enters as constants.
    cache : bool
        Use the per-thread policy cache.

    Returns
    -------
    Q : TensorVariable, shape (S, A)
        0 for unavailable pairs and terminal states.
    psi : TensorVariable, shape (S, A, K)
    """
    m = _as_tensors(mdp)
    op = OptimalQ(m.discount, cache=cache)
    Q, psi = op(w, m.features, m.indptr, m.indices, m.probs, m.action_mask, m.terminal)
    return Q, psi


def optimal_q(w, mdp, *, cache: bool = True) -> pt.TensorVariable:
    """Symbolic ``Q*[s, a]`` of the reward ``features @ w``; see :func:`optimal_q_and_psi`.

    Examples
    --------
    >>> import numpy as np, pytensor, pytensor.tensor as pt
    >>> from pm_birl import GridWorld
    >>> from pm_birl.ops import optimal_q
    >>> world = GridWorld(size=4, n_features=2, seed=0)
    >>> w = pt.vector("w")
    >>> f = pytensor.function([w], optimal_q(w, world))
    >>> f(np.array([1.0, -1.0])).shape
    (16, 4)
    """
    return optimal_q_and_psi(w, mdp, cache=cache)[0]
