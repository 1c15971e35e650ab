"""The controller-graph planner: value and policy iteration, policy evaluation, successor features.

Every function takes a world (anything with a ``.mdp`` attribute, such as
:class:`~pm_birl.ControllerGraph` or :class:`~pm_birl.GridWorld`) or a
:class:`~pm_birl.mdp.CompiledMDP`, and linear reward weights ``w`` of shape ``(K,)``
(``R[s, a] = features[s, a] @ w``). The work is done by the numba kernels in
:mod:`pm_birl.planning.kernels` on the sparse transition arrays; no ``S x S`` matrix is
built unless ``S <= dense_max_states``.

Returned arrays follow the conventions of :mod:`pm_birl.planning.kernels`:
``Q[s, a]`` is ``-inf`` for unavailable actions and 0 in terminal states.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from pm_birl._validation import (
    as_index_array,
    check_positive,
    check_stochastic_policy,
    check_weights,
)
from pm_birl.errors import ParameterError, WorldError
from pm_birl.mdp import CompiledMDP
from pm_birl.planning import components, kernels

__all__ = [
    "DENSE_MAX_STATES",
    "SOLVERS",
    "PlanResult",
    "as_mdp",
    "optimal_q",
    "optimal_policy",
    "value_iteration",
    "policy_iteration",
    "policy_evaluation",
    "successor_features",
    "boltzmann_policy",
    "uniform_policy",
    "policy_values",
]

#: Worlds with at most this many states are evaluated by a dense LU solve; larger ones by the
#: direct solve in the sparse envelope of ``I - gamma P_pi`` or by Gauss-Seidel sweeps,
#: as the measured cost model of :func:`pm_birl.planning.evaluation.choose_solver` says.
DENSE_MAX_STATES = 256

#: The evaluations of worlds above ``dense_max_states`` (the ``solver`` argument).
SOLVERS = {
    "auto": kernels.AUTO,
    "direct": kernels.DIRECT,
    "gauss_seidel": kernels.GAUSS_SEIDEL,
}


def _solver(solver) -> int:
    if not isinstance(solver, str) or solver not in SOLVERS:
        raise ParameterError(f"`solver` must be one of {tuple(SOLVERS)}, got {solver!r}")
    return SOLVERS[solver]


@dataclass(frozen=True)
class PlanResult:
    """Result of a planner call.

    Attributes
    ----------
    Q : ndarray, shape (S, A)
        Optimal action values ``Q*[s, a]``.
    V : ndarray, shape (S,)
        Optimal state values ``V*[s] = max_a Q*[s, a]``.
    policy : ndarray of int64, shape (S,)
        A greedy optimal policy, ``policy[s] = argmax_a Q*[s, a]``.
    n_iter : int
        Sweeps (value iteration) or improvement steps (policy iteration).
    psi : ndarray, shape (S, A, K), or None
        Successor features of ``policy`` (policy iteration only).
    """

    Q: np.ndarray
    V: np.ndarray
    policy: np.ndarray
    n_iter: int
    psi: np.ndarray | None = None


def as_mdp(world) -> CompiledMDP:
    """Return the :class:`CompiledMDP` of ``world`` (a world or already a CompiledMDP)."""
    if isinstance(world, CompiledMDP):
        return world
    mdp = getattr(world, "mdp", None)
    if isinstance(mdp, CompiledMDP):
        return mdp
    raise TypeError(
        f"`world` must be a pm_birl world (ControllerGraph, GridWorld) or a CompiledMDP, "
        f"got {type(world).__name__}"
    )


def _weights(mdp: CompiledMDP, w) -> np.ndarray:
    return check_weights("w", w, mdp.feature_names)


def _policy(mdp: CompiledMDP, policy) -> np.ndarray:
    pi = as_index_array("policy", policy, upper=mdp.n_actions, error=WorldError, what="action")
    if pi.shape[0] != mdp.n_states:
        raise WorldError(f"`policy` must have shape ({mdp.n_states},), got {pi.shape}")
    live = ~mdp.terminal
    bad = live & ~mdp.action_mask[np.arange(mdp.n_states), pi]
    if bad.any():
        s = int(np.flatnonzero(bad)[0])
        raise WorldError(f"`policy`[{s}] = {int(pi[s])} is not an available action in state {s}")
    return pi


def value_iteration(world, w, *, tol: float = 1e-10, max_iter: int = 1_000_000) -> PlanResult:
    """Value iteration to ``||V - V*||_inf <= tol``.

    Parameters
    ----------
    world : world or CompiledMDP
    w : array_like, shape (K,)
        Reward weights.
    tol : float
        Bound on the sup-norm error of ``V`` (from the contraction bound
        ``||V_{n+1} - V*|| <= gamma / (1 - gamma) ||V_{n+1} - V_n||``).
    max_iter : int
        Maximum number of sweeps.
    """
    mdp = as_mdp(world)
    w = _weights(mdp, w)
    tol = check_positive("tol", tol)
    m = mdp.arrays
    V, Q, n = kernels.value_iteration(
        m, mdp.features @ w, tol, int(max_iter), np.zeros(mdp.n_states)
    )
    pi = kernels.greedy(m, Q)
    return PlanResult(Q=Q, V=V, policy=pi, n_iter=int(n))


def _components_of(mdp: CompiledMDP, dense_max_states: int):
    """The condensation of ``mdp``'s graph where the SCC path applies, else None
    (:func:`~pm_birl.planning.components.use_components`)."""
    if mdp.n_states <= dense_max_states:
        return None
    cond = components.condensation(mdp.arrays)
    if components.use_components(cond[2], mdp.n_states, dense_max_states):
        return cond
    return None


def policy_iteration(
    world,
    w,
    *,
    policy=None,
    tol: float = 1e-10,
    dense_max_states: int = DENSE_MAX_STATES,
    max_iter: int = 1_000_000,
    max_policy_iter: int = 10_000,
    solver: str = "auto",
) -> PlanResult:
    """Policy iteration with exact (or ``tol``-accurate) evaluation, warm-started from ``policy``.

    Parameters
    ----------
    world : world or CompiledMDP
    w : array_like, shape (K,)
        Reward weights.
    policy : array_like of int, shape (S,), optional
        Starting policy; the first available action of each state by default.
    tol : float
        Sup-norm error bound of the Gauss-Seidel evaluation (``S > dense_max_states``); it
        stops at the residual ``tol * (1 - gamma)``, or at float64's rounding of it where
        that is smaller (:func:`~pm_birl.planning.evaluation.residual_target`).
    dense_max_states : int
        Largest ``S`` solved with a dense LU factorisation.
    max_iter : int
        Most Gauss-Seidel sweeps per evaluation.
    max_policy_iter : int
        Most improvement steps.
    solver : {"auto", "direct", "gauss_seidel"}
        Evaluation above ``dense_max_states``: the direct solve in the sparse envelope of
        ``I - gamma P_pi`` (exact, no ``S x S`` array), Gauss-Seidel sweeps, or the cheaper
        of the two by the measured cost model
        (:func:`~pm_birl.planning.evaluation.choose_solver`).

    Returns
    -------
    PlanResult
        With ``psi``, the successor features of the returned optimal policy.

    Notes
    -----
    A world of more than ``dense_max_states`` states whose graph has many strongly
    connected components (a time-expanded graph, a DAG with cyclic blocks) is solved in
    one pass over them, sinks first (:mod:`pm_birl.planning.components`): the same
    policy, ``Q`` and ``psi`` (to rounding), without improvement iterations outside the
    cyclic components; ``policy`` is then not needed, and ``n_iter`` is 1 plus the
    improvement steps of the cyclic components.
    """
    mdp = as_mdp(world)
    w = _weights(mdp, w)
    tol = check_positive("tol", tol)
    pi0 = np.zeros(mdp.n_states, dtype=np.int64) if policy is None else _policy(mdp, policy)
    settings = kernels.SolverSettings(
        int(dense_max_states), tol, int(max_iter), int(max_policy_iter), _solver(solver)
    )
    cond = _components_of(mdp, settings.dense_max_states)
    if cond is None:
        pi, psi, Q, n = kernels.policy_iteration(mdp.arrays, w, pi0, settings)
    else:  # the same result, in one pass over the strongly connected components
        pi, psi, Q, n = components.solve_components(mdp.arrays, w, cond, settings)
        n += 1
    V = np.where(mdp.terminal, 0.0, Q[np.arange(mdp.n_states), pi])
    return PlanResult(Q=Q, V=V, policy=pi, n_iter=int(n), psi=psi)


def optimal_q(world, w, *, method: str = "auto", tol: float = 1e-10) -> np.ndarray:
    """Optimal action values ``Q*[s, a]`` of the reward ``features @ w``.

    Parameters
    ----------
    world : world or CompiledMDP
    w : array_like, shape (K,)
    method : {"auto", "policy_iteration", "value_iteration"}
        ``"auto"`` uses policy iteration with an exact dense solve for small worlds, the
        exact pass over the strongly connected components for larger worlds of many
        components (:mod:`pm_birl.planning.components`: time-expanded graphs), and value
        iteration on the sparse arrays for other worlds of more than
        :data:`DENSE_MAX_STATES` states.
    tol : float
        Sup-norm tolerance of the iterative solvers.

    Returns
    -------
    ndarray, shape (S, A)
    """
    mdp = as_mdp(world)
    methods = ("auto", "policy_iteration", "value_iteration")
    if method not in methods:
        raise ParameterError(f"`method` must be one of {methods}, got {method!r}")
    if method == "auto":
        small = mdp.n_states <= DENSE_MAX_STATES
        exact = small or _components_of(mdp, DENSE_MAX_STATES) is not None
        method = "policy_iteration" if exact else "value_iteration"
    if method == "policy_iteration":
        return policy_iteration(mdp, w, tol=tol).Q
    return value_iteration(mdp, w, tol=tol).Q


def optimal_policy(world, w, **kwargs) -> np.ndarray:
    """A greedy optimal policy ``pi[s]`` of the reward ``features @ w``; see :func:`optimal_q`."""
    mdp = as_mdp(world)
    return kernels.greedy(mdp.arrays, optimal_q(mdp, w, **kwargs))


def successor_features(
    world,
    policy,
    *,
    tol: float = 1e-12,
    dense_max_states: int = DENSE_MAX_STATES,
    solver: str = "auto",
) -> np.ndarray:
    """Successor features ``psi[s, a, k]`` of a deterministic ``policy`` (shape ``(S,)``).

    ``Q^pi = psi @ w`` for every ``w``; ``psi`` is 0 for unavailable pairs and terminal
    states. ``tol``, ``dense_max_states`` and ``solver`` as in :func:`policy_iteration`
    (whose notes say when the evaluation goes component by component).
    """
    mdp = as_mdp(world)
    pi = _policy(mdp, policy)
    tol = check_positive("tol", tol)
    settings = kernels.SolverSettings(int(dense_max_states), tol, 1_000_000, 0, _solver(solver))
    cond = _components_of(mdp, settings.dense_max_states)
    if cond is None:
        return kernels.successor_features(mdp.arrays, pi, settings)
    X0 = np.zeros((mdp.n_states, mdp.n_features))
    X = components.evaluate_components(mdp.arrays, pi, cond, settings, X0)
    return kernels.lift(mdp.arrays, X, mdp.features)


def _stochastic_transitions(mdp: CompiledMDP, probs: np.ndarray) -> sp.csr_array:
    S, A = mdp.n_states, mdp.n_actions
    weights = np.where(mdp.terminal[:, None], 0.0, probs).ravel()
    rows = np.repeat(np.arange(S * A), np.diff(mdp.indptr)) // A
    vals = mdp.probs * np.repeat(weights, np.diff(mdp.indptr))
    return sp.csr_array((vals, (rows, mdp.indices)), shape=(S, S))


def policy_evaluation(world, policy, w) -> np.ndarray:
    """Exact value ``V^pi[s]`` of a policy under the reward ``features @ w``.

    Parameters
    ----------
    world : world or CompiledMDP
    policy : array_like
        Deterministic, shape ``(S,)`` of action indices, or stochastic, shape ``(S, A)``
        of probabilities over the available actions (rows summing to 1).
    w : array_like, shape (K,)

    Returns
    -------
    ndarray, shape (S,)
        Solved by a sparse direct solve of ``(I - gamma P_pi) V = r_pi``.
    """
    mdp = as_mdp(world)
    w = _weights(mdp, w)
    S, A = mdp.n_states, mdp.n_actions
    arr = np.asarray(policy)
    if arr.ndim == 1:
        pi = _policy(mdp, arr)
        probs = np.zeros((S, A))
        probs[np.arange(S), pi] = 1.0
    else:
        probs = check_stochastic_policy(
            "policy", arr, action_mask=mdp.action_mask, terminal=mdp.terminal, error=WorldError
        )
    R = np.where(mdp.action_mask, mdp.features @ w, 0.0)
    r_pi = np.where(mdp.terminal, 0.0, (probs * R).sum(axis=1))
    P_pi = _stochastic_transitions(mdp, probs)
    M = sp.identity(S, format="csc") - mdp.discount * P_pi.tocsc()
    return np.asarray(spla.spsolve(M, r_pi), dtype=np.float64).reshape(S)


def boltzmann_policy(Q, beta: float, action_mask=None) -> np.ndarray:
    """Boltzmann (softmax) policy ``pi[s, a] ∝ exp(beta * Q[s, a])`` over available actions.

    Available actions are ``action_mask`` (the finite entries of ``Q`` by default). A row
    with no available action (all ``-inf``, or all False in ``action_mask``, as for a
    terminal goal state) is all zeros, without a warning: there is nothing to choose there.
    """
    Q = np.asarray(Q, dtype=np.float64)
    beta = check_positive("beta", beta)
    mask = np.isfinite(Q) if action_mask is None else np.asarray(action_mask, dtype=bool)
    z = np.where(mask, beta * np.where(mask, Q, 0.0), -np.inf)
    top = z.max(axis=1, keepdims=True)
    p = np.exp(z - np.where(np.isfinite(top), top, 0.0))
    total = p.sum(axis=1, keepdims=True)
    return np.divide(p, total, out=np.zeros_like(p), where=total > 0)


def uniform_policy(world) -> np.ndarray:
    """The uniform random policy over the available actions, shape ``(S, A)``."""
    mdp = as_mdp(world)
    m = mdp.action_mask.astype(np.float64)
    n = m.sum(axis=1, keepdims=True)
    return np.divide(m, n, out=np.zeros_like(m), where=n > 0)


from pm_birl.planning.batch import policy_values  # noqa: E402  (batch uses as_mdp above)
