"""Trajectory values ``zeta(xi, w) = sum_{(s, a) in xi} Q*(s, a; w)`` as a PyTensor graph.

A trajectory ``xi`` enters through its visit counts ``counts[j, s, a]``: how many times
trajectory ``j`` took action slot ``a`` in state ``s``. Then

.. math:: \\zeta_j(w) = \\sum_{s, a} \\mathrm{counts}[j, s, a] \\, Q^*(s, a; w),

a contraction of the :class:`~pm_birl.ops.optimal_q.OptimalQ` output. No new Op is
needed: ``OptimalQ`` has a numba implementation and an exact pullback (the successor
features ``psi`` of the optimal policy), and the contraction is a reshape and a matrix
product, which PyTensor differentiates and compiles to numba itself. So, away from ties
between actions,

.. math:: \\frac{\\partial \\zeta_j}{\\partial w_k}
    = \\sum_{s, a} \\mathrm{counts}[j, s, a] \\, \\psi^{\\pi^*}(s, a, k),

the discounted feature expectations of following the optimal policy after each step of
the trajectory.
"""

from __future__ import annotations

import pytensor.tensor as pt

from pm_birl.ops.optimal_q import optimal_q

__all__ = ["contract_counts", "trajectory_values"]


def contract_counts(Q, counts) -> pt.TensorVariable:
    """``zeta[j] = sum_{s, a} counts[j, s, a] * Q[s, a]``.

    Parameters
    ----------
    Q : TensorLike, shape (S, A)
        Action values (0 at unavailable pairs and terminal states, as ``OptimalQ``
        returns them).
    counts : TensorLike, shape (n, S, A)
        Visit counts of ``n`` trajectories.

    Returns
    -------
    TensorVariable, shape (n,)

    Raises
    ------
    TypeError
        If ``Q`` is not 2-D or ``counts`` is not 3-D.
    """
    Q = pt.as_tensor_variable(Q)
    counts = pt.as_tensor_variable(counts)
    if Q.type.ndim != 2:
        raise TypeError(f"contract_counts: `Q` must be 2-D (S, A), got {Q.type.ndim}-D ({Q.type})")
    if counts.type.ndim != 3:
        raise TypeError(
            f"contract_counts: `counts` must be 3-D (n, S, A), got {counts.type.ndim}-D "
            f"({counts.type})"
        )
    if counts.type.dtype != "float64":
        counts = pt.cast(counts, "float64")
    n = counts.shape[0]
    return pt.dot(counts.reshape((n, -1)), Q.reshape((-1,)))


def trajectory_values(
    w, mdp, counts, *, cache: bool = True
) -> tuple[pt.TensorVariable, pt.TensorVariable]:
    """Symbolic trajectory values ``zeta[j]`` of the optimal action values of ``features @ w``.

    Parameters
    ----------
    w, mdp, cache
        The reward weights (shape ``(K,)``), the planner arrays (``pm.Data`` in model
        builders) and the cache switch, as in :func:`~pm_birl.ops.optimal_q_and_psi`.
    counts : TensorLike, shape (n, S, A)
        ``counts[j, s, a]``: visits of trajectory ``j`` to the pair ``(s, a)``.

    Returns
    -------
    zeta : TensorVariable, shape (n,)
        ``zeta[j] = sum_{s, a} counts[j, s, a] Q*(s, a)``.
    Q : TensorVariable, shape (S, A)
        The optimal action values (0 at unavailable pairs and terminal states), so that
        several count sets can share one planner call.

    Examples
    --------
    >>> import numpy as np, pytensor, pytensor.tensor as pt
    >>> from pm_birl import GridWorld
    >>> world = GridWorld(size=3, n_features=2, seed=0)
    >>> w, c = pt.vector("w"), pt.tensor3("c", dtype="float64")
    >>> zeta, _ = trajectory_values(w, world, c)
    >>> f = pytensor.function([w, c], zeta)
    >>> f(np.array([1.0, -1.0]), np.zeros((2, 9, 4))).tolist()
    [0.0, 0.0]
    """
    Q = optimal_q(w, mdp, cache=cache)
    return contract_counts(Q, counts), Q
