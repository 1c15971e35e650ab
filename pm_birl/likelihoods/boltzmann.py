"""The Boltzmann-action likelihood of original BIRL (Ramachandran & Amir, 2007).

.. math:: P(a \\mid s, w) = \\frac{\\exp(\\beta Q^*(s, a; w))}{\\sum_b \\exp(\\beta Q^*(s, b; w))}

over the available actions ``b`` of ``s``, with ``Q*`` the optimal action values of the
linear reward ``R = phi @ w`` (:class:`~pm_birl.ops.OptimalQ`).
"""

from __future__ import annotations

import numpy as np
import pymc as pm
import pytensor.tensor as pt

from pm_birl.demonstrations import Demonstrations
from pm_birl.errors import DemonstrationError
from pm_birl.ops.optimal_q import MDPTensors, optimal_q
from pm_birl.planning import as_mdp
from pm_birl.priors import rationality, weight_prior

__all__ = ["boltzmann_model", "world_data"]


def world_data(mdp) -> MDPTensors:
    """Register the planner arrays of ``mdp`` as ``pm.Data`` in the current model.

    Names: ``features`` (dims state, action, feature), ``transition_indptr``,
    ``transition_indices``, ``transition_probs``, ``action_mask`` (dims state, action)
    and ``terminal`` (dims state). Replace them with ``pm.set_data`` (or nutpie's
    ``with_data``) to reuse a compiled model on another world of the same shape.
    """
    return MDPTensors(
        features=pm.Data("features", mdp.features, dims=("state", "action", "feature")),
        indptr=pm.Data("transition_indptr", mdp.indptr),
        indices=pm.Data("transition_indices", mdp.indices),
        probs=pm.Data("transition_probs", mdp.probs),
        action_mask=pm.Data("action_mask", mdp.action_mask, dims=("state", "action")),
        terminal=pm.Data("terminal", mdp.terminal, dims="state"),
        discount=mdp.discount,
    )


def _action_coords(world, n_actions: int) -> list:
    names = getattr(world, "action_names", None) or getattr(world, "ACTIONS", None)
    if names is not None and len(names) == n_actions:
        return list(names)
    return list(range(n_actions))


def boltzmann_model(
    world,
    demos: Demonstrations,
    *,
    beta=5.0,
    prior="normal",
    prior_scale: float = 1.0,
    cache: bool = True,
) -> pm.Model:
    """BIRL with the Boltzmann-action likelihood, as a PyMC model.

    Parameters
    ----------
    world : world or CompiledMDP
        A :class:`~pm_birl.GridWorld`, :class:`~pm_birl.ControllerGraph` or the compiled arrays.
    demos : Demonstrations
        Demonstrated pairs; validated against ``world``.
    beta : float or distribution
        Rationality: a fixed number > 0, or an unnamed positive prior such as
        ``pm.Gamma.dist(alpha=2, beta=0.4)`` (registered as ``"beta"``). Only the product
        ``beta * w`` is identified by the likelihood; with a ``beta`` prior the weight
        prior fixes the scale.
    prior : {"normal", "laplace", "uniform"} or distribution
        Prior of ``w``: ``N(0, prior_scale)``, ``Laplace(0, prior_scale)`` or
        ``Uniform(-prior_scale, prior_scale)`` per feature, or an unnamed distribution of
        shape ``(K,)``.
    prior_scale : float
        Scale of a named prior.
    cache : bool
        Use the Op's per-thread policy cache.

    Returns
    -------
    pm.Model
        Free variable ``w`` (dims ``"feature"``), optionally ``beta``; observed
        ``actions`` (dims ``"demo"``), a ``pm.Categorical`` with ``logit_p = beta * Q*[s]``.
        Data: the world arrays (:func:`world_data`), ``demo_state`` and ``demo_action``.

    Examples
    --------
    >>> import pymc as pm, pm_birl
    >>> world = pm_birl.GridWorld(size=4, n_features=2, seed=0)
    >>> demos = pm_birl.demonstrate(world, [1.0, -1.0], rng=0)
    >>> model = pm_birl.boltzmann_model(world, demos, beta=5.0)
    >>> sorted(model.named_vars)[:3]
    ['action_mask', 'actions', 'demo_action']
    """
    mdp = as_mdp(world)
    if not isinstance(demos, Demonstrations):
        raise DemonstrationError(
            f"`demos` must be pm_birl.Demonstrations, got {type(demos).__name__}; "
            "build one with pm_birl.Demonstrations(states, actions) or pm_birl.demonstrate(...)"
        )
    demos.check(mdp)
    coords = {
        "feature": list(mdp.feature_names),
        "state": np.arange(mdp.n_states),
        "action": _action_coords(world, mdp.n_actions),
        "demo": np.arange(len(demos)),
    }
    with pm.Model(coords=coords) as model:
        tensors = world_data(mdp)
        demo_state = pm.Data("demo_state", demos.states, dims="demo")
        demo_action = pm.Data("demo_action", demos.actions, dims="demo")
        w = weight_prior("w", prior, scale=prior_scale, n_features=mdp.n_features)
        b = rationality(beta)
        Q = optimal_q(w, tensors, cache=cache)
        logits = pt.where(tensors.action_mask[demo_state], b * Q[demo_state], -np.inf)
        pm.Categorical("actions", logit_p=logits, observed=demo_action, dims="demo")
    return model
