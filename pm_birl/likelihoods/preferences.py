"""The Bradley-Terry preference likelihood of B-REX (Brown et al., 2020).

.. math::

    P(\\tau_i \\prec \\tau_j \\mid w)
        = \\frac{\\exp(\\beta R(\\tau_j))}{\\exp(\\beta R(\\tau_i)) + \\exp(\\beta R(\\tau_j))}
        = \\sigma\\big(\\beta \\, (\\Phi_{\\tau_j} - \\Phi_{\\tau_i}) \\cdot w\\big),

with ``R(tau) = w . Phi_tau`` and ``Phi_tau`` the trajectory's feature counts
(:class:`~pm_birl.data.preferences.Preferences`). The likelihood is linear-logistic in ``w``:
no planner is solved to evaluate or fit it.
"""

from __future__ import annotations

import numpy as np
import pymc as pm
import pytensor.tensor as pt
from pytensor.raise_op import CheckAndRaise

from pm_birl.data.preferences import Preferences
from pm_birl.errors import DemonstrationError, ParameterError
from pm_birl.likelihoods.containers import PairData, checked_data
from pm_birl.likelihoods.spec import record_spec
from pm_birl.planning import as_mdp
from pm_birl.priors import rationality, weight_prior

__all__ = ["NORMALIZATIONS", "checked_difference", "preference_model"]

#: Gauges of ``w`` that :func:`preference_model` offers: ``None`` (``w`` free) or ``"unit"``.
NORMALIZATIONS = (None, "unit")

_COUNTS_CHECK = CheckAndRaise(
    DemonstrationError,
    "phi_worse, phi_better: every feature count must be finite, and so must "
    "phi_better - phi_worse (pm_birl.swap_data validates new preferences)",
)


def checked_difference(phi_worse, phi_better):
    """``phi_better - phi_worse`` behind an in-graph check that it is finite.

    A check that travels with the data, as the Boltzmann likelihood's
    (:func:`~pm_birl.likelihoods.boltzmann.checked_states`): whatever put the counts in
    (``pm.set_data``, nutpie's ``with_data``), a NaN or infinite count, or a difference
    that overflows, raises :class:`~pm_birl.errors.DemonstrationError` in every
    evaluation instead of a NaN logp. It costs ``O(P K)``, the order of the likelihood
    itself.
    """
    diff = phi_better - phi_worse
    return _COUNTS_CHECK(diff, pt.all(pt.isfinite(diff)))


def preference_model(
    world,
    preferences: Preferences,
    *,
    beta=1.0,
    prior="normal",
    prior_scale: float = 1.0,
    normalize: str | None = None,
) -> pm.Model:
    """B-REX: Bayesian reward inference from pairwise trajectory preferences, as a PyMC model.

    Parameters
    ----------
    world : world or CompiledMDP
        The world the preferences were built on (checked with :meth:`Preferences.check`);
        it gives the feature names. No planner runs.
    preferences : Preferences
        Pairs ``(i, j)``, "trajectory ``j`` is preferred to trajectory ``i``".
    beta : float or distribution
        Rationality of the labeller: a fixed number > 0, or an unnamed positive prior
        (registered as ``"beta"``). Only ``beta * w`` is identified.
    prior : {"normal", "laplace", "uniform"} or distribution
        Prior of ``w`` (of ``w_raw`` with ``normalize="unit"``), as in
        :func:`pm_birl.priors.weight_prior`.
    prior_scale : float
        Scale of a named prior.
    normalize : {None, "unit"}
        The gauge. ``None``: ``w`` is the free variable, its scale set by ``beta`` and the
        prior. ``"unit"``: the unit-norm gauge of B-REX, a free ``w_raw`` (dims
        ``"feature"``, prior ``prior``) and the deterministic ``w = w_raw / ||w_raw||_2``;
        see Notes.

    Returns
    -------
    pm.Model
        Coords ``feature`` (the world's feature names) and ``pair``. Data ``phi_worse`` and
        ``phi_better`` (dims ``pair, feature``: the feature counts of the less and the more
        preferred trajectory of each pair) and ``preferred`` (dims ``pair``, all ones).
        Free ``w`` (or ``w_raw``; dims ``feature``), optionally ``beta``; with
        ``normalize="unit"`` a deterministic ``w`` (dims ``feature``). Observed
        ``preferences`` (dims ``pair``):
        ``pm.Bernoulli(logit_p=beta * (phi_better - phi_worse) @ w)``, observed 1 ("the
        second trajectory won"). Its
        :class:`~pm_birl.likelihoods.spec.ModelSpec` has ``likelihood="preference"`` and
        ``data={"phi_worse", "phi_better"}``.

    Raises
    ------
    DemonstrationError
        If ``preferences`` is not a :class:`Preferences` or was built on another world.
    ParameterError
        For a bad ``beta``, ``prior``, ``prior_scale`` or ``normalize``.

    Notes
    -----
    **The gauge.** ``P(tau_i < tau_j)`` depends on ``beta * w`` only, so with ``beta``
    free the scale of ``w`` is fixed only by its prior. B-REX instead fixes
    ``||w|| = 1``. Here that is a reparameterisation: ``w_raw`` has the (proper) prior
    ``prior`` on ``R^K`` and the likelihood sees ``w_raw / ||w_raw||``. With the normal
    prior, ``w`` is then uniform on the unit sphere a priori; with the Laplace or uniform
    prior it is not uniform (the box puts more mass toward its corners). Consequences for
    NUTS:

    * the radius ``||w_raw||`` is not in the likelihood, so its posterior is its prior
      (``prior_scale`` times a chi distribution with ``K`` degrees of freedom for the
      normal prior) and it mixes as well as that prior does;
    * the gradient with respect to ``w_raw`` scales like ``1 / ||w_raw||``, and a
      posterior concentrated in direction becomes a cone in ``w_raw`` space, narrow near
      the origin: with a large ``beta`` and many pairs the sampler may need a higher
      ``target_accept`` (watch divergences). The prior keeps little mass near
      ``w_raw = 0`` for ``K >= 2``, where ``w`` is undefined;
    * report and compare ``w`` (the deterministic), never ``w_raw``.

    Because ``beta`` and ``||w||`` are confounded, a ``beta`` prior with
    ``normalize="unit"`` is identified (it is the only scale), whereas with
    ``normalize=None`` a free ``beta`` trades off against the prior scale of ``w``.

    Examples
    --------
    >>> import numpy as np, pm_birl
    >>> from pm_birl.data.preferences import rollouts, rank_by_return
    >>> from pm_birl.likelihoods.preferences import preference_model
    >>> world = pm_birl.GridWorld(size=4, n_features=2, seed=0)
    >>> w = np.array([1.0, -1.0])
    >>> trajs = rollouts(world, w, n_trajectories=6, horizon=8, beta=[None, 0.5], rng=0)
    >>> model = preference_model(world, rank_by_return(trajs, w, world))
    >>> model.named_vars["w"].ndim
    1
    """
    mdp = as_mdp(world)
    if not isinstance(preferences, Preferences):
        raise DemonstrationError(
            f"`preferences` must be pm_birl.Preferences, got {type(preferences).__name__}; "
            "build one with Preferences(world, trajectories, pairs) or rank_by_return(...)"
        )
    if not (normalize is None or (isinstance(normalize, str) and normalize in NORMALIZATIONS)):
        raise ParameterError(f"`normalize` must be one of {NORMALIZATIONS}, got {normalize!r}")
    preferences.check(mdp)
    phi_worse = preferences.phi_worse
    phi_better = preferences.phi_better
    coords = {"feature": list(mdp.feature_names), "pair": np.arange(preferences.n_pairs)}
    with pm.Model(coords=coords) as model:
        worse = checked_data("phi_worse", phi_worse, dims=("pair", "feature"), kind=PairData)
        better = checked_data("phi_better", phi_better, dims=("pair", "feature"), kind=PairData)
        preferred = checked_data(
            "preferred", np.ones(preferences.n_pairs, dtype=np.int64), dims="pair", kind=PairData
        )
        if normalize == "unit":
            w_raw = weight_prior("w_raw", prior, scale=prior_scale, n_features=mdp.n_features)
            w = pm.Deterministic("w", w_raw / pt.sqrt(pt.sum(w_raw**2)), dims="feature")
        else:
            w = weight_prior("w", prior, scale=prior_scale, n_features=mdp.n_features)
        b = rationality(beta)
        pm.Bernoulli(
            "preferences",
            logit_p=b * (checked_difference(worse, better) @ w),
            observed=preferred,
            dims="pair",
        )
    return record_spec(
        model,
        likelihood="preference",
        world=mdp,
        prior=prior,
        prior_scale=prior_scale,
        beta=beta,
        prior_on="w_raw" if normalize == "unit" else "w",
    )
