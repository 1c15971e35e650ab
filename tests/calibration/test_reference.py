"""Reference agreement on tiny worlds where a plain PyMC model is exact.

* Discount 0: ``Q* = R = features @ w``, so the Boltzmann model is a plain
  ``pm.Categorical(logit_p = beta * features[s] @ w)`` over the available actions.
* The Bradley-Terry preference model is a plain ``pm.Bernoulli(logit_p = beta * (Phi_better
  - Phi_worse) @ w)``, observed 1.

Both pairs of models are fitted by NUTS on the same data; posterior means and standard
deviations must agree within Monte Carlo error (4 standard errors from the ESS).
"""

from __future__ import annotations

import numpy as np
import pymc as pm
import pytest

import pm_birl
from pm_birl.data import rank_by_return, rollouts
from pm_birl.likelihoods.preferences import preference_model
from pm_birl.mdp import CompiledMDP

W = np.array([1.0, -0.5, 0.3])


def action_world(discount: float) -> CompiledMDP:
    """A 3x3 grid's transitions with random features of each (state, action): a grid
    world's own features are one-hot cell types of the state, so at discount 0 every
    action of a state would have the same ``Q*`` and the likelihood would be flat."""
    grid = pm_birl.GridWorld(size=3, n_features=3, slip=0.1, discount=0.9, seed=3).mdp
    features = np.random.default_rng(7).normal(size=(grid.n_states, grid.n_actions, 3))
    return CompiledMDP(indptr=grid.indptr, indices=grid.indices, probs=grid.probs,
                       features=features, discount=discount, action_mask=grid.action_mask,
                       terminal=grid.terminal)  # fmt: skip


def _summary(idata):
    import arviz_stats as azs

    w = idata["posterior"]["w"]
    draws = w.values.reshape(-1, w.shape[-1])
    ess = np.asarray(azs.ess(idata["posterior"].to_dataset(), var_names=["w"])["w"].values)
    return draws.mean(axis=0), draws.std(axis=0), ess


def _agree(a, b):
    (m1, s1, e1), (m2, s2, e2) = _summary(a), _summary(b)
    se_mean = np.sqrt(s1**2 / e1 + s2**2 / e2)
    np.testing.assert_array_less(np.abs(m1 - m2), 4 * se_mean + 1e-3)
    # the sd of a sd estimate is about sd / sqrt(2 ess)
    se_sd = np.sqrt(s1**2 / (2 * e1) + s2**2 / (2 * e2))
    np.testing.assert_array_less(np.abs(s1 - s2), 4 * se_sd + 1e-3)


def _nuts(model, seed):
    return pm_birl.fit(model, method="nuts", draws=1000, tune=500, chains=2, cores=1,
                       random_seed=seed, log_likelihood=False).idata  # fmt: skip


def _plain_categorical(mdp, demos, beta):
    feats = mdp.features[demos.states]  # (N, A, K)
    mask = mdp.action_mask[demos.states]
    with pm.Model(coords={"feature": list(mdp.feature_names)}) as plain:
        w = pm.Normal("w", 0.0, 1.0, dims="feature")
        logits = pm.math.where(mask, beta * pm.math.dot(feats, w), -np.inf)
        pm.Categorical("a", logit_p=logits, observed=demos.actions)
    return plain


def test_discount_zero_boltzmann_is_a_plain_categorical():
    mdp = action_world(0.0)
    demos = pm_birl.demonstrate(mdp, W, coverage=1.0, beta=2.0, rng=4)
    ours = pm_birl.boltzmann_model(mdp, demos, beta=2.0)
    _agree(_nuts(ours, 1), _nuts(_plain_categorical(mdp, demos, 2.0), 2))


def test_the_discount_matters():
    """The check can fail: at discount 0.9 the Boltzmann posterior is not the plain one."""
    mdp = action_world(0.9)
    demos = pm_birl.demonstrate(mdp, W, coverage=1.0, beta=2.0, rng=4)
    ours = pm_birl.boltzmann_model(mdp, demos, beta=2.0)
    with pytest.raises(AssertionError):
        _agree(_nuts(ours, 1), _nuts(_plain_categorical(mdp, demos, 2.0), 2))


def test_preference_model_is_a_plain_bernoulli():
    world = pm_birl.GridWorld(size=3, n_features=3, slip=0.1, discount=0.9, seed=5)
    trajs = rollouts(world, W, n_trajectories=8, horizon=5, beta=[0.5, 2.0], rng=6)
    prefs = rank_by_return(trajs, W, world)
    beta = 0.7
    ours = preference_model(world, prefs, beta=beta)
    diff = prefs.phi_better - prefs.phi_worse
    with pm.Model(coords={"feature": list(world.mdp.feature_names)}) as plain:
        w = pm.Normal("w", 0.0, 1.0, dims="feature")
        pm.Bernoulli("y", logit_p=beta * pm.math.dot(diff, w), observed=np.ones(len(diff)))
    _agree(_nuts(ours, 1), _nuts(plain, 2))
