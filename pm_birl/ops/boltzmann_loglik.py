"""The Boltzmann log-likelihood of demonstrated pairs as one Op, and its pullback as another.

For demonstrations ``(s_i, a_i)``, ``i < D``, action values ``Q (S, A)`` and a rationality
``beta``,

.. math:: \\log P(a_i \\mid s_i) = \\beta Q[s_i, a_i]
          - \\log \\sum_{b\\,:\\,\\mathrm{mask}[s_i, b]} \\exp(\\beta Q[s_i, b]),

and with ``p[s, b]`` the policy and ``G[s] = sum_{i: s_i = s} g_i`` of a cotangent ``g (D,)``

.. math:: \\frac{\\partial}{\\partial Q[s, b]} \\sum_i g_i \\log P(a_i \\mid s_i)
          = \\beta \\Big(\\sum_{i:\\,(s_i, a_i) = (s, b)} g_i - G[s]\\, p[s, b]\\Big),
          \\qquad
          \\frac{\\partial}{\\partial \\beta} = \\sum_i g_i \\Big(Q[s_i, a_i]
          - \\sum_b p[s_i, b]\\, Q[s_i, b]\\Big).

Why an Op: as a PyTensor graph (a masked log-softmax of the whole ``(S, A)`` table, a
gather, a switch, casts and checks, and in the gradient an ``Alloc`` and an
``AdvancedIncSubtensor`` scatter) the likelihood was ~95 nodes and several passes over the
pairs. Here logp and gradient are one pass over the pairs each, ``O(D)``, plus the
log-policy of the demonstrated states, ``O(S' A)``. On the survey's 8x8 grid nutpie's
logp+gradient went from 73 to 51 us at 2440 pairs and from 104 to 73 us at 3820 (CPU time,
load 3-5); at 140 pairs (36 us) the planner Op's cost dominates and nothing changed.

Numerically the log-probability is ``(beta Q[s, a] - m) - log1p(sum_{b != j} exp(beta Q[s,
b] - m))`` with ``m = beta Q[s, j]`` the row's maximum over the available actions: shifted
by the maximum as PyTensor's log-softmax is, so finite and exact where a probability
underflows to 0 (``beta (max Q - Q[a]) > ~745``), and with ``log1p`` also exact for a
near-certain action (the log-softmax's ``log`` of a sum near 1 keeps ~1e-16 absolute).

:class:`DemonstrationCheck` is the data check that travels with the pairs (state in
``[0, S)``, action in ``[0, A)`` and available, state not terminal), one ``O(D)`` node
that raises :class:`~pm_birl.errors.DemonstrationError` naming the first bad pair,
whatever put the data in (``pm.set_data``, nutpie's ``with_data``) and in every mode.
"""

from __future__ import annotations

import numba
import numpy as np
import pytensor.tensor as pt
from pytensor.gradient import DisconnectedType, disconnected_type, grad_not_implemented
from pytensor.graph import Apply, Op
from pytensor.link.numba.dispatch.basic import numba_njit, register_funcify_and_cache_key
from pytensor.tensor.type import tensor

from pm_birl._numba_cache import kernel_digest  # also numba's cache folder for the kernels
from pm_birl.errors import DemonstrationError, WorldError

__all__ = [
    "BoltzmannLoglik",
    "BoltzmannLoglikGrad",
    "DemonstrationCheck",
    "boltzmann_loglik",
    "checked_demonstrations",
]

_HINT = " (pm_birl.swap_data validates new demonstrations and names the first bad pair)"
_SAFE_CASTS = {
    "float64": ("float32", "int8", "int16", "int32", "int64", "uint8", "uint16", "uint32"),
    "index": ("int8", "int16", "uint8", "uint16", "uint32"),
    "bool": (),
}
#: Integer dtypes the kernels take as they are (pm.Data stores integer arrays as int32):
#: a cast would cost a pass over the pairs and an allocation per evaluation.
_INDEX_DTYPES = ("int32", "int64")


def _as_input(op: str, name: str, value, dtype: str, ndim: int) -> pt.TensorVariable:
    """``value`` as a tensor of ``dtype`` and ``ndim``, cast where the cast loses nothing.

    ``dtype="index"`` keeps int32 and int64 and casts the narrower integers to int64.
    """
    var = pt.as_tensor_variable(value)
    if var.type.ndim != ndim:
        raise TypeError(f"{op}: `{name}` must be {ndim}-D, got {var.type.ndim}-D ({var.type})")
    if dtype == "index" and var.type.dtype in _INDEX_DTYPES:
        return var
    if var.type.dtype != dtype:
        if var.type.dtype not in _SAFE_CASTS[dtype]:
            expected = "int32 or int64" if dtype == "index" else dtype
            raise TypeError(f"{op}: `{name}` must have dtype {expected}, got {var.type.dtype}")
        var = pt.cast(var, "int64" if dtype == "index" else dtype)
    return var


# --- kernels --------------------------------------------------------------------------------
# Each kernel makes one pass over the pairs (the sizes that matter have D >> S A): the
# checks of a pass only remember the first bad index (a branch never taken), and the
# error, whose message costs allocations, is raised after the loop by _raise_pair_error.
@numba.njit(cache=True, nogil=True)
def _check_lengths(Q, states, actions, action_mask):
    """Raise where ``action_mask`` is not shaped like ``Q`` or the pairs' lengths differ."""
    S, A = Q.shape
    if action_mask.shape[0] != S or action_mask.shape[1] != A:
        raise WorldError(
            "action_mask has shape ("
            + str(action_mask.shape[0])
            + ", "
            + str(action_mask.shape[1])
            + "); it must be the shape of Q, (S, A) = ("
            + str(S)
            + ", "
            + str(A)
            + ")"
        )
    if actions.shape[0] != states.shape[0]:
        raise DemonstrationError(
            "demo_action has length "
            + str(actions.shape[0])
            + "; it must equal the length of demo_state, "
            + str(states.shape[0])
            + _HINT
        )


@numba.njit(cache=True, nogil=True)
def _raise_pair_error(code, i, s, a, S, A):
    """Raise the :class:`~pm_birl.errors.DemonstrationError` of a bad pair ``i``.

    ``code`` 1: state out of range, 2: action out of range, 3: terminal state,
    4: action unavailable.
    """
    at = "[" + str(i) + "] = "
    if code == 1:
        raise DemonstrationError(
            "demo_state" + at + str(s) + " is not a state index in [0, S), S = " + str(S) + _HINT
        )
    if code == 2:
        raise DemonstrationError(
            "demo_action" + at + str(a) + " is not an action in [0, A), A = " + str(A) + _HINT
        )
    if code == 3:
        raise DemonstrationError("demo_state" + at + str(s) + " is a terminal state" + _HINT)
    raise DemonstrationError(
        "demo_action"
        + at
        + str(a)
        + " is not available (action_mask) at demo_state"
        + at
        + str(s)
        + _HINT
    )


@numba.njit(cache=True, nogil=True)
def check_demonstrations(demo_state, demo_action, action_mask, terminal):
    """Raise :class:`~pm_birl.errors.DemonstrationError` at the first bad pair.

    A state outside ``[0, S)`` first (the first such pair), else the first pair whose
    action is outside ``[0, A)``, whose state is terminal, or whose action is not
    available there (``action_mask[s, a]``). One pass, ``O(D)``.
    """
    S, A = action_mask.shape
    if terminal.shape[0] != S:
        raise WorldError(
            "terminal has length " + str(terminal.shape[0]) + "; it must be S = " + str(S)
        )
    D = demo_state.shape[0]
    if demo_action.shape[0] != D:
        raise DemonstrationError(
            "demo_action has length "
            + str(demo_action.shape[0])
            + "; it must equal the length of demo_state, "
            + str(D)
            + _HINT
        )
    bad_state = -1
    first = -1
    code = 0
    for i in range(D):
        s = demo_state[i]
        if s < 0 or s >= S:
            bad_state = i
            break
        if first < 0:
            a = demo_action[i]
            if a < 0 or a >= A:
                first, code = i, 2
            elif terminal[s]:
                first, code = i, 3
            elif not action_mask[s, a]:
                first, code = i, 4
    if bad_state >= 0:
        _raise_pair_error(1, bad_state, demo_state[bad_state], demo_action[bad_state], S, A)
    if first >= 0:
        _raise_pair_error(code, first, demo_state[first], demo_action[first], S, A)


@numba.njit(cache=True, nogil=True)
def _log_policy_row(Q, beta, action_mask, s, out):
    """``out[s, b] = log P(b | s)`` over the available ``b`` (``-inf`` elsewhere).

    As ``(beta Q[s, b] - m) - log1p(sum_{c != j} exp(beta Q[s, c] - m))``, ``m = beta Q[s,
    j]`` the row's maximum: the log-softmax's shift by the maximum, and ``log1p`` of the
    other terms keeps near-certain actions' log-probabilities (``-1e-5``, say) exact to
    their last digits, where ``log`` of a sum near 1 loses them.
    """
    A = Q.shape[1]
    m = -np.inf
    j = -1
    for b in range(A):
        if action_mask[s, b]:
            x = beta * Q[s, b]
            if j < 0 or x > m:
                m = x
                j = b
    acc = 0.0
    for b in range(A):
        if action_mask[s, b] and b != j:
            acc += np.exp(beta * Q[s, b] - m)
    log_z = np.log1p(acc)
    for b in range(A):
        out[s, b] = (beta * Q[s, b] - m) - log_z if action_mask[s, b] else -np.inf


@numba.njit(cache=True, nogil=True)
def loglik_kernel(Q, beta, states, actions, action_mask):
    """Per-pair Boltzmann log-likelihood, shape ``(D,)``; see :class:`BoltzmannLoglik`.

    The log-policy table of the demonstrated states (all states where ``D >= S``, else
    those marked in a first pass), then one gather.
    """
    _check_lengths(Q, states, actions, action_mask)
    S, A = Q.shape
    D = states.shape[0]
    table = np.empty((S, A))
    bad = -1
    if D >= S:
        for s in range(S):
            _log_policy_row(Q, beta, action_mask, s, table)
    else:
        used = np.zeros(S, dtype=np.bool_)
        for i in range(D):
            s = states[i]
            if s < 0 or s >= S:
                bad = i
                break
            if not used[s]:
                used[s] = True
                _log_policy_row(Q, beta, action_mask, s, table)
    out = np.empty(D)
    if bad < 0:
        for i in range(D):
            s = states[i]
            a = actions[i]
            if s < 0 or s >= S:
                bad = i
                break
            out[i] = table[s, a] if a >= 0 and a < A else -np.inf
    if bad >= 0:
        _raise_pair_error(1, bad, states[bad], actions[bad], S, A)
    return out


@numba.njit(cache=True, nogil=True)
def loglik_grad_kernel(g, Q, beta, states, actions, action_mask):
    """Pullback of :func:`loglik_kernel`: ``(gQ (S, A), gbeta ())``.

    One pass sums the cotangent per pair, ``C[s, a] = sum_{i: (s_i, a_i) = (s, a)} g_i``;
    then per state ``G = sum_a C[s, a]`` over the available ``a`` and ``gQ[s] = beta (C[s]
    - G p[s])``, ``gbeta = sum_s (C[s] . Q[s] - G p[s] . Q[s])`` (the policy ``p`` only where
    ``G != 0``). Pairs whose logp is ``-inf`` (action out of range or unavailable)
    contribute nothing.
    """
    _check_lengths(Q, states, actions, action_mask)
    S, A = Q.shape
    D = states.shape[0]
    if g.shape[0] != D:
        raise ValueError("BoltzmannLoglikGrad: the cotangent must have the length of states")
    C = np.zeros((S, A))
    bad = -1
    for i in range(D):
        s = states[i]
        a = actions[i]
        if s < 0 or s >= S:
            bad = i
            break
        if a >= 0 and a < A:
            C[s, a] += g[i]
    if bad >= 0:
        _raise_pair_error(1, bad, states[bad], actions[bad], S, A)
    gbeta = 0.0
    p = np.empty((S, A))
    for s in range(S):
        G = 0.0
        for a in range(A):
            if action_mask[s, a]:
                G += C[s, a]
                gbeta += C[s, a] * Q[s, a]
            else:
                C[s, a] = 0.0
        if G != 0.0:
            _log_policy_row(Q, beta, action_mask, s, p)
            expected_q = 0.0
            for a in range(A):
                if action_mask[s, a]:
                    pa = np.exp(p[s, a])
                    C[s, a] -= G * pa
                    expected_q += pa * Q[s, a]
            gbeta -= G * expected_q
        for a in range(A):
            C[s, a] *= beta
    out = np.empty(())
    out[()] = gbeta
    return C, out


# --- Ops ------------------------------------------------------------------------------------
class DemonstrationCheck(Op):
    """``demo_state``, unchanged, once the pairs are checked against the world.

    Inputs: ``demo_state (D,)`` and ``demo_action (D,)`` int32 or int64, ``action_mask
    (S, A)`` bool, ``terminal (S,)`` bool. Output: ``demo_state`` (a view). Raises
    :class:`~pm_birl.errors.DemonstrationError` naming the first pair whose state is not in
    ``[0, S)``, is terminal, or whose action is not in ``[0, A)`` or not available there.
    Route every use of the pairs through the output so that the check runs with them.
    """

    __props__ = ()
    view_map = {0: [0]}

    def make_node(self, demo_state, demo_action, action_mask, terminal) -> Apply:
        name = type(self).__name__
        inputs = [
            _as_input(name, "demo_state", demo_state, "index", 1),
            _as_input(name, "demo_action", demo_action, "index", 1),
            _as_input(name, "action_mask", action_mask, "bool", 2),
            _as_input(name, "terminal", terminal, "bool", 1),
        ]
        return Apply(self, inputs, [inputs[0].type()])

    def perform(self, node, inputs, output_storage) -> None:
        check_demonstrations(*inputs)
        output_storage[0][0] = inputs[0]

    def infer_shape(self, node, shapes):
        return [shapes[0]]

    def connection_pattern(self, node):
        return [[False] for _ in node.inputs]

    def pullback(self, inputs, outputs, cotangents):
        return [disconnected_type() for _ in inputs]


class BoltzmannLoglik(Op):
    """Per-demonstration Boltzmann log-likelihood ``beta Q[s_i, a_i] - logsumexp``.

    Inputs (in order): ``Q (S, A)`` float64, ``beta ()`` float64, ``states (D,)`` and
    ``actions (D,)`` int32 or int64, ``action_mask (S, A)`` bool. Output: ``logp (D,)`` float64,
    ``logp[i] = beta Q[s_i, a_i] - log sum_{b available at s_i} exp(beta Q[s_i, b])``;
    ``-inf`` where ``a_i`` is outside ``[0, A)`` or not available at ``s_i``. A state
    outside ``[0, S)`` raises :class:`~pm_birl.errors.DemonstrationError` (it would index
    out of bounds); the availability and terminal checks of demonstrated data are
    :class:`DemonstrationCheck`'s.

    The pullback w.r.t. ``Q`` and ``beta`` is :class:`BoltzmannLoglikGrad`, one node.
    """

    __props__ = ()

    def make_node(self, Q, beta, states, actions, action_mask) -> Apply:
        name = type(self).__name__
        inputs = [
            _as_input(name, "Q", Q, "float64", 2),
            _as_input(name, "beta", beta, "float64", 0),
            _as_input(name, "states", states, "index", 1),
            _as_input(name, "actions", actions, "index", 1),
            _as_input(name, "action_mask", action_mask, "bool", 2),
        ]
        D = inputs[2].type.shape[0]
        return Apply(self, inputs, [tensor(dtype="float64", shape=(D,))])

    def perform(self, node, inputs, output_storage) -> None:
        Q, beta, states, actions, action_mask = inputs
        output_storage[0][0] = loglik_kernel(Q, float(beta), states, actions, action_mask)

    def infer_shape(self, node, shapes):
        return [shapes[2]]

    def connection_pattern(self, node):
        return [[True], [True], [False], [False], [False]]

    def pullback(self, inputs, outputs, cotangents):
        Q, beta, states, actions, action_mask = inputs
        (g,) = cotangents
        if isinstance(g.type, DisconnectedType):
            gQ, gbeta = pt.zeros_like(Q), pt.zeros_like(beta)
        else:
            gQ, gbeta = BoltzmannLoglikGrad()(g, Q, beta, states, actions, action_mask)
        return [gQ, gbeta, disconnected_type(), disconnected_type(), disconnected_type()]


class BoltzmannLoglikGrad(Op):
    """The pullback of :class:`BoltzmannLoglik`: a cotangent ``g (D,)`` to ``gQ (S, A)``
    and ``gbeta ()``.

    Inputs: ``g (D,)``, then :class:`BoltzmannLoglik`'s inputs. Pairs whose log-likelihood
    is ``-inf`` contribute nothing. Second derivatives are not implemented (NUTS and the
    other samplers need none).
    """

    __props__ = ()

    def make_node(self, g, Q, beta, states, actions, action_mask) -> Apply:
        name = type(self).__name__
        inputs = [
            _as_input(name, "g", g, "float64", 1),
            _as_input(name, "Q", Q, "float64", 2),
            _as_input(name, "beta", beta, "float64", 0),
            _as_input(name, "states", states, "index", 1),
            _as_input(name, "actions", actions, "index", 1),
            _as_input(name, "action_mask", action_mask, "bool", 2),
        ]
        S, A = inputs[1].type.shape
        outputs = [tensor(dtype="float64", shape=(S, A)), tensor(dtype="float64", shape=())]
        return Apply(self, inputs, outputs)

    def perform(self, node, inputs, output_storage) -> None:
        g, Q, beta, states, actions, action_mask = inputs
        gQ, gbeta = loglik_grad_kernel(g, Q, float(beta), states, actions, action_mask)
        output_storage[0][0] = gQ
        output_storage[1][0] = gbeta

    def infer_shape(self, node, shapes):
        return [shapes[1], ()]

    def connection_pattern(self, node):
        return [[True, True], [True, True], [True, True]] + [[False, False]] * 3

    def pullback(self, inputs, outputs, cotangents):
        why = "second derivatives of the Boltzmann log-likelihood are not implemented"
        return [
            grad_not_implemented(self, 0, inputs[0], why),
            grad_not_implemented(self, 1, inputs[1], why),
            grad_not_implemented(self, 2, inputs[2], why),
            disconnected_type(),
            disconnected_type(),
            disconnected_type(),
        ]


# --- numba implementations ----------------------------------------------------------------
# kernel_digest in the keys: an edit to any kernel file (the helpers above) changes them
@register_funcify_and_cache_key(DemonstrationCheck)
def _numba_funcify_demonstration_check(op, node=None, **kwargs):
    check = check_demonstrations

    @numba_njit
    def demonstration_check_numba(demo_state, demo_action, action_mask, terminal):
        check(demo_state, demo_action, action_mask, terminal)
        return demo_state

    return demonstration_check_numba, f"pm_birl.DemonstrationCheck_{kernel_digest()}"


@register_funcify_and_cache_key(BoltzmannLoglik)
def _numba_funcify_boltzmann_loglik(op, node=None, **kwargs):
    kernel = loglik_kernel

    @numba_njit
    def boltzmann_loglik_numba(Q, beta, states, actions, action_mask):
        return kernel(Q, beta[()], states, actions, action_mask)

    return boltzmann_loglik_numba, f"pm_birl.BoltzmannLoglik_{kernel_digest()}"


@register_funcify_and_cache_key(BoltzmannLoglikGrad)
def _numba_funcify_boltzmann_loglik_grad(op, node=None, **kwargs):
    kernel = loglik_grad_kernel

    @numba_njit
    def boltzmann_loglik_grad_numba(g, Q, beta, states, actions, action_mask):
        return kernel(g, Q, beta[()], states, actions, action_mask)

    return boltzmann_loglik_grad_numba, f"pm_birl.BoltzmannLoglikGrad_{kernel_digest()}"


# --- functions ------------------------------------------------------------------------------
def boltzmann_loglik(Q, beta, states, actions, action_mask) -> pt.TensorVariable:
    """Symbolic per-demonstration Boltzmann log-likelihood; see :class:`BoltzmannLoglik`.

    Parameters
    ----------
    Q : TensorLike, shape (S, A)
        Action values (unavailable entries are ignored).
    beta : TensorLike, shape ()
        Rationality.
    states, actions : TensorLike, shape (D,)
        The demonstrated pairs.
    action_mask : TensorLike, shape (S, A)
        Available actions.

    Returns
    -------
    TensorVariable, shape (D,)
        ``log P(actions[i] | states[i])``.

    Examples
    --------
    >>> import numpy as np, pytensor.tensor as pt
    >>> from pm_birl.ops import boltzmann_loglik
    >>> Q = np.array([[1.0, 0.0], [0.0, 2.0]])
    >>> mask = np.array([[True, True], [True, False]])
    >>> logp = boltzmann_loglik(Q, 1.0, [0, 1, 1], [0, 0, 1], mask).eval()
    >>> np.round(logp, 4)
    array([-0.3133,  0.    ,    -inf])
    """
    return BoltzmannLoglik()(Q, beta, states, actions, action_mask)


def checked_demonstrations(demo_state, demo_action, action_mask, terminal) -> pt.TensorVariable:
    """``demo_state`` behind :class:`DemonstrationCheck` (shape ``(D,)``, its dtype).

    Parameters
    ----------
    demo_state, demo_action : TensorLike, shape (D,)
        The demonstrated pairs.
    action_mask : TensorLike, shape (S, A)
        Available actions.
    terminal : TensorLike, shape (S,)
        Terminal states.
    """
    return DemonstrationCheck()(demo_state, demo_action, action_mask, terminal)
