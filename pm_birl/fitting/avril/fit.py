"""AVRIL: approximate variational reward imitation learning (Chan & van der Schaar, 2021).

A planner-free variational BIRL. A Gaussian variational posterior ``q(R)`` of the reward and
a tabular action-value function ``Q_theta[s, a]`` are fitted jointly by minimising

.. math::

    L(\\phi, \\theta) = - \\sum_{i} \\log \\operatorname{softmax}_{b \\in A(s_i)}
            \\left(\\beta Q_\\theta(s_i, b)\\right)[a_i]
        + \\mathrm{KL}\\left(q_\\phi(R) \\,\\|\\, p(R)\\right)
        - \\lambda \\sum_{j} \\log q_\\phi\\left(R(s_j, a_j) = Q_\\theta(s_j, a_j)
            - \\gamma\\, T_j(Q_\\theta)\\right)

over the demonstrated pairs ``i`` and the temporal-difference (TD) terms ``j`` built by
:func:`td_terms`, where ``T_j`` is the value of the successor of the pair (a demonstrated
successor ``Q(s', a')``, or its expectation under the world's transitions). The optimiser is
Adam on PyTensor gradients of the full-batch loss; no MDP is ever solved. See
``docs/fitting.md`` for the equations, the reward forms and the choice of TD terms.
"""

from __future__ import annotations

import logging
import math
import numbers
import time
from dataclasses import dataclass

import numpy as np
import pytensor
import pytensor.tensor as pt
import xarray as xr
from pymc.variational.updates import adam

from pm_birl._validation import check_int, check_positive
from pm_birl.data.demonstrations import Demonstrations
from pm_birl.errors import DemonstrationError, ParameterError, WorldError
from pm_birl.fitting.result import FitResult
from pm_birl.mdp import CompiledMDP
from pm_birl.planning import as_mdp

__all__ = ["REWARD_FORMS", "TD_PAIRS", "TDTerms", "avril", "avril_loss", "loss_data", "td_terms"]

logger = logging.getLogger(__name__)

#: Forms of the variational reward posterior.
REWARD_FORMS = ("linear", "tabular")
#: Which pairs get a TD term: the demonstrated ones only (the paper), or every available pair.
TD_PAIRS = ("all", "demonstrated")

_LOG_2PI = math.log(2.0 * math.pi)


# --- TD terms ---------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class TDTerms:
    """The TD terms of the AVRIL loss, as sparse linear maps of the flat Q table.

    Term ``j`` says ``R(s_j, a_j) ~ Q[pair[j]] - gamma * target_j`` with
    ``target_j = sum_m coef[m] * Q_flat[q_index[m]]`` over the entries ``m`` with
    ``term[m] == j`` (``Q_flat[s * A + a] = Q[s, a]``). A term with no entry has target 0
    (every successor is terminal).

    Attributes
    ----------
    pair : ndarray of int64, shape (J,)
        Flat index ``s * A + a`` of the pair whose reward term ``j`` informs.
    term, q_index : ndarray of int64, shape (M,)
        Term and flat Q index of each entry of the target map.
    coef : ndarray of float64, shape (M,)
        Weight of each entry: 1 for a demonstrated successor, ``P(s' | s, a) * pi_D(a' | s')``
        for an expected one (``pi_D`` the empirical demonstrated policy).
    sampled : ndarray of bool, shape (J,)
        True where the term uses the demonstrated successor ``(s', a')`` of its trajectory,
        False where it uses the expectation under the transition model.
    demonstrated : ndarray of bool, shape (J,)
        True where the term's pair is a demonstrated pair (False: a pair added by
        ``pairs="all"``).
    n_demo_without : int
        Demonstrated pairs that have no TD term (some non-terminal successor without a
        demonstrated action, and no demonstrated successor in the trajectory).
    n_other_without : int
        With ``pairs="all"``: available non-demonstrated pairs without a TD term, for the
        same reason.
    """

    pair: np.ndarray
    term: np.ndarray
    q_index: np.ndarray
    coef: np.ndarray
    sampled: np.ndarray
    demonstrated: np.ndarray
    n_demo_without: int
    n_other_without: int

    @property
    def n_terms(self) -> int:
        """Number of TD terms ``J``."""
        return int(self.pair.shape[0])

    def counts(self) -> dict[str, int]:
        """The number of terms of each kind and of pairs without one."""
        return {
            "td_sampled": int(self.sampled.sum()),
            "td_expected_demonstrated": int((~self.sampled & self.demonstrated).sum()),
            "td_expected_other": int((~self.demonstrated).sum()),
            "td_demo_pairs_without": int(self.n_demo_without),
            "td_other_pairs_without": int(self.n_other_without),
        }

    def target_matrix(self, n_q: int) -> np.ndarray:
        """The dense target map, shape ``(J, n_q)``: ``target = T @ Q_flat`` (for tests)."""
        T = np.zeros((self.n_terms, n_q))
        np.add.at(T, (self.term, self.q_index), self.coef)
        return T


def _as_mdp(world) -> CompiledMDP:
    """:func:`pm_birl.planning.as_mdp`, raising :class:`WorldError` (AVRIL's contract)."""
    try:
        return as_mdp(world)
    except TypeError as exc:
        raise WorldError(str(exc)) from None


def td_terms(mdp: CompiledMDP, demos: Demonstrations, *, pairs: str = "all") -> TDTerms:
    """Build the TD terms of the AVRIL loss from demonstrations and the transition model.

    * A demonstrated pair ``(s, a)`` followed in its trajectory by ``(s', a')`` (the next
      pair, in array order, with the same trajectory id) gets the term
      ``Q(s, a) - gamma Q(s', a')``. ``s'`` must be reachable: ``P(s' | s, a) > 0``.
    * A demonstrated pair without a demonstrated successor (the last pair of a trajectory;
      every pair of state-coverage demonstrations) gets
      ``Q(s, a) - gamma sum_{s'} P(s' | s, a) sum_{a'} pi_D(a' | s') Q(s', a')``, with
      ``pi_D(a' | s')`` the fraction of the demonstrated pairs in ``s'`` that take ``a'``
      and terminal ``s'`` contributing 0, **if** every non-terminal ``s'`` with
      ``P(s' | s, a) > 0`` has a demonstrated action. Otherwise the pair has no TD term
      (counted in ``n_demo_without``).
    * With ``pairs="all"``, every available pair of a non-terminal state that is not
      demonstrated gets the expected term on the same condition (else counted in
      ``n_other_without``).

    Parameters
    ----------
    mdp : CompiledMDP
    demos : Demonstrations
        Validated against ``mdp``.
    pairs : {"all", "demonstrated"}, default "all"

    Returns
    -------
    TDTerms

    Raises
    ------
    ParameterError
        For an unknown ``pairs``.
    DemonstrationError
        If a demonstrated successor ``s'`` cannot follow ``(s, a)`` (``P(s' | s, a) = 0``).
    """
    if pairs not in TD_PAIRS:
        raise ParameterError(f"`td_pairs` must be one of {TD_PAIRS}, got {pairs!r}")
    S, A = mdp.n_states, mdp.n_actions
    states, actions, traj = demos.states, demos.actions, demos.trajectory
    N = states.shape[0]
    # empirical demonstrated policy pi_D(a | s) and which states have one
    counts = np.zeros((S, A))
    np.add.at(counts, (states, actions), 1.0)
    n_s = counts.sum(axis=1)
    pi_d = np.divide(counts, n_s[:, None], out=np.zeros_like(counts), where=n_s[:, None] > 0)
    covered = (n_s > 0) | mdp.terminal

    # successor of each pair within its trajectory (next index with the same id)
    order = np.argsort(traj, kind="stable")
    nxt = np.full(N, -1, dtype=np.int64)
    same = traj[order[1:]] == traj[order[:-1]]
    nxt[order[:-1][same]] = order[1:][same]

    pair_l, term_l, q_l, coef_l, sampled_l, demo_l = [], [], [], [], [], []
    n_demo_without = 0

    def expected(s: int, a: int) -> tuple[np.ndarray, np.ndarray] | None:
        r = s * A + a
        lo, hi = mdp.indptr[r], mdp.indptr[r + 1]
        succ, p = mdp.indices[lo:hi], mdp.probs[lo:hi]
        live = (p > 0) & ~mdp.terminal[succ]
        if not covered[succ[live]].all():
            return None
        idx, cf = [], []
        for sp, pp in zip(succ[live], p[live], strict=True):
            acts = np.flatnonzero(pi_d[sp] > 0)
            idx.append(sp * A + acts)
            cf.append(pp * pi_d[sp, acts])
        if not idx:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        return np.concatenate(idx).astype(np.int64), np.concatenate(cf)

    def add(pair: int, q: np.ndarray, c: np.ndarray, *, sampled: bool, demo: bool) -> None:
        j = len(pair_l)
        pair_l.append(pair)
        term_l.append(np.full(q.shape[0], j, dtype=np.int64))
        q_l.append(q)
        coef_l.append(c)
        sampled_l.append(sampled)
        demo_l.append(demo)

    for i in range(N):
        s, a = int(states[i]), int(actions[i])
        k = int(nxt[i])
        if k >= 0:
            s2, a2 = int(states[k]), int(actions[k])
            r = s * A + a
            lo, hi = mdp.indptr[r], mdp.indptr[r + 1]
            if not np.any((mdp.indices[lo:hi] == s2) & (mdp.probs[lo:hi] > 0)):
                raise DemonstrationError(
                    f"pair {k} (state {s2}) follows pair {i} (state {s}, action {a}) in "
                    f"trajectory {int(traj[i])}, but P(s'={s2} | s={s}, a={a}) = 0 in this "
                    "world: consecutive pairs of a trajectory must be possible transitions"
                )
            add(s * A + a, np.array([s2 * A + a2]), np.ones(1), sampled=True, demo=True)
            continue
        e = expected(s, a)
        if e is None:
            n_demo_without += 1
            continue
        add(s * A + a, e[0], e[1], sampled=False, demo=True)

    n_other_without = 0
    if pairs == "all":
        demonstrated = counts > 0
        for s in range(S):
            if mdp.terminal[s]:
                continue
            for a in np.flatnonzero(mdp.action_mask[s] & ~demonstrated[s]):
                e = expected(s, int(a))
                if e is None:
                    n_other_without += 1
                    continue
                add(s * A + int(a), e[0], e[1], sampled=False, demo=False)

    def cat(parts, dtype):
        return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype=dtype)

    return TDTerms(
        pair=np.array(pair_l, dtype=np.int64),
        term=cat(term_l, np.int64),
        q_index=cat(q_l, np.int64),
        coef=cat(coef_l, np.float64),
        sampled=np.array(sampled_l, dtype=bool),
        demonstrated=np.array(demo_l, dtype=bool),
        n_demo_without=n_demo_without,
        n_other_without=n_other_without,
    )


# --- the loss ---------------------------------------------------------------------------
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


# --- input checks -----------------------------------------------------------------------
def _check_lam(value) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParameterError(f"`lam` must be a finite number >= 0, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v >= 0.0):
        raise ParameterError(f"`lam` must be a finite number >= 0, got {value!r}")
    return v


def _check_seed(random_seed):
    if random_seed is None or isinstance(random_seed, np.random.Generator):
        return np.random.default_rng(random_seed)
    if isinstance(random_seed, bool) or not isinstance(random_seed, numbers.Integral):
        raise ParameterError(
            f"`random_seed` must be None, an int >= 0 or a numpy Generator, got {random_seed!r}"
        )
    if random_seed < 0:
        raise ParameterError(f"`random_seed` must be an int >= 0, got {random_seed!r}")
    return np.random.default_rng(int(random_seed))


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


# --- the fit ----------------------------------------------------------------------------
def _progress(progressbar: bool):
    from rich.progress import Progress

    return Progress(disable=not progressbar)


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
        ``step``) and ``variational`` (the fitted ``mu``, ``sigma`` and ``q_table``).
        ``diagnosis`` is None: the draws are independent, so MCMC diagnostics do not
        apply (check the loss trace instead).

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
    lam = _check_lam(lam)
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
    if terms.n_demo_without:
        logger.warning(
            "AVRIL: %d of %d demonstrated pairs have no TD term (a successor state has no "
            "demonstrated action and the trajectory gives none)",
            terms.n_demo_without,
            len(demos),
        )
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
    with _progress(progressbar) as progress:
        task = progress.add_task("AVRIL", total=n_steps)
        for t in range(n_steps):
            trace[t] = step()
            progress.update(task, advance=1)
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
    idata = xr.DataTree.from_dict(
        {"posterior": posterior, "optimization": optimization, "variational": variational}
    )
    idata.attrs.update({"method": "avril", "point_estimate": False})
    return FitResult(idata=idata, diagnosis=None, method="avril", seconds=seconds)
