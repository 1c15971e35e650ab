"""How good is an estimated reward? Policy-level and weight-level comparisons with the truth.

Every function that needs a world accepts a world (anything with a ``.mdp`` attribute) or
a :class:`~pm_birl.mdp.CompiledMDP`, and linear reward weights of shape ``(K,)``
(``R[s, a] = features[s, a] @ w``). The policy-level metrics compare the *optimal policy*
of the estimated reward with that of the true reward, both scored under the *true*
reward, so they are unaffected by what the likelihood cannot identify (the scale of
``w``, and in some feature sets a constant shift). In :mod:`~pm_birl.metrics.reward`:

* :func:`expected_value_difference` (EVD) and :func:`normalized_evd`;
* :func:`policy_accuracy`, the fraction of states where the estimated policy acts optimally;
* :func:`centred_cosine` (:func:`cosine_similarity`), a weight-level comparison.

In :mod:`~pm_birl.metrics.posterior`:

* :func:`posterior_metrics`, all of them at the posterior mean of ``w``;
* :func:`posterior_evd`, the normalised EVD of the optimal policy of each posterior draw;
* :func:`policy_return_var`, the posterior mean and value-at-risk of a policy's return.

In :mod:`~pm_birl.metrics.compare`:

* :func:`compare` (also ``pm_birl.compare``), ``az.compare``'s table of several fits, of any
  likelihood, scored on one held-out Boltzmann predictive at a fixed ``beta``;
* :func:`held_out_log_likelihood` (a fit's DataTree of held-out log-likelihoods, dims
  ``chain, draw, held_out_obs``) and :func:`held_out_elpd` (its elpd, as ArviZ's
  :class:`HeldOutELPD`).
"""

from pm_birl.metrics.compare import (
    HeldOutELPD,
    compare,
    held_out_elpd,
    held_out_log_likelihood,
)
from pm_birl.metrics.posterior import (
    PolicyRisk,
    PosteriorEVD,
    policy_return_var,
    posterior_evd,
    posterior_metrics,
)
from pm_birl.metrics.reward import VALUE_RTOL as VALUE_RTOL
from pm_birl.metrics.reward import (
    centred_cosine,
    cosine_similarity,
    expected_value_difference,
    normalized_evd,
    policy_accuracy,
)

__all__ = [
    "expected_value_difference",
    "normalized_evd",
    "policy_accuracy",
    "centred_cosine",
    "cosine_similarity",
    "posterior_metrics",
    "PolicyRisk",
    "policy_return_var",
    "PosteriorEVD",
    "posterior_evd",
    "compare",
    "held_out_log_likelihood",
    "held_out_elpd",
    "HeldOutELPD",
]
