"""A standard BIRL experiment on a grid world, described by one frozen configuration.

:class:`GridworldExperiment` holds every choice of the experiment: the world, the
demonstrations, the likelihood and model, the true reward, the fitting method and the
sampler. :func:`run_experiment` builds the world, draws the demonstrations (or ranked
preferences) from the true reward, fits the posterior -- NUTS, PolicyWalk, MAP, ADVI or
AVRIL through :func:`pm_birl.fit`, or the iterative trajectory-sample fit -- and returns
an :class:`ExperimentResult` with the DataTree, the convergence :class:`~pm_birl.Diagnosis`
(MCMC methods) and the recovery metrics of :func:`pm_birl.metrics.posterior_metrics`, so
that every method is scored the same way on the same world.

Randomness
----------
One seed, :attr:`GridworldExperiment.seed`, drives everything, and no global random state
is used: it lays out the cell types (``GridWorld(seed=seed)``), it is the ``random_seed``
of the fit, and ``numpy.random.SeedSequence(seed).spawn(2)`` gives the two
independent streams of the random true weights (``w_true = None``) and of the
demonstrations (or rollouts and pair sampling). Giving ``w_true`` explicitly therefore
leaves the demonstrated states unchanged.
"""

from __future__ import annotations

import logging
import numbers
import time
from typing import Any, ClassVar

import numpy as np
from pydantic import model_validator

from pm_birl._validation import MAX_MAGNITUDE
from pm_birl.data import demonstrate, rank_by_return, rollouts
from pm_birl.diagnostics import diagnose
from pm_birl.errors import ParameterError
from pm_birl.experiments.results import ExperimentResult
from pm_birl.experiments.schema import (
    UNIT,
    CardKey,
    Config,
    FitOptions,
    choice,
    finite_numbers,
    integer,
    number,
    optional,
    same_names,
)
from pm_birl.fitting.fit import METHODS, fit
from pm_birl.fitting.trajectory import fit_trajectory_birl
from pm_birl.likelihoods import boltzmann_model
from pm_birl.likelihoods.preferences import preference_model
from pm_birl.metrics import posterior_metrics
from pm_birl.priors import PRIORS
from pm_birl.worlds import GridWorld
from pm_birl.worlds.grid import check_grid_memory

__all__ = [
    "NUTS_SAMPLERS",
    "LIKELIHOODS",
    "METHODS",
    "GridworldExperiment",
    "ExperimentResult",
    "run_experiment",
    "CARD_TABLES",
]

logger = logging.getLogger(__name__)

#: Values of ``nuts_sampler`` that :func:`pymc.sample` accepts (None: PyMC's default,
#: nutpie). ``"numpyro"`` and ``"blackjax"`` need JAX and the sampler installed.
NUTS_SAMPLERS = ("nutpie", "pymc", "numpyro", "blackjax")

#: nutpie's mass-matrix adaptations (``adaptation=``). The default of an experiment is
#: ``"low_rank"`` with nutpie: with one-hot features that sum to 1 a constant added to every
#: weight changes no policy, so along ``sum(w)`` the posterior is the prior while the
#: contrasts are tight, the weights are strongly correlated, and a diagonal mass matrix
#: mixes slowly along that ridge (R-hat up to 1.03 at 100% coverage); the low-rank
#: adaptation learns the correlation.
MASS_MATRICES = ("diag", "low_rank", "draw_diag", "flow")

#: The likelihoods an experiment can fit: the Boltzmann-action likelihood of original BIRL
#: (:func:`pm_birl.boltzmann_model`), the Bradley--Terry preference likelihood of B-REX
#: (:func:`pm_birl.preference_model`, from ranked rollouts) and the trajectory-sample
#: likelihood (:func:`pm_birl.fit_trajectory_birl`).
LIKELIHOODS = ("boltzmann", "preference", "trajectory")

#: Methods that run on a likelihood (``fit_trajectory_birl`` fits each iteration by
#: ``"map"``, ``"nuts"``, ``"advi"`` or ``"policy_walk"``).
_METHODS_OF = {
    "boltzmann": METHODS,
    "preference": ("nuts", "map", "advi"),
    "trajectory": ("map", "nuts", "advi", "policy_walk"),
}
#: The method used when ``method`` is None.
_DEFAULT_METHOD = {"boltzmann": "nuts", "preference": "nuts", "trajectory": "map"}
#: The mix of rollout rationalities ranked for the preference likelihood by default.
ROLLOUT_BETAS = (0.2, 1.0, 5.0, 50.0)


# --- field types ------------------------------------------------------------------------
_COUNT = integer(1)
#: A positive scale (beta, prior_scale) within the cap that keeps beta * Q* finite.
_SCALE = number(f"a finite number > 0 and <= {MAX_MAGNITUDE:g}", gt=0.0, le=MAX_MAGNITUDE)

#: Card tables and keys -> the fields they set (see :mod:`pm_birl.experiments.cards`);
#: ``world.seed`` and ``sampler.random_seed`` both set ``seed``.
CARD_TABLES: dict[str, dict[str, CardKey]] = {
    "world": {"kind": ("gridworld",)}
    | same_names("size", "n_features", "slip", "discount", "seed"),
    "demonstrations": same_names(
        "coverage", "n_trajectories", "horizon", "expert_beta", "rollout_betas", "n_pairs"
    ),
    "model": same_names("likelihood", "beta", "prior", "prior_scale", "normalize"),
    "fit": same_names("method", "iterations") | {"options": "fit_options"},
    "truth": {"weights": "w_true"},
    "sampler": same_names("draws", "tune", "chains", "cores", "nuts_sampler", "mass_matrix")
    | {"random_seed": "seed"},
    "output": {"png": None},
}
#: Keywords of the fit that the experiment passes itself (not allowed in ``fit_options``).
_SET_BY_THE_EXPERIMENT = (
    "random_seed", "progressbar", "method", "iterations", "beta", "prior", "prior_scale",
    "normalize",
)  # fmt: skip
#: Settings that a written card leaves out at their defaults (they belong to one
#: likelihood or method).
_QUIET = ("method", "fit_options", "rollout_betas", "n_pairs", "normalize", "iterations")


# --- the experiment ---------------------------------------------------------------------
class GridworldExperiment(Config):
    """Every setting of a BIRL experiment on a :class:`~pm_birl.GridWorld`.

    The defaults are the standard experiment of ``models/gridworld-boltzmann.toml`` (and of
    ``pm-birl demo``): an 8x8 grid with 4 cell types and 10% slip, an optimal expert
    demonstrating one action in half of the states, the Boltzmann likelihood with
    ``beta = 5`` and a ``N(0, 1)`` weight prior, sampled with 4 chains of 1000 tuning
    steps and 1000 draws.

    Parameters
    ----------
    size : int, default 8
        Side of the grid (>= 2).
    n_features : int, default 4
        Number of cell types, i.e. of reward weights (>= 1).
    slip : float, default 0.1
        Probability in ``[0, 1)`` that a move slips into another direction.
    discount : float, default 0.95
        Discount factor in ``[0, 1)``.
    coverage : float or None, default 0.5
        State-coverage design: fraction in ``(0, 1]`` of the states that carry one
        demonstrated action. Must be None with ``n_trajectories``.
    n_trajectories : int, optional
        Trajectory design: number of rollouts of the expert (requires ``horizon`` and
        ``coverage=None``).
    horizon : int, optional
        Steps per rollout; only with ``n_trajectories``.
    expert_beta : float, optional
        Rationality of a Boltzmann expert; None (default) for the optimal expert.
    beta : float, default 5.0
        Rationality assumed by the model's likelihood.
    prior : {"normal", "laplace", "uniform"}, default "normal"
        Prior of the weights (:func:`pm_birl.boltzmann_model`).
    prior_scale : float, default 1.0
        Scale of the prior.
    w_true : sequence of float, optional
        True reward weights, one per feature (stored as a tuple); None (default) draws
        them from ``N(0, 1)`` with a stream derived from ``seed``.
    draws, tune, chains : int, default 1000, 1000, 4
        Posterior draws and tuning steps per chain, and number of chains.
    cores : int, optional
        Chains run in parallel; None for PyMC's default.
    nuts_sampler : str, optional
        One of :data:`NUTS_SAMPLERS`; None for PyMC's default (nutpie).
    mass_matrix : str, optional
        nutpie's mass-matrix adaptation, one of :data:`MASS_MATRICES`; None for
        ``"low_rank"`` with nutpie (see :data:`MASS_MATRICES` for why) and the sampler's
        own adaptation otherwise. Only nutpie takes an explicit value.
    seed : int, default 0
        The one seed of the experiment (see the module notes).
    likelihood : {"boltzmann", "preference", "trajectory"}, default "boltzmann"
        What is fitted (:data:`LIKELIHOODS`). ``"preference"`` (B-REX) rolls out
        ``n_trajectories`` trajectories of ``horizon`` steps from Boltzmann actors of the
        rationalities ``rollout_betas`` (:func:`pm_birl.rollouts`), ranks them by true
        return (:func:`pm_birl.rank_by_return`, ``n_pairs`` of them) and fits
        :func:`pm_birl.preference_model`. ``"trajectory"`` fits the expert's
        ``n_trajectories`` rollouts with :func:`pm_birl.fit_trajectory_birl` over
        ``iterations`` rounds. Both need the trajectory design (``coverage=None``).
    method : str, optional
        How to fit (:func:`pm_birl.fit`): ``"nuts"``, ``"policy_walk"``, ``"map"``,
        ``"advi"`` or ``"avril"``; None for ``"nuts"`` (``"map"`` with the trajectory
        likelihood, where it is the method of each iteration). ``"policy_walk"`` and
        ``"avril"`` need the Boltzmann likelihood (``"policy_walk"`` also runs the
        iterations of the trajectory likelihood).
    fit_options : mapping of str to number, str or bool, default {}
        Keywords of the method (``delta``, ``rmax``, ``n_steps`` for PolicyWalk; ``n_steps``,
        ``learning_rate``, ``lam``, ... for AVRIL; ``n`` for ADVI); stored as sorted pairs.
        The method checks them and names a bad one.
    rollout_betas : sequence of float, default (0.2, 1.0, 5.0, 50.0)
        Rationalities of the rollouts ranked for ``"preference"`` (trajectory ``i`` uses
        ``rollout_betas[i % len]``): a mix of qualities, from nearly random to nearly
        optimal.
    n_pairs : int, optional
        Preferences kept (a random sample of the ordered pairs); None for all of them.
    normalize : {None, "unit"}, optional
        The gauge of :func:`pm_birl.preference_model`.
    iterations : int, default 10
        Rounds of :func:`pm_birl.fit_trajectory_birl`.

    Raises
    ------
    ParameterError
        On construction, for any value of the wrong type or out of its range (booleans
        are not numbers here, and numbers must be finite), ``coverage`` together with
        ``n_trajectories``, ``n_trajectories`` without ``horizon`` (or the reverse),
        and ``w_true`` of a length other than ``n_features``.

    Examples
    --------
    >>> exp = GridworldExperiment(size=4, n_features=2, draws=200, tune=200, chains=2)
    >>> exp.coverage, exp.beta, exp.w_true
    (0.5, 5.0, None)
    """

    size: integer(2) = 8
    n_features: _COUNT = 4
    slip: UNIT = 0.1
    discount: UNIT = 0.95
    coverage: optional(
        number("a number in (0, 1]", gt=0.0, le=1.0), "the trajectory design, with n_trajectories"
    ) = 0.5
    n_trajectories: optional(_COUNT, "the state-coverage design") = None
    horizon: optional(_COUNT, "the state-coverage design") = None
    expert_beta: optional(_SCALE, "the optimal expert") = None
    beta: _SCALE = 5.0
    prior: choice(tuple(PRIORS)) = "normal"
    prior_scale: _SCALE = 1.0
    w_true: optional(
        finite_numbers("a non-empty 1-D sequence of finite numbers, one per feature"),
        "drawn from N(0, 1) with the seed",
    ) = None
    draws: _COUNT = 1000
    tune: integer(0) = 1000
    chains: _COUNT = 4
    cores: optional(_COUNT, "PyMC's default") = None
    nuts_sampler: optional(choice(NUTS_SAMPLERS), "PyMC's default") = None
    mass_matrix: optional(
        choice(MASS_MATRICES, f"one of {list(MASS_MATRICES)} (nutpie only)"),
        "low_rank with nutpie",
    ) = None
    seed: integer(0) = 0
    likelihood: choice(LIKELIHOODS) = "boltzmann"
    method: optional(choice(METHODS), "the likelihood's default") = None
    fit_options: FitOptions = ()
    rollout_betas: finite_numbers("a non-empty 1-D sequence of finite numbers > 0", gt=0.0) = (
        ROLLOUT_BETAS
    )
    n_pairs: optional(_COUNT, "every strictly ordered pair") = None
    normalize: optional(choice(("unit",)), "no gauge") = None
    iterations: _COUNT = 10

    card_tables: ClassVar[dict[str, dict[str, CardKey]]] = CARD_TABLES
    card_required: ClassVar[tuple[tuple[str, str], ...]] = (
        ("world", "kind"),
        ("model", "likelihood"),
    )

    @model_validator(mode="after")
    def _consistent(self) -> GridworldExperiment:
        """Checks between fields (raise ParameterError, never a pydantic error)."""
        check_grid_memory(self.size, self.n_features)  # so a card of size 1e9 never loads
        if self.mass_matrix is not None and self.nuts_sampler not in (None, "nutpie"):
            raise ParameterError(
                f"`mass_matrix` = {self.mass_matrix!r} is a nutpie setting, but `nuts_sampler` "
                f"= {self.nuts_sampler!r}; leave mass_matrix unset for that sampler"
            )

        if self.n_trajectories is not None:
            if self.horizon is None:
                raise ParameterError(
                    f"`n_trajectories` = {self.n_trajectories} needs `horizon` (steps per "
                    "rollout), an int >= 1"
                )
            if self.coverage is not None:
                raise ParameterError(
                    f"`coverage` = {self.coverage!r} and `n_trajectories` = "
                    f"{self.n_trajectories} are two different designs: give either coverage, or "
                    "n_trajectories and horizon (with coverage=None)"
                )
        else:
            if self.horizon is not None:
                raise ParameterError(
                    f"`horizon` = {self.horizon} applies to trajectories only: give "
                    "`n_trajectories` too, or leave horizon=None"
                )
            if self.coverage is None:
                raise ParameterError(
                    "`coverage` = None needs the trajectory design: give `n_trajectories` "
                    "and `horizon`, or a coverage in (0, 1]"
                )
        if self.likelihood != "boltzmann" and self.n_trajectories is None:
            raise ParameterError(
                f"`likelihood` = {self.likelihood!r} learns from whole trajectories: give "
                "`n_trajectories` and `horizon` with `coverage` = None, not the state-coverage "
                f"design (`coverage` = {self.coverage!r})"
            )
        allowed = _METHODS_OF[self.likelihood]
        if self.method is not None and self.method not in allowed:
            raise ParameterError(
                f"`method` = {self.method!r} does not fit the {self.likelihood!r} likelihood: "
                f"expected one of {list(allowed)}"
            )
        if self.normalize is not None and self.likelihood != "preference":
            raise ParameterError(
                f"`normalize` = {self.normalize!r} is the gauge of the preference likelihood; "
                f"leave it None with `likelihood` = {self.likelihood!r}"
            )
        taken = sorted(set(dict(self.fit_options)) & set(_SET_BY_THE_EXPERIMENT))
        if taken:
            raise ParameterError(
                f"`fit_options` = {dict(self.fit_options)!r} names {taken}, which the experiment "
                f"sets itself: expected none of {list(_SET_BY_THE_EXPERIMENT)}"
            )
        if self.w_true is not None and len(self.w_true) != self.n_features:
            raise ParameterError(
                f"`w_true` must hold one weight per feature (n_features = {self.n_features}), "
                f"got {len(self.w_true)} weights {list(self.w_true)}"
            )
        return self

    @property
    def fit_method(self) -> str:
        """The method that runs: ``method``, or the likelihood's default."""
        return self.method or _DEFAULT_METHOD[self.likelihood]

    @property
    def sample_kwargs(self) -> dict:
        """Sampler-specific keyword arguments of :func:`pymc.sample` (nutpie's adaptation)."""
        if self.nuts_sampler not in (None, "nutpie"):
            return {}
        return {"nuts": {"adaptation": self.mass_matrix or "low_rank"}}

    @property
    def fit_kwargs(self) -> dict[str, Any]:
        """Keywords of :func:`pm_birl.fit` for :attr:`fit_method`: the sampler settings of
        the MCMC methods, then :attr:`fit_options`."""
        method = self.fit_method
        out: dict[str, Any] = {}
        if method in ("nuts", "policy_walk"):
            out.update(draws=self.draws, tune=self.tune, chains=self.chains)
            if self.cores is not None:
                out["cores"] = self.cores
        if method == "nuts":
            out["compute_convergence_checks"] = False
            if self.nuts_sampler is not None:
                out["nuts_sampler"] = self.nuts_sampler
            out.update(self.sample_kwargs)
        out.update(dict(self.fit_options))
        return out

    def to_dict(self) -> dict[str, Any]:
        """The settings as a JSON-ready dict (tuples as lists, ``fit_options`` as a dict)."""
        out = self.settings()
        for key in ("w_true", "rollout_betas"):
            if out[key] is not None:
                out[key] = list(out[key])
        out["fit_options"] = dict(self.fit_options)
        return out

    @classmethod
    def _card_settings(cls, kwargs: dict[str, Any], tables) -> dict[str, Any]:
        """A card with ``n_trajectories`` has the trajectory design (coverage None)."""
        demos = tables.get("demonstrations", {})
        if "n_trajectories" in demos and "coverage" not in demos:
            kwargs["coverage"] = None
        return kwargs

    def to_tables(self) -> dict[str, dict[str, Any]]:
        """The card tables (:meth:`Config.to_tables`), without the settings of another
        likelihood or method that are at their defaults."""
        tables = super().to_tables()
        defaults = type(self)()
        for table, keys in self.card_tables.items():
            for key, name in keys.items():
                if name in _QUIET and getattr(self, name) == getattr(defaults, name):
                    tables.get(table, {}).pop(key, None)
        if self.fit_options:
            tables["fit"]["options"] = dict(self.fit_options)
        return {t: body for t, body in tables.items() if body}


# --- running ----------------------------------------------------------------------------
def _data(exp: GridworldExperiment, world: GridWorld, w_true: np.ndarray, rng):
    """The demonstrations (or ranked preferences) of ``exp``."""
    design = {"n_trajectories": exp.n_trajectories, "horizon": exp.horizon, "rng": rng}
    if exp.likelihood == "preference":
        trajectories = rollouts(world, w_true, beta=list(exp.rollout_betas), **design)
        return rank_by_return(trajectories, w_true, world, n_pairs=exp.n_pairs, rng=rng)
    return demonstrate(world, w_true, coverage=exp.coverage, beta=exp.expert_beta, **design)


def run_experiment(
    exp: GridworldExperiment, *, progressbar: bool = False, log_likelihood: bool = True
) -> ExperimentResult:
    """Build the world and data of ``exp``, fit the posterior and score it.

    Steps: ``GridWorld(size, n_features, slip, discount, seed)``; the true weights
    (``exp.w_true`` or ``N(0, 1)`` draws); the data -- :func:`pm_birl.demonstrate` for the
    Boltzmann and trajectory likelihoods, ranked :func:`pm_birl.rollouts` for the preference
    likelihood; the model (:func:`pm_birl.boltzmann_model`, :func:`pm_birl.preference_model`)
    fitted by :func:`pm_birl.fit` with :attr:`GridworldExperiment.fit_method`, or
    :func:`pm_birl.fit_trajectory_birl`, all with ``random_seed=exp.seed`` and PyMC's own
    convergence checks off (:func:`pm_birl.diagnose` does them); then
    :func:`pm_birl.metrics.posterior_metrics`. Failed convergence checks are logged as a
    warning on the ``pm_birl.experiments`` logger, not raised.

    Parameters
    ----------
    exp : GridworldExperiment
    progressbar : bool, default False
        Show the sampler's progress bar.
    log_likelihood : bool, default True
        Add the ``log_likelihood`` group to the fit (:func:`pm_birl.fit`'s keyword); False
        leaves it out (``pm-birl demo`` does: nothing it prints or writes reads it, and it
        costs a compile, seconds on a cold cache). The trajectory likelihood's fit always
        has it.

    Returns
    -------
    ExperimentResult

    Raises
    ------
    ParameterError
        If ``exp`` is not a :class:`GridworldExperiment`, for a bad ``fit_options`` entry
        (named by the method), or from the metrics when the true reward makes every policy
        equally good (normalized EVD undefined).
    """
    if not isinstance(exp, GridworldExperiment):
        raise ParameterError(
            f"`exp` must be a GridworldExperiment, got {type(exp).__name__}; build one with "
            "GridworldExperiment(...) or pm_birl.experiments.cards.load_card(path)"
        )
    logger.info("running %r", exp)
    start = time.perf_counter()
    world = GridWorld(exp.size, exp.n_features, exp.slip, exp.discount, seed=exp.seed)
    w_stream, demo_stream = np.random.SeedSequence(exp.seed).spawn(2)
    if exp.w_true is None:
        w_true = np.random.default_rng(w_stream).standard_normal(exp.n_features)
    else:
        w_true = np.asarray(exp.w_true, dtype=np.float64)
    w_true.setflags(write=False)
    data = _data(exp, world, w_true, np.random.default_rng(demo_stream))
    prior = {"beta": exp.beta, "prior": exp.prior, "prior_scale": exp.prior_scale}
    run = {"random_seed": exp.seed, "progressbar": progressbar, **exp.fit_kwargs}
    if exp.likelihood == "trajectory":
        traj_fit = fit_trajectory_birl(
            world, data, iterations=exp.iterations, method=exp.fit_method, **prior, **run
        )
        model, idata = traj_fit.model, traj_fit.idata
        mcmc = "sample_stats" in idata.children
        diagnosis = diagnose(idata, var_names="w") if mcmc else None
    else:
        if exp.likelihood == "preference":
            model = preference_model(world, data, normalize=exp.normalize, **prior)
        else:
            model = boltzmann_model(world, data, **prior)
        result = fit(model, method=exp.fit_method, log_likelihood=log_likelihood, **run)
        idata, diagnosis = result.idata, result.diagnosis
    seconds = time.perf_counter() - start
    raw = idata["posterior"].attrs.get("sampling_time")
    sample_seconds = float(raw) if isinstance(raw, numbers.Real) else None

    metrics = posterior_metrics(world, w_true, idata)
    logger.info("fit in %.1f s (sampling %s s): %s", seconds, sample_seconds, metrics)
    if diagnosis is not None and not diagnosis.ok:
        logger.warning("convergence checks failed: %s", "; ".join(diagnosis.failures))
    return ExperimentResult(
        experiment=exp,
        world=world,
        demos=data,
        w_true=w_true,
        model=model,
        idata=idata,
        diagnosis=diagnosis,
        metrics=metrics,
        seconds=seconds,
        sample_seconds=sample_seconds,
    )
