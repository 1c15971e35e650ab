"""The AVRIL loss: behaviour cloning, the KL of ``q`` to the prior and the TD density.

.. math::

    L(\\phi, \\theta) = - \\sum_{i} \\log \\operatorname{softmax}_{b \\in A(s_i)}
            \\left(\\beta Q_\\theta(s_i, b)\\right)[a_i]
        + \\mathrm{KL}\\left(q_\\phi(R) \\,\\|\\, p(R)\\right)
        - \\lambda \\sum_{j} \\log q_\\phi\\left(R(s_j, a_j) = Q_\\theta(s_j, a_j)
            - \\gamma\\, T_j(Q_\\theta)\\right)

over the demonstrated pairs ``i`` and the TD terms ``j`` of :mod:`~pm_birl.fitting.avril.terms`.
"""

from __future__ import annotations

import math

import numpy as np
import pytensor.tensor as pt

from pm_birl.data.demonstrations import Demonstrations
from pm_birl.fitting.avril.terms import TDTerms
from pm_birl.mdp import CompiledMDP

__all__ = ["avril_loss", "loss_data"]

_LOG_2PI = math.log(2.0 * math.pi)


def _kl_normal(mu, log_sigma, prior_scale: float):
    """``sum KL(N(mu, sigma^2) || N(0, prior_scale^2))`` elementwise, as a tensor."""
    p = np.float64(prior_scale)
    return pt.sum(np.log(p) - log_sigma + (pt.exp(2.0 * log_sigma) + mu**2) / (2.0 * p**2) - 0.5)


def loss_data(mdp: CompiledMDP, demos: Demonstrations, terms: TDTerms) -> dict[str, np.ndarray]:
    """The arrays the AVRIL loss reads, by name (the inputs of :func:`avril_loss`).

    Returns
    -------
    dict
        ``demo_state``, ``demo_action`` (shape ``(N,)``); ``demo_mask`` (shape ``(N, A)``,
        the action mask of each demonstrated state); ``td_pair`` (``(J,)``), ``td_term``,
        ``td_q_index``, ``td_coef`` (``(M,)``), see :class:`TDTerms`; ``td_features``
        (``(J, K)``, the features of each TD pair); ``live_pairs`` (flat indices of the
        available pairs of non-terminal states).
    """
    S, A, K = mdp.n_states, mdp.n_actions, mdp.n_features
    live = (mdp.action_mask & ~mdp.terminal[:, None]).reshape(-1)
    return {
        "demo_state": demos.states,
        "demo_action": demos.actions,
        "demo_mask": mdp.action_mask[demos.states],
        "td_pair": terms.pair,
        "td_term": terms.term,
        "td_q_index": terms.q_index,
        "td_coef": terms.coef,
        "td_features": mdp.features.reshape(S * A, K)[terms.pair],
        "live_pairs": np.flatnonzero(live).astype(np.int64),
    }


def avril_loss(
    q_table,
    mu,
    log_sigma,
    data: dict,
    *,
    reward: str = "linear",
    beta: float = 1.0,
    lam: float = 1.0,
    prior_scale: float = 1.0,
    discount: float,
):
    """The AVRIL loss as a PyTensor scalar of the variational and Q parameters.

    Parameters
    ----------
    q_table : TensorVariable, shape (S, A)
        ``Q_theta[s, a]``; entries of unavailable pairs and terminal states are never read.
    mu, log_sigma : TensorVariable
        Mean and log standard deviation of ``q(w)``, shape ``(K,)`` (``reward="linear"``),
        or of ``q(R[s, a])``, shape ``(S, A)`` (``reward="tabular"``).
    data : dict
        The arrays of :func:`loss_data`, as NumPy arrays or tensors (``avril`` passes shared
        variables, so that one compiled function serves every data set).
    reward : {"linear", "tabular"}
    beta, lam, prior_scale : float
        Rationality, weight of the TD term, scale of the ``N(0, prior_scale^2)`` prior.
    discount : float
        The world's ``gamma``.

    Returns
    -------
    TensorVariable
        Scalar ``L = -BC + KL - lam * TD`` (see the module docstring). KL is over ``w`` for
        the linear form, over every available pair of a non-terminal state for the tabular
        one.
    """
    d = {k: pt.as_tensor_variable(v) for k, v in data.items()}
    q_flat = q_table.reshape((-1,))
    logits = pt.where(d["demo_mask"], np.float64(beta) * q_table[d["demo_state"]], -np.inf)
    log_p = pt.special.log_softmax(logits, axis=-1)
    bc = pt.sum(pt.take_along_axis(log_p, d["demo_action"][:, None], axis=-1))

    if reward == "linear":
        kl = _kl_normal(mu, log_sigma, prior_scale)
        phi = d["td_features"]
        m = pt.dot(phi, mu)
        log_var = pt.log(pt.dot(phi**2, pt.exp(2.0 * log_sigma)))
    else:
        mu_flat, ls_flat = mu.reshape((-1,)), log_sigma.reshape((-1,))
        kl = _kl_normal(mu_flat[d["live_pairs"]], ls_flat[d["live_pairs"]], prior_scale)
        m = mu_flat[d["td_pair"]]
        log_var = 2.0 * ls_flat[d["td_pair"]]
    target = pt.zeros(d["td_pair"].shape, dtype="float64")
    target = pt.inc_subtensor(target[d["td_term"]], d["td_coef"] * q_flat[d["td_q_index"]])
    x = q_flat[d["td_pair"]] - np.float64(discount) * target
    log_q = -0.5 * (x - m) ** 2 * pt.exp(-log_var) - 0.5 * log_var - 0.5 * _LOG_2PI
    return -bc + kl - np.float64(lam) * pt.sum(log_q)
