"""Many rewards in one compiled call: the optimal policy of each and its value under another.

The per-draw metrics of a posterior (:func:`pm_birl.metrics.posterior_evd`, the policy loss
of every draw) ask the same two questions of thousands of weight vectors ``W[d]``: which
policy is optimal for ``features @ W[d]``, and what is it worth under the true reward? One
numba kernel answers both for every row: policy iteration for the first row, then
:func:`~pm_birl.planning.kernels.warm_start` from the previous row's policy (consecutive
posterior draws are close, so most rows cost one ``S x A x K`` product and no solve), and the
value under ``w_eval`` read off the successor features that policy iteration keeps,
``V[d, s] = psi[s, pi_d(s)] . w_eval``, with no separate evaluation.
"""

from __future__ import annotations

import numba
import numpy as np

import pm_birl._numba_cache  # noqa: F401  (numba's cache folder for these kernels)
from pm_birl._validation import check_positive
from pm_birl.errors import ParameterError
from pm_birl.planning.components import solve_components, warm_start_components
from pm_birl.planning.kernels import SolverSettings, policy_iteration, warm_start

__all__ = ["policy_values"]

_jit = numba.njit(cache=True, nogil=True)


@_jit
def _policy_values(m, W, w_eval, settings, cond, scc):
    n, K = W.shape
    S = m.features.shape[0]
    V = np.zeros((n, S))
    P = np.zeros((n, S), dtype=np.int64)
    pi = np.zeros(S, dtype=np.int64)
    psi = np.zeros((S, m.features.shape[1], K))
    steps = 0
    for d in range(n):
        if scc:  # the pass over the strongly connected components (components.py)
            if d == 0:
                pi, psi, _, k = solve_components(m, W[d], cond, settings)
            else:
                pi, psi, _, k = warm_start_components(m, W[d], pi, psi, cond, settings)
        elif d == 0:
            pi, psi, _, k = policy_iteration(m, W[d], pi, settings)
        else:
            pi, psi, _, k = warm_start(m, W[d], pi, psi, settings)
        steps += k
        for s in range(S):
            P[d, s] = pi[s]
            if not m.terminal[s]:
                v = 0.0
                for j in range(K):
                    v += psi[s, pi[s], j] * w_eval[j]
                V[d, s] = v
    return V, P, steps


def policy_values(
    world,
    W,
    w_eval,
    *,
    tol: float = 1e-10,
    dense_max_states: int | None = None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """The optimal policy of each row of ``W`` and its state values under ``w_eval``.

    Parameters
    ----------
    world : world or CompiledMDP
    W : array_like, shape (n, K)
        Reward weights, one row per reward (e.g. posterior draws, chain-major).
    w_eval : array_like, shape (K,)
        The weights the policies are valued under (e.g. the true reward).
    tol : float, default 1e-10
        Tolerance of the iterative evaluation (worlds of more than ``dense_max_states``
        states); smaller worlds are solved exactly.
    dense_max_states : int, optional
        Largest world solved with a dense LU (default
        :data:`pm_birl.planning.DENSE_MAX_STATES`).

    Returns
    -------
    V : ndarray, shape (n, S)
        ``V[d, s]``: the value from ``s`` of the optimal policy of ``W[d]`` under
        ``features @ w_eval`` (0 at terminal states).
    policies : ndarray of int64, shape (n, S)
        ``policies[d, s]``: that policy's action (the lowest of tied optimal actions, as
        :func:`pm_birl.planning.policy_iteration` returns it).
    n_steps : int
        Policy-improvement steps over all rows (0 for a row whose predecessor's policy was
        still optimal).
    """
    from pm_birl.planning import DENSE_MAX_STATES, _components_of, as_mdp

    mdp = as_mdp(world)
    K = mdp.n_features
    W = np.ascontiguousarray(W, dtype=np.float64)
    if W.ndim != 2 or W.shape[1] != K or W.shape[0] < 1:
        raise ParameterError(f"`W` must have shape (n >= 1, {K}), got {W.shape}")
    if not np.isfinite(W).all():
        raise ParameterError("`W` must be finite; it holds NaN or infinite entries")
    w_eval = np.ascontiguousarray(w_eval, dtype=np.float64)
    if w_eval.shape != (K,) or not np.isfinite(w_eval).all():
        raise ParameterError(f"`w_eval` must be finite with shape ({K},), got {w_eval.shape}")
    tol = check_positive("tol", tol)
    dense = DENSE_MAX_STATES if dense_max_states is None else int(dense_max_states)
    settings = SolverSettings(dense, tol, 1_000_000, 10_000)
    cond = _components_of(mdp, dense)
    scc = cond is not None
    if cond is None:  # typed placeholders: the whole-world path reads none of them
        z = np.zeros(0, dtype=np.int64)
        cond = (z, z, np.zeros(1, dtype=np.int64), np.zeros(0, dtype=bool))
    V, P, steps = _policy_values(mdp.arrays, W, w_eval, settings, cond, scc)
    return V, P, int(steps)
