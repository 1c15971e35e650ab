"""PolicyWalk (Ramachandran & Amir, 2007) as a PyMC step method.

A Metropolis walk over the reward weights ``w`` on the lattice
``{idx * delta : idx integer, |idx[k] * delta| <= rmax}``. Each iteration proposes one of
the ``2K`` lattice neighbours uniformly (one coordinate ``+-delta``), finds ``Q*`` at the
proposal cheaply when the current optimal policy stays optimal there (with linear rewards
``Q^pi(w') = psi^pi @ w'``, so greediness is checked with the successor features and no
solve), re-solves by policy iteration warm-started from the current policy only when some
action beats ``pi(s)``, and accepts with probability ``min(1, exp(logpost' - logpost))``.

Two likelihoods of ``Q*`` are supported: the Boltzmann likelihood of
:func:`pm_birl.boltzmann_model` and the trajectory-sample likelihood of
:func:`pm_birl.likelihoods.trajectory.trajectory_model`.

The whole inner loop runs in compiled, ``nogil`` numba code
(:mod:`pm_birl.fitting.policy_walk.kernels`); each recorded draw is the state after
``n_steps`` iterations, so PyMC's per-draw overhead is paid once per ``n_steps``.
"""

from __future__ import annotations

import logging
from dataclasses import field

import numpy as np
import pymc as pm
from pymc.pytensorf import compile as pm_compile
from pymc.step_methods.compound import BlockedStep, Competence, StepMethodState
from pymc.step_methods.state import dataclass_state
from pymc.util import get_random_generator, get_value_vars_from_user_vars
from pymc.vartypes import continuous_types
from rich.progress import TextColumn
from rich.table import Column

from pm_birl._validation import check_int, check_positive
from pm_birl.errors import ParameterError
from pm_birl.fitting.policy_walk import kernels as pwk
from pm_birl.likelihoods.spec import model_spec
from pm_birl.ops.policy_cache import memo_slots
from pm_birl.planning import DENSE_MAX_STATES
from pm_birl.planning import kernels as planner

__all__ = ["RMAX_PRIOR_SCALES", "PolicyWalk", "PolicyWalkState"]

logger = logging.getLogger(__name__)

#: Largest allowed distance of a point's ``w / delta`` from an integer for it to count as
#: on the lattice (round-off of the interval transform); farther points are snapped.
_SNAP_ATOL = 1e-6

#: The lattice bound ``rmax`` when none is given, in prior scales: the uniform prior's own
#: box (the paper's setting); 5 standard deviations of a normal prior and 15 scales of a
#: Laplace prior, outside which each weight has prior mass 5.7e-7 and 3.1e-7. (At 4
#: standard deviations, 3 of 4 chains of the standard 8x8 task at 50% coverage touched the
#: box: the Boltzmann likelihood grows with the reward's scale and pushes the posterior
#: out along it.)
RMAX_PRIOR_SCALES = {"uniform": 1.0, "normal": 5.0, "laplace": 15.0}

#: The stats shown in the progress bar (as PyMC's samplers show theirs).
_PROGRESS_STATS = ("accept_rate", "n_resolves")


@dataclass_state
class PolicyWalkState(StepMethodState):
    """What :attr:`PolicyWalk.sampling_state` saves and restores.

    Besides the variable names and the generator (:class:`StepMethodState`): the lattice
    (``delta`` and ``nmax``, frozen: a state restores only into a step on the same lattice),
    the walk iterations per draw and whether the chain is tuning. The cached solution of the
    current point is not saved: it is solved again from the point at the next draw; nor is
    the walk's memo of evaluated policies, a cache that changes no result.
    """

    delta: float = field(metadata={"frozen": True})
    nmax: int = field(metadata={"frozen": True})
    n_steps: int
    tune: bool


class PolicyWalk(BlockedStep):
    """PolicyWalk: a Metropolis grid walk over ``w`` for the Boltzmann and trajectory models.

    Parameters
    ----------
    vars : list of one variable, optional
        The model's weight variable ``w`` (its random or value variable); by default ``w``.
        Anything else raises :class:`~pm_birl.errors.ParameterError`.
    delta : float, default 0.1
        Lattice step, ``0 < delta <= rmax``. Lattice quantisation biases quantiles by up
        to ``delta / 2``: choose ``delta`` small against the posterior's width. A walk's
        mixing time grows as ``1 / delta^2``: the default suits posterior standard
        deviations of 0.3 and more, as on the standard 8x8 task, where ``delta = 0.05``
        needs four times the iterations for the same R-hat (docs/policy_walk.md).
    rmax : float, optional
        Half-width of the box ``[-rmax, rmax]^K`` the lattice fills; the lattice is
        ``idx * delta`` with integer ``|idx[k]| <= floor(rmax / delta)``. By default it is
        derived from the prior (:data:`RMAX_PRIOR_SCALES`): the scale of a ``"uniform"``
        prior (the paper's setting), 5 scales of a ``"normal"`` prior and 15 of a
        ``"laplace"`` one (prior mass outside the box below ``1e-6`` per weight). The walk
        targets the posterior restricted to the box; :func:`pm_birl.fit` warns when more
        than 0.1% of the draws lie on the box's edge, and a larger ``rmax`` removes the
        truncation.
    n_steps : int
        Walk iterations per recorded draw (thinning inside the compiled loop); each
        recorded draw is the state after ``n_steps`` iterations. ``pm.sample(draws=D)``
        thus runs ``D * n_steps`` iterations per chain and returns every one of the ``D``
        states, repeated draws included.
    rng : RandomGenerator, optional
        Seed or ``numpy.random.Generator`` of the proposals and acceptances. ``pm.sample``
        replaces it per chain from its ``random_seed`` (as for every PyMC step), so seed
        ``pm.sample`` for reproducible chains.
    model : pm.Model, optional
        A model from :func:`pm_birl.boltzmann_model` or
        :func:`pm_birl.likelihoods.trajectory.trajectory_model` with a named prior
        (``"normal"``, ``"laplace"`` or ``"uniform"``); taken from the context by default.
        A trajectory model's generated set is read when the step is built: after
        :func:`~pm_birl.likelihoods.trajectory.set_generated`, build a new step.
    initial_point : dict, optional
        Point (of value variables) at which the log posterior is verified; the model's
        initial point by default.
    check_logp : bool
        Verify the compiled log posterior against ``model.compile_logp(jacobian=False)``
        at the initial point and a few lattice points before sampling (differences of log
        densities within ``1e-8 (1 + |difference|)``).
    tol, max_iter, max_policy_iter, dense_max_states
        Planner settings, as in :func:`pm_birl.planning.policy_iteration`.
    blocked : bool
        Ignored (``w`` is always moved as one block); accepted for PyMC's step protocol.

    Notes
    -----
    * **Target.** The lattice restriction of the posterior density of ``w`` (no Jacobian:
      the walk moves ``w`` itself, not its transformed value), conditional on ``beta``:
      the closed-form named prior plus the model's log-likelihood: Boltzmann,
      ``sum_n beta Q*(s_n, a_n) - logsumexp_b beta Q*(s_n, b)``, or trajectory-sample,
      ``sum_e beta zeta_e - logsumexp(beta [zeta_e, zeta_1, ..., zeta_G])`` with
      ``zeta_j = sum_{s,a} counts[j, s, a] Q*(s, a)``.
    * **Uniform prior.** Its support is taken as the *open* box ``(-scale, scale)^K``:
      lattice points on its boundary map to ``+-inf`` under PyMC's interval transform and
      are never proposed successfully (their log density is ``-inf``).
    * **Boundary.** A proposal off the lattice is rejected (the draw repeats), which
      keeps the proposal symmetric, so no Hastings correction is needed.
    * **Free beta.** With ``beta`` a free variable, PolicyWalk reads ``beta`` from the
      point at every draw and moves ``w`` only; ``pm.sample`` assigns another step
      (NUTS) to ``beta``.
    * **Initial point.** A ``w`` off the lattice (the model's initial point, an initval,
      a jittered start) is snapped to the nearest lattice point at the first draw;
      ``w`` outside ``[-rmax, rmax]^K`` raises a ``ParameterError``.
    * **Stats** (``idata.sample_stats``): ``accept`` (mean of ``min(1, exp(log ratio))``
      over the ``n_steps`` proposals), ``accept_rate`` (fraction accepted), ``accepted``
      (the draw differs from the previous one), ``policy_changed`` (its optimal policy
      differs from the previous draw's), ``n_resolves`` (planner re-solves) and ``logp``
      (log posterior of the draw, up to a constant), and ``tune`` (the draw is a tuning
      draw; PyMC uses it to split off the warm-up, and PolicyWalk itself does not tune).
      The progress bar shows ``accept_rate`` and ``n_resolves``.
    * **Transform.** ``w``'s transform is the model's own (``model.rvs_to_transforms``,
      the interval transform of a uniform prior): the walk maps the point's value to ``w``
      and back through it.

    Examples
    --------
    >>> import pymc as pm, pm_birl
    >>> from pm_birl.fitting.policy_walk import PolicyWalk
    >>> world = pm_birl.GridWorld(size=4, n_features=2, seed=0)
    >>> demos = pm_birl.demonstrate(world, [1.0, -1.0], rng=0)
    >>> model = pm_birl.boltzmann_model(world, demos, beta=1.0, prior="uniform")
    >>> with model:  # doctest: +SKIP
    ...     idata = pm.sample(500, tune=100, step=PolicyWalk(delta=0.05), random_seed=1)
    """

    name = "policy_walk"
    default_blocked = True
    stats_dtypes_shapes = {
        "accept": (np.float64, []),
        "accept_rate": (np.float64, []),
        "accepted": (bool, []),
        "policy_changed": (bool, []),
        "n_resolves": (np.int64, []),
        "logp": (np.float64, []),
        "tune": (bool, []),
    }
    _state_class = PolicyWalkState

    def __init__(
        self,
        vars=None,
        *,
        delta: float = 0.1,
        rmax: float | None = None,
        n_steps: int = 50,
        rng=None,
        model: pm.Model | None = None,
        initial_point: dict | None = None,
        check_logp: bool = True,
        tol: float = 1e-10,
        max_iter: int = 1_000_000,
        max_policy_iter: int = 10_000,
        dense_max_states: int = DENSE_MAX_STATES,
        blocked: bool = True,
    ) -> None:
        model = pm.modelcontext(model)
        spec = model_spec(model, likelihood=("boltzmann", "trajectory"))
        if spec.prior is None:
            raise ParameterError(
                "`model` has a custom prior on w; PolicyWalk supports the named priors "
                f"{tuple(pwk.PRIOR_CODES)} only (build the model with prior='uniform', ...)"
            )
        w_rv = model[spec.weights]
        w_value = model.rvs_to_values[w_rv]
        self.vars = [w_value] if vars is None else self._check_vars(vars, model, w_rv, w_value)
        self.blocked = True

        self.delta = check_positive("delta", delta)
        if rmax is None:
            rmax = RMAX_PRIOR_SCALES[spec.prior] * float(spec.prior_scale)
            logger.debug(
                "PolicyWalk: rmax = %g (%g scales of the %s prior)",
                rmax,
                RMAX_PRIOR_SCALES[spec.prior],
                spec.prior,
            )
        self.rmax = check_positive("rmax", rmax)
        if self.delta > self.rmax:
            raise ParameterError(
                f"`delta` must be <= `rmax` (= {self.rmax!r}) so the lattice has a "
                f"neighbour of 0, got delta={delta!r}"
            )
        self.n_steps = check_int("n_steps", n_steps, lower=1)
        self.nmax = int(np.floor(self.rmax / self.delta * (1.0 + 1e-12)))
        self.tune = True

        mdp = spec.world
        self._world = mdp.arrays
        self._settings = planner.SolverSettings(
            check_int("dense_max_states", dense_max_states, lower=0),
            check_positive("tol", tol),
            check_int("max_iter", max_iter, lower=1),
            check_int("max_policy_iter", max_policy_iter, lower=1),
        )
        self.n_states, self.n_features = mdp.n_states, mdp.n_features
        # the walk's memo of evaluated policies (pm_birl.planning.kernels.memo_evaluate):
        # dense worlds only, as the Op's policy cache; it holds results of self._world alone
        S, A, K = mdp.features.shape
        n_memo = memo_slots(S, A, K, self._settings.dense_max_states)
        self._memo = (np.zeros((n_memo, 2 + S)), np.zeros((n_memo, S, A, K)))
        self.prior = spec.prior
        self._prior = (pwk.PRIOR_CODES[spec.prior], float(spec.prior_scale))
        self._likelihood = self._likelihood_data(spec)

        self._value_name = w_value.name
        self._to_w, self._to_value = self._transform(model, w_rv, w_value)
        if spec.beta is None:
            beta_rv = model["beta"]
            [beta_expr] = model.replace_rvs_by_values([beta_rv])
            beta_value = model.rvs_to_values[beta_rv]
            self._beta_name = beta_value.name
            self._beta_fn = pm_compile([beta_value], beta_expr)
            self._beta_fixed = None
        else:
            self._beta_name = None
            self._beta_fn = None
            self._beta_fixed = float(spec.beta)

        self.rng = get_random_generator(rng)
        self._chain = None
        if initial_point is None:
            initial_point = model.initial_point()
        if check_logp:
            self._check_logp(model, initial_point)
        logger.debug(
            "PolicyWalk: %d features, lattice step %g, %d points per axis",
            self.n_features,
            self.delta,
            2 * self.nmax + 1,
        )

    # ------------------------------------------------------------------ set-up helpers
    @staticmethod
    def _check_vars(vars, model, w_rv, w_value):
        try:
            values = get_value_vars_from_user_vars(vars, model)
        except ValueError as exc:
            raise ParameterError(
                f"`vars` must be the model's weight variable [{w_rv.name}], got {vars!r}"
            ) from exc
        if len(values) != 1 or values[0] is not w_value:
            names = [v.name for v in values]
            raise ParameterError(
                f"`vars` must be the model's weight variable [{w_rv.name}] only "
                f"(PolicyWalk moves w; leave other variables to other steps), got {names}"
            )
        return [w_value]

    @staticmethod
    def _likelihood_data(spec):
        """``(code, lik_index, lik_value)`` of the model's likelihood of ``Q*``."""
        if spec.likelihood == "boltzmann":
            index, value = pwk.boltzmann_data(
                spec.data["demo_state"], spec.data["demo_action"], spec.world.n_actions
            )
            return pwk.LIKELIHOOD_CODES["boltzmann"], index, value
        if spec.likelihood == "trajectory":
            index, value = pwk.trajectory_data(
                spec.data["expert_counts"], spec.data["generated_counts"]
            )
            return pwk.LIKELIHOOD_CODES["trajectory"], index, value
        raise ParameterError(  # pragma: no cover - model_spec already restricts the kind
            f"PolicyWalk has no likelihood kernel for {spec.likelihood!r}"
        )

    @staticmethod
    def _transform(model, w_rv, w_value):
        """Compiled ``(value -> w, w -> value)`` of ``w``'s transform in the model, or Nones."""
        transform = model.rvs_to_transforms.get(w_rv)
        if transform is None:
            return None, None
        w = w_rv.type()
        inputs = w_rv.owner.inputs
        to_w = pm_compile([w_value], transform.backward(w_value, *inputs), trust_input=True)
        to_value = pm_compile([w], transform.forward(w, *inputs), trust_input=True)
        return to_w, to_value

    def _w_of_value(self, y: np.ndarray) -> np.ndarray:
        y = np.asarray(y, dtype=np.float64)
        return y if self._to_w is None else self._to_w(y)

    def _value_of_w(self, w: np.ndarray) -> np.ndarray:
        return w.copy() if self._to_value is None else self._to_value(w)

    def _beta(self, point) -> float:
        if self._beta_fn is None:
            return self._beta_fixed
        return float(self._beta_fn(point[self._beta_name]))

    def _snap(self, w: np.ndarray) -> np.ndarray:
        """Lattice index of ``w`` (shape ``(K,)``), snapping an off-lattice ``w``."""
        if w.shape != (self.n_features,) or not np.all(np.isfinite(w)):
            raise ParameterError(
                f"the point's `{self._value_name}` must be {self.n_features} finite "
                f"weights, got {w!r}"
            )
        x = w / self.delta
        idx = np.rint(x).astype(np.int64)
        if np.any(np.abs(idx) > self.nmax):
            raise ParameterError(
                f"the point's w = {w.tolist()} lies outside the lattice box "
                f"[-{self.rmax}, {self.rmax}]^{self.n_features}; raise `rmax` or start inside"
            )
        if np.max(np.abs(x - idx)) > _SNAP_ATOL:
            logger.debug("PolicyWalk: snapped w = %s to the lattice point %s", w, idx * self.delta)
        return idx

    def _target(self, beta) -> pwk.Target:
        return pwk.Target(float(beta), *self._prior, *self._likelihood)

    def _logpost(self, w, Q, beta) -> float:
        return pwk.log_posterior(self._world, self._target(beta), w, Q)

    def _solve(self, idx, pi0, beta):
        w = idx * self.delta
        pi, psi, Q, _ = planner.policy_iteration(self._world, w, pi0, self._settings)
        return pi, psi, Q, self._logpost(w, Q, beta)

    def _check_logp(self, model, point) -> None:
        point = {k: np.asarray(v) for k, v in point.items()}
        idx0 = self._snap(self._w_of_value(point[self._value_name]))
        K, n = self.n_features, self.nmax
        candidates = [idx0]
        for k in range(min(K, 3)):
            e = np.zeros(K, dtype=np.int64)
            e[k] = 1
            candidates.append(idx0 + e)
        for j in range(3):
            sign = np.where((np.arange(K) + j) % 2 == 0, 1, -1)
            candidates.append(sign * ((j + 1) * n // 4))
        beta = self._beta(point)
        pi = np.zeros(self.n_states, dtype=np.int64)
        ours, theirs, used = [], [], []
        logp_fn = model.compile_logp(jacobian=False)
        for idx in candidates:
            w = idx * self.delta
            if np.any(np.abs(idx) > n) or pwk.log_prior(w, *self._prior) == -np.inf:
                continue
            pi, _, _, lp = self._solve(idx, pi, beta)
            pt_ = dict(point)
            pt_[self._value_name] = self._value_of_w(w)
            ours.append(lp)
            theirs.append(float(logp_fn(pt_)))
            used.append(w)
        if not np.isfinite(ours[0]) or not np.isfinite(theirs[0]):
            raise ParameterError(
                f"the initial point w = {used[0].tolist()} has log posterior {ours[0]} "
                f"(model: {theirs[0]}); start inside the prior's support"
            )
        d_ours = np.asarray(ours) - ours[0]
        d_theirs = np.asarray(theirs) - theirs[0]
        bad = np.abs(d_ours - d_theirs) > 1e-8 * (1.0 + np.abs(d_theirs))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ParameterError(
                "PolicyWalk's compiled log posterior does not match model.compile_logp() at "
                f"w = {used[i].tolist()}: difference from the initial point {d_ours[i]!r} vs "
                f"{d_theirs[i]!r}. The model must be pm_birl.boltzmann_model or "
                "trajectory_model with a named prior and no extra terms (potentials, other "
                "observed variables), and a trajectory model's generated set must not have "
                "changed since the step was built"
            )

    # ------------------------------------------------------------------ PyMC protocol
    def setup_chain(self, rng, tune: int, draws: int) -> None:
        """Take this chain's ``rng``, start tuning if ``tune > 0``, forget the last chain."""
        super().setup_chain(rng, tune, draws)
        self.tune = tune > 0
        self._chain = None

    def step(self, point):
        """``n_steps`` walk iterations from ``point``; returns the new point and stats."""
        value = np.asarray(point[self._value_name])
        beta = self._beta(point)
        chain = self._chain
        if chain is not None and chain[4] == beta and np.array_equal(value, chain[6]):
            idx = chain[0]  # the point this step returned: its lattice index is known
        else:
            idx = self._snap(self._w_of_value(value))
        if chain is None or chain[4] != beta or not np.array_equal(chain[0], idx):
            pi0 = np.zeros(self.n_states, dtype=np.int64) if chain is None else chain[1]
            pi, psi, Q, lp = self._solve(idx, pi0, beta)
            if not np.isfinite(lp):
                raise ParameterError(
                    f"w = {(idx * self.delta).tolist()} has log posterior {lp}; start the "
                    "chain inside the prior's support"
                )
        else:
            _, pi, psi, Q, _, lp, _ = chain
        idx_start = idx
        idx = idx.copy()
        pi_start = pi
        n = self.n_steps
        moves = self.rng.integers(0, 2 * self.n_features, size=n, dtype=np.int64)
        log_u = np.log1p(-self.rng.random(n))
        pi, psi, Q, lp, n_acc, n_res, acc_sum = pwk.walk(
            self._world, self._settings, self._target(beta), idx, pi, psi, Q, lp,
            self.delta, self.nmax, moves, log_u, *self._memo,
        )  # fmt: skip
        new = dict(point)
        new[self._value_name] = self._value_of_w(idx * self.delta)
        # the value returned too: a next call from it skips the transform and the snap
        self._chain = (idx, pi, psi, Q, beta, lp, new[self._value_name])
        stats = {
            "accept": acc_sum / n,
            "accept_rate": n_acc / n,
            "accepted": bool(not np.array_equal(idx, idx_start)),
            "policy_changed": bool(pi is not pi_start and not np.array_equal(pi, pi_start)),
            "n_resolves": int(n_res),
            "logp": float(lp),
            "tune": bool(self.tune),
        }
        return new, [stats]

    @staticmethod
    def competence(var, has_grad):
        """Compatible with continuous vectors; never chosen automatically over NUTS."""
        if var.dtype in continuous_types and var.ndim == 1:
            return Competence.COMPATIBLE
        return Competence.INCOMPATIBLE

    @staticmethod
    def _progressbar_config(n_chains=1):
        """Progress-bar columns and their initial values: acceptance rate and re-solves."""
        columns = [
            TextColumn(
                "{task.fields[accept_rate]:0.2f}", table_column=Column("Accept Rate", ratio=1)
            ),
            TextColumn("{task.fields[n_resolves]}", table_column=Column("Re-solves", ratio=1)),
        ]
        stats = {"accept_rate": [0.0] * n_chains, "n_resolves": [0] * n_chains}
        return columns, stats

    @staticmethod
    def _make_progressbar_update_functions():
        def update_stats(step_stats):
            return {key: step_stats[key] for key in _PROGRESS_STATS}

        return (update_stats,)
