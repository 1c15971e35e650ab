"""The Boltzmann-action likelihood of original BIRL (Ramachandran & Amir, 2007).

.. math:: P(a \\mid s, w) = \\frac{\\exp(\\beta Q^*(s, a; w))}{\\sum_b \\exp(\\beta Q^*(s, b; w))}

over the available actions ``b`` of ``s``, with ``Q*`` the optimal action values of the
linear reward ``R = phi @ w`` (:class:`~pm_birl.ops.OptimalQ`).
"""

from __future__ import annotations

import numpy as np
import pymc as pm
import pytensor.tensor as pt
from pytensor.raise_op import CheckAndRaise

from pm_birl.data.demonstrations import Demonstrations
from pm_birl.errors import DemonstrationError
from pm_birl.likelihoods.containers import PairData, WorldData, checked_data
from pm_birl.likelihoods.spec import record_spec
from pm_birl.ops.optimal_q import MDPTensors, optimal_q
from pm_birl.planning import as_mdp
from pm_birl.priors import rationality, weight_prior

__all__ = ["boltzmann_model", "world_data"]


def world_data(mdp) -> MDPTensors:
    """Register the planner arrays of ``mdp`` as ``pm.Data`` in the current model.

    Names: ``features`` (dims state, action, feature), ``transition_indptr``,
    ``transition_indices``, ``transition_probs``, ``action_mask`` (dims state, action)
    and ``terminal`` (dims state). Replace them with :func:`~pm_birl.swap_data` (which
    validates the new world) to reuse a compiled model on another world of the same shape.
    They are :class:`~pm_birl.likelihoods.containers.WorldData`: a raw ``pm.set_data`` of
    a NaN entry or of a wrong dtype raises :class:`~pm_birl.errors.WorldError`.
    """

    def data(name, value, dims=None):
        return checked_data(name, value, dims=dims, kind=WorldData)

    return MDPTensors(
        features=data("features", mdp.features, ("state", "action", "feature")),
        indptr=data("transition_indptr", mdp.indptr),
        indices=data("transition_indices", mdp.indices),
        probs=data("transition_probs", mdp.probs),
        action_mask=data("action_mask", mdp.action_mask, ("state", "action")),
        terminal=data("terminal", mdp.terminal, "state"),
        discount=mdp.discount,
    )


_STATE_CHECK = CheckAndRaise(
    DemonstrationError,
    "demo_state: every entry must be a state index in [0, S), S = features.shape[0] "
    "(pm_birl.swap_data validates new demonstrations and names the first bad pair)",
)
_ACTION_CHECK = CheckAndRaise(
    DemonstrationError,
    "demo_action: every entry must be an action in [0, A), A = features.shape[1], available "
    "(action_mask[demo_state, demo_action]) at a non-terminal demo_state "
    "(pm_birl.swap_data validates new demonstrations and names the first bad pair)",
)


def checked_states(demo_state, demo_action, tensors: MDPTensors):
    """``demo_state`` behind in-graph checks of the pairs, checks that travel with the data.

    Every use of the pairs in the likelihood goes through the returned states, so the
    checks run in every evaluation (Python and numba modes, nutpie) whatever put the data
    in (``pm.set_data``, ``with_data``): each state in ``[0, S)``, each action in
    ``[0, A)``, available at its state, the state not terminal. They cost ``O(D)`` per
    evaluation. A failed check raises :class:`~pm_birl.errors.DemonstrationError` instead
    of indexing out of bounds (a crash or a corrupted heap) or a silent ``-inf`` logp.
    """
    S, A = tensors.action_mask.shape
    state_ok = pt.all(pt.ge(demo_state, 0) & pt.lt(demo_state, S))
    states = _STATE_CHECK(demo_state, state_ok)
    in_range = pt.all(pt.ge(demo_action, 0) & pt.lt(demo_action, A))
    safe = pt.clip(demo_action, 0, A - 1)
    # one flat gather per pair (a two-vector index compiles to a slower generic gather)
    usable = pt.all(tensors.action_mask.ravel()[states * A + safe] & ~tensors.terminal[states])
    return _ACTION_CHECK(states, in_range, usable)


def action_log_probs(logits, action_mask):
    """``log P(a | s)`` of the Boltzmann policy, one log-softmax per state, shape ``(S, A)``.

    Unavailable actions get ``-inf``; a state without an available action (only a terminal
    state can be one, and no demonstration is in one) gets a row of 0 instead of NaN, so
    that the gradient stays finite. Normalising the ``S x A`` table once, then gathering
    the demonstrated pairs' entries (:func:`_pair_logp`), costs ``O(S A + D)`` per
    evaluation instead of a log-softmax per demonstrated pair, ``O(D A)``: one
    logp+gradient took 76 instead of 350 µs at 3340 pairs on an 8x8 grid (the survey
    study's 100% coverage), and 35 µs since the pairs are gathered one entry each.

    ``pm.Categorical(logit_p=...)`` takes the log of a softmax: once a demonstrated
    action's probability underflows to 0 (``beta * (max Q - Q[a]) > ~745``: a large
    ``beta``, or ``w`` far from the demonstrator's) its logp is ``-inf`` in Python mode
    and its gradient NaN in every mode. The log-softmax stays finite and exact.
    """
    live = pt.any(action_mask, axis=-1, keepdims=True)
    table = pt.where(action_mask, logits, -np.inf)
    return pt.where(live, pt.special.log_softmax(pt.where(live, table, 0.0), axis=-1), 0.0)


def _boltzmann_logp(value, logits):
    """``log P(a | s) = logits[a] - logsumexp(logits)``, by a log-softmax (finite and
    exact where a softmax's probability would underflow to 0, see
    :func:`action_log_probs`)."""
    return _normalised_logp(value, pt.special.log_softmax(logits, axis=-1))


def _normalised_logp(value, log_p):
    """``log P(a | s) = log_p[a]``, where ``log_p`` is already normalised
    (:func:`action_log_probs`); ``-inf`` for an action outside ``[0, A)``."""
    n = log_p.shape[-1]
    safe = pt.clip(value, 0, n - 1)
    logp = pt.take_along_axis(log_p, safe[..., None], axis=-1)[..., 0]
    return pt.switch(pt.lt(value, 0) | pt.ge(value, n), -np.inf, logp)


def _boltzmann_dist(logits, size):
    # logits or already normalised log-probabilities: their softmax is P(a | s) either way
    return pm.Categorical.dist(logit_p=logits, size=size)


def _pair_logp(value, log_p, states):
    """``log P(a_d | s_d) = log_p[s_d, a_d]`` of each pair, gathered from the flattened
    ``(S, A)`` table; ``-inf`` for an action outside ``[0, A)``.

    One scalar gather per pair, whose gradient is a scatter-add of ``D`` scalars into the
    ``S x A`` table: gathering the pairs' rows first (``log_p[states]``, ``D x A``) and
    then their entries made PyTensor's gradient scatter whole rows through a generic
    multi-index increment, which at the survey's 100% coverage (2440 pairs, 8x8 grid, 4
    features) cost more than the planner: one logp+gradient took 68 us that way and 35 us
    this way, and the survey's BIRL part (``benchmarks/bench_study.py``) 154 s instead of
    111 s. The gradient is the same to the bit (the same exact pair counts per cell); the
    summed logp may differ in its last bits (another order of rounding), so NUTS's draws
    for a seed are not those of before this change: the same posterior, but each chain's
    path parts from the old one after its first last-bit difference.
    """
    n = log_p.shape[-1]
    safe = pt.clip(value, 0, n - 1)
    logp = log_p.ravel()[states * n + safe]
    return pt.switch(pt.lt(value, 0) | pt.ge(value, n), -np.inf, logp)


def _pair_dist(log_p, states, size):
    return pm.Categorical.dist(logit_p=log_p[states], size=size)


def _action_coords(world, n_actions: int) -> list:
    names = getattr(world, "action_names", None) or getattr(world, "ACTIONS", None)
    if names is not None and len(names) == n_actions:
        return list(names)
    return list(range(n_actions))


def _world_coords(world, mdp) -> dict:
    """The ``feature``, ``state`` and ``action`` coords of a model built on ``world``."""
    return {
        "feature": list(mdp.feature_names),
        "state": np.arange(mdp.n_states),
        "action": _action_coords(world, mdp.n_actions),
    }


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
        ``actions`` (dims ``"demo"``), categorical with ``logit_p = beta * Q*[s]`` (a
        ``pm.CustomDist`` that draws from ``pm.Categorical`` and whose logp is the
        log-softmax, finite where a demonstrated action's probability underflows).
        Data: the world arrays (:func:`world_data`), ``demo_state``, ``demo_action`` and
        ``demo_trajectory``. :func:`~pm_birl.likelihoods.spec.model_spec` reads its
        :class:`~pm_birl.likelihoods.spec.ModelSpec` for PolicyWalk and AVRIL.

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
    coords = {**_world_coords(world, mdp), "demo": np.arange(len(demos))}
    with pm.Model(coords=coords) as model:
        tensors = world_data(mdp)
        demo_state = checked_data("demo_state", demos.states, dims="demo", kind=PairData)
        demo_action = checked_data("demo_action", demos.actions, dims="demo", kind=PairData)
        checked_data("demo_trajectory", demos.trajectory, dims="demo", kind=PairData)
        w = weight_prior("w", prior, scale=prior_scale, n_features=mdp.n_features)
        b = rationality(beta)
        Q = optimal_q(w, tensors, cache=cache)
        states = checked_states(demo_state, demo_action, tensors)
        pm.CustomDist(
            "actions",
            action_log_probs(b * Q, tensors.action_mask),
            states,
            dist=_pair_dist,
            logp=_pair_logp,
            signature="(s,a),()->()",
            observed=demo_action,
            dims="demo",
        )
    return record_spec(
        model, likelihood="boltzmann", world=mdp, prior=prior, prior_scale=prior_scale, beta=beta
    )
