"""AVRIL: approximate variational reward imitation learning (Chan & van der Schaar, 2021).

A planner-free variational BIRL. A Gaussian variational posterior ``q(R)`` of the reward and
a tabular action-value function ``Q_theta[s, a]`` are fitted jointly by minimising the loss
of :mod:`~pm_birl.fitting.avril.loss` over the demonstrated pairs and the temporal-difference
terms of :mod:`~pm_birl.fitting.avril.terms`. The optimiser is Adam on PyTensor gradients of
the full-batch loss; no MDP is ever solved. See ``docs/fitting.md`` for the equations, the
reward forms and the choice of TD terms.
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np
import pytensor
import xarray as xr
from pymc.variational.updates import adam

from pm_birl._progress import progress_bar
from pm_birl._validation import check_int, check_positive, check_real, check_seed
from pm_birl.data.demonstrations import Demonstrations
from pm_birl.errors import DemonstrationError, ParameterError, WorldError
from pm_birl.fitting.avril.loss import avril_loss, loss_data
from pm_birl.fitting.avril.terms import TD_PAIRS, TDTerms, td_terms
from pm_birl.fitting.result import FitResult
from pm_birl.mdp import CompiledMDP
from pm_birl.planning import as_mdp

__all__ = ["REWARD_FORMS", "avril", "fit_model"]

logger = logging.getLogger(__name__)

#: Forms of the variational reward posterior.
REWARD_FORMS = ("linear", "tabular")


def _as_mdp(world) -> CompiledMDP:
    """:func:`pm_birl.planning.as_mdp`, raising :class:`WorldError` (AVRIL's contract)."""
    try:
        return as_mdp(world)
    except TypeError as exc:
        raise WorldError(str(exc)) from None


# --- input checks -----------------------------------------------------------------------
def _check_seed(random_seed) -> np.random.Generator:
    if isinstance(random_seed, np.random.Generator):
        return random_seed
    try:
        seed = check_seed("random_seed", random_seed)
    except ParameterError as exc:
        raise ParameterError(f"{exc} (or a numpy Generator)") from None
    return np.random.default_rng(seed)


# --- draws of w -------------------------------------------------------------------------
def _projection_pairs(mdp: CompiledMDP, terms: TDTerms) -> np.ndarray:
    """Flat pairs the tabular reward is projected over: those with a TD term, else all live."""
    if terms.n_terms > 0:
        return np.unique(terms.pair)
    live = (mdp.action_mask & ~mdp.terminal[:, None]).reshape(-1)
    return np.flatnonzero(live)


def _tabular_w_gaussian(
    mdp: CompiledMDP, mu_r: np.ndarray, sigma_r: np.ndarray, pairs: np.ndarray
) -> tuple[np.ndarray, np.ndarray, int]:
    """Mean and covariance of ``w = pinv(Phi_P) R_P`` for ``R_P ~ N(mu_P, diag sigma_P^2)``."""
    S, A = mdp.n_states, mdp.n_actions
    phi = mdp.features.reshape(S * A, -1)[pairs]
    pinv = np.linalg.pinv(phi)  # (K, P): least squares, minimum norm if rank deficient
    rank = int(np.linalg.matrix_rank(phi))
    mean = pinv @ mu_r.reshape(-1)[pairs]
    cov = (pinv * sigma_r.reshape(-1)[pairs] ** 2) @ pinv.T
    return mean, cov, rank


# --- whether the TD terms identify the reward ---------------------------------------------
def td_rank(mdp: CompiledMDP, terms: TDTerms) -> int:
    """Rank of the features of the pairs with a TD term, ``phi[pair]`` of shape ``(J, K)``.

    Only the TD terms tie the reward to the Q table that the behaviour-cloning term fits:
    the linear reward ``R = phi . w`` is informed by the data in exactly these ``rank``
    directions of ``w``; in the others ``q(w)`` stays the prior.

    Parameters
    ----------
    mdp : CompiledMDP
        The world, with ``features`` of shape ``(S, A, K)``.
    terms : TDTerms
        From :func:`~pm_birl.fitting.avril.terms.td_terms` on the same world.

    Returns
    -------
    int
        In ``[0, K]``; 0 without TD terms.
    """
    if not terms.n_terms:
        return 0
    S, A, K = mdp.n_states, mdp.n_actions, mdp.n_features
    return int(np.linalg.matrix_rank(mdp.features.reshape(S * A, K)[terms.pair]))


def _report_td_coverage(mdp: CompiledMDP, terms, reward: str, n_demos: int) -> None:
    """Say whether the reward can be trusted: a warning where the TD terms do not identify
    it (measured on the 8x8 task: normalised EVD 1.8 to 2.0, worse than acting at random),
    info where they do and some demonstrated pairs merely lack a TD term (normalised EVD
    0.001 to 0.02 at 60 to 90% state coverage)."""
    K = mdp.n_features
    without = terms.n_demo_without
    why = (
        "a successor state has no demonstrated action and the trajectory gives none; "
        "AVRIL needs demonstrated successors: full state coverage or whole trajectories"
    )
    if not terms.n_terms:
        logger.warning(
            "AVRIL: none of the %d demonstrated pairs and no other pair has a TD term (%s): "
            "the reward is not learned, q(w) is the prior. This result cannot be trusted; "
            "fit by NUTS instead.",
            n_demos,
            why,
        )
        return
    if reward == "linear":
        rank = td_rank(mdp, terms)
        if rank < K:
            logger.warning(
                "AVRIL: the %d TD terms' features span %d of the %d reward directions (%d of "
                "%d demonstrated pairs have no TD term: %s), so the data do not identify w in "
                "the other %d: there q(w) is the prior. This result cannot be trusted; fit by "
                "NUTS instead.",
                terms.n_terms,
                rank,
                K,
                without,
                n_demos,
                why,
                K - rank,
            )
            return
    if without:
        logger.info(
            "AVRIL: %d of %d demonstrated pairs have no TD term (%s); the other TD terms "
            "identify the reward%s, so the result stands, with less information than full "
            "coverage would give.",
            without,
            n_demos,
            why,
            f" (their features span all {K} directions)" if reward == "linear" else "",
        )


# --- the fit ----------------------------------------------------------------------------
def avril(
    world,
    demos: Demonstrations,
    *,
    reward: str = "linear",
    beta: float = 1.0,
    lam: float = 1.0,
    prior_scale: float = 1.0,
    td_pairs: str = "all",
    n_steps: int = 3000,
    learning_rate: float = 0.05,
    n_draws: int = 1000,
    random_seed: int | np.random.Generator | None = None,
    progressbar: bool = False,
    feature_coords: list | None = None,
) -> FitResult:
    """Fit AVRIL to demonstrations and return draws of ``w`` from the variational posterior.

    Parameters
    ----------
    world : world or CompiledMDP
        Its features, action mask, terminal states, discount and transitions (the latter
        only to build the expected TD terms; no MDP is solved).
    demos : Demonstrations
        Demonstrated pairs, validated against ``world``.
    reward : {"linear", "tabular"}, default "linear"
        ``"linear"``: ``R = phi(s, a) . w`` with ``q(w) = N(mu_w, diag sigma_w^2)``.
        ``"tabular"``: independent ``q(R[s, a]) = N(mu[s, a], sigma[s, a]^2)``; draws of
        ``w`` are its least-squares projection onto the features over the pairs that have
        a TD term (see ``docs/fitting.md``).
    beta : float, default 1.0
        Rationality of the Boltzmann policy of ``Q_theta``.
    lam : float, default 1.0
        Weight ``lambda >= 0`` of the TD term.
    prior_scale : float, default 1.0
        The prior is ``N(0, prior_scale^2)`` on each ``w[k]`` (linear) or each ``R[s, a]``
        (tabular).
    td_pairs : {"all", "demonstrated"}, default "all"
        Which pairs get a TD term (:func:`td_terms`). ``"demonstrated"`` is the paper's
        loss; with a table ``Q_theta`` it leaves the Q values of undemonstrated actions
        unconstrained, so the behaviour-cloning term carries no information about the
        reward (see ``docs/fitting.md``).
    n_steps : int, default 3000
        Adam steps on the full-batch loss.
    learning_rate : float, default 0.05
        Adam's step size.
    n_draws : int, default 1000
        Draws of ``w`` from ``q``.
    random_seed : int or Generator, optional
        Seeds the draws (the optimisation itself is deterministic).
    progressbar : bool, default False
        Show a progress bar over the optimisation steps.
    feature_coords : list, optional
        Coordinates of the ``feature`` dim; the world's feature names by default.

    Returns
    -------
    FitResult
        ``idata`` groups: ``posterior`` (``w``, dims ``(chain, draw, feature)``, one
        chain of ``n_draws`` independent draws), ``optimization`` (``loss``, dims
        ``step``; with ``reward="linear"`` also ``w``, dims ``(step, feature)``, the
        variational mean of ``w`` after each step) and ``variational`` (the fitted
        ``mu``, ``sigma`` and ``q_table``).
        ``diagnosis`` is None: the draws are independent, so MCMC diagnostics do not
        apply (check the loss trace instead). Whether the result can be trusted is
        logged before the fit: a warning that it cannot where no pair has a TD term or
        (linear reward) the TD terms' features span fewer than ``K`` directions
        (:func:`td_rank`; in the others ``q(w)`` is the prior), information where some
        demonstrated pairs lack a TD term but the rest identify the reward.

    Raises
    ------
    WorldError
        If ``world`` is not a world; with ``reward="linear"``, if a pair with a TD term has
        all-zero features (its reward would have zero variance).
    DemonstrationError
        If ``demos`` is not :class:`~pm_birl.Demonstrations` or does not fit ``world``.
    ParameterError
        For an unknown ``reward`` or ``td_pairs``, ``beta <= 0``, ``lam < 0``,
        ``prior_scale <= 0``, ``n_steps < 1``, ``learning_rate <= 0``, ``n_draws < 1`` or
        a bad ``random_seed``.
    """
    start = time.perf_counter()
    mdp = _as_mdp(world)
    if not isinstance(demos, Demonstrations):
        raise DemonstrationError(
            f"`demos` must be pm_birl.Demonstrations, got {type(demos).__name__}"
        )
    demos.check(mdp)
    if reward not in REWARD_FORMS:
        raise ParameterError(f"`reward` must be one of {REWARD_FORMS}, got {reward!r}")
    if td_pairs not in TD_PAIRS:
        raise ParameterError(f"`td_pairs` must be one of {TD_PAIRS}, got {td_pairs!r}")
    beta = check_positive("beta", beta)
    lam = check_real("lam", lam, lower=0.0)
    prior_scale = check_positive("prior_scale", prior_scale)
    n_steps = check_int("n_steps", n_steps, lower=1)
    learning_rate = check_positive("learning_rate", learning_rate)
    n_draws = check_int("n_draws", n_draws, lower=1)
    rng = _check_seed(random_seed)
    coords = list(mdp.feature_names) if feature_coords is None else list(feature_coords)
    if len(coords) != mdp.n_features:
        raise ParameterError(
            f"`feature_coords` must hold {mdp.n_features} entries, got {len(coords)}"
        )

    S, A, K = mdp.n_states, mdp.n_actions, mdp.n_features
    terms = td_terms(mdp, demos, pairs=td_pairs)
    counts = terms.counts()
    logger.info("AVRIL TD terms: %s", counts)
    if reward == "linear" and terms.n_terms:
        phi = mdp.features.reshape(S * A, K)[terms.pair]
        zero = ~np.any(phi != 0.0, axis=1)
        if zero.any():
            r = int(terms.pair[np.flatnonzero(zero)[0]])
            raise WorldError(
                f"features[s={r // A}, a={r % A}, :] are all 0, so the linear AVRIL reward "
                "R = phi . w has zero variance there and its TD density is undefined; "
                "use reward='tabular'"
            )
    _report_td_coverage(mdp, terms, reward, len(demos))

    shape = (K,) if reward == "linear" else (S, A)
    q_sh = pytensor.shared(np.zeros((S, A)), name="q_table")
    mu_sh = pytensor.shared(np.zeros(shape), name="mu")
    ls_sh = pytensor.shared(np.full(shape, math.log(prior_scale)), name="log_sigma")
    data = {k: pytensor.shared(v, name=k) for k, v in loss_data(mdp, demos, terms).items()}
    loss = avril_loss(
        q_sh,
        mu_sh,
        ls_sh,
        data,
        discount=mdp.discount,
        reward=reward,
        beta=beta,
        lam=lam,
        prior_scale=prior_scale,
    )
    updates = adam(loss, [q_sh, mu_sh, ls_sh], learning_rate=learning_rate)
    step = pytensor.function([], loss, updates=updates)

    trace = np.empty(n_steps)
    path = np.empty((n_steps, K)) if reward == "linear" else None
    with progress_bar("AVRIL", total=n_steps, progressbar=progressbar) as bar:
        for t in range(n_steps):
            trace[t] = step()
            if path is not None:
                path[t] = mu_sh.get_value(borrow=True)
            bar.advance()
    if not np.isfinite(trace[-1]):
        raise ParameterError(
            f"AVRIL's loss is {trace[-1]} after {n_steps} steps: lower `learning_rate` "
            f"(got {learning_rate})"
        )
    q_hat = q_sh.get_value()
    mu_hat = mu_sh.get_value()
    sigma_hat = np.exp(ls_sh.get_value())

    if reward == "linear":
        w_draws = mu_hat + sigma_hat * rng.standard_normal((n_draws, K))
        attrs_extra = {}
    else:
        pairs = _projection_pairs(mdp, terms)
        mean, cov, rank = _tabular_w_gaussian(mdp, mu_hat, sigma_hat, pairs)
        if rank < K:
            logger.warning(
                "AVRIL tabular projection: the features of the %d projected pairs have rank "
                "%d < K = %d; w is the minimum-norm least-squares solution",
                pairs.size,
                rank,
                K,
            )
        w_draws = rng.multivariate_normal(mean, cov, size=n_draws, method="eigh")
        attrs_extra = {"projection_pairs": int(pairs.size), "projection_rank": rank}

    seconds = time.perf_counter() - start
    attrs = {
        "method": "avril",
        "point_estimate": False,
        "reward_form": reward,
        "td_pairs": td_pairs,
        "beta": beta,
        "lam": lam,
        "prior_scale": prior_scale,
        "n_steps": n_steps,
        "learning_rate": learning_rate,
        "final_loss": float(trace[-1]),
        "fit_seconds": seconds,
        **counts,
        **attrs_extra,
    }
    posterior = xr.Dataset(
        {"w": (("chain", "draw", "feature"), w_draws[None])},
        coords={"chain": [0], "draw": np.arange(n_draws), "feature": coords},
        attrs=attrs,
    )
    state_c, action_c = np.arange(S), np.arange(A)
    if reward == "linear":
        var = {"mu": ("feature", mu_hat), "sigma": ("feature", sigma_hat)}
    else:
        var = {"mu": (("state", "action"), mu_hat), "sigma": (("state", "action"), sigma_hat)}
    variational = xr.Dataset(
        {**var, "q_table": (("state", "action"), q_hat)},
        coords={"feature": coords, "state": state_c, "action": action_c},
    )
    optimization = xr.Dataset({"loss": ("step", trace)}, coords={"step": np.arange(n_steps)})
    if path is not None:  # the variational mean of w after each step
        optimization["w"] = xr.DataArray(
            path, dims=("step", "feature"), coords={"feature": coords}
        )
    idata = xr.DataTree.from_dict(
        {"posterior": posterior, "optimization": optimization, "variational": variational}
    )
    idata.attrs.update({"method": "avril", "point_estimate": False})
    return FitResult(idata=idata, diagnosis=None, method="avril", seconds=seconds)


def fit_model(model, random_seed, progressbar: bool, kwargs: dict) -> xr.DataTree:
    """:func:`avril` on the world, demonstrations, ``beta`` and prior scale of a Boltzmann model.

    The body of ``pm_birl.fit(model, method="avril")``: ``kwargs`` (a private copy) go to
    :func:`avril`, except ``beta``, ``prior_scale`` and ``feature_coords``, which come from
    the model (its :class:`~pm_birl.likelihoods.spec.ModelSpec` and ``feature`` coords).

    Raises
    ------
    ParameterError
        If the model is not a Boltzmann model, has a prior on ``beta`` or a prior other than
        ``"normal"``, or ``kwargs`` names a setting that comes from the model.
    """
    from pm_birl.likelihoods.spec import model_spec

    spec = model_spec(model, likelihood="boltzmann")
    for name in ("beta", "prior_scale", "feature_coords"):
        if name in kwargs:
            raise ParameterError(
                f"`{name}` comes from the model with method='avril' (got {name}="
                f"{kwargs[name]!r}); build the model with the value you want"
            )
    if spec.beta is None:
        raise ParameterError(
            "method='avril' needs a fixed rationality: the model has a prior on `beta`; "
            "build it with boltzmann_model(..., beta=<number>)"
        )
    if spec.prior != "normal":
        raise ParameterError(
            f"method='avril' fits a Gaussian q(w) against a N(0, prior_scale^2) prior; the "
            f"model's prior is {spec.prior!r}, expected 'normal'"
        )
    demos = Demonstrations(
        spec.data["demo_state"], spec.data["demo_action"], spec.data["demo_trajectory"]
    )
    result = avril(
        spec.world,
        demos,
        beta=spec.beta,
        prior_scale=spec.prior_scale,
        random_seed=random_seed,
        progressbar=progressbar,
        feature_coords=list(model.coords["feature"]),
        **kwargs,
    )
    return result.idata
