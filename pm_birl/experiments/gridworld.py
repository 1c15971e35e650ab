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
import math
import numbers
import time
from dataclasses import dataclass, field, fields
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
import pymc as pm
import xarray as xr

from pm_birl._validation import Field, is_int, is_real
from pm_birl.data.demonstrations import Demonstrations, demonstrate
from pm_birl.data.preferences import Preferences, rank_by_return, rollouts
from pm_birl.diagnostics import Diagnosis, diagnose
from pm_birl.errors import ParameterError
from pm_birl.fitting.fit import METHODS, fit
from pm_birl.fitting.trajectory import fit_trajectory_birl
from pm_birl.likelihoods import boltzmann_model
from pm_birl.likelihoods.preferences import preference_model
from pm_birl.metrics import posterior_metrics
from pm_birl.priors import PRIORS
from pm_birl.worlds import GridWorld

__all__ = [
    "NUTS_SAMPLERS",
    "LIKELIHOODS",
    "METHODS",
    "GridworldExperiment",
    "ExperimentResult",
    "run_experiment",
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


# --- field checks -----------------------------------------------------------------------
def _is_option_value(v) -> bool:
    return isinstance(v, str | bool) or is_real(v)


def _options(v) -> tuple[tuple[str, Any], ...]:
    items = v.items() if isinstance(v, dict) else v
    return tuple(sorted((str(k), x) for k, x in items))


def _is_options(v) -> bool:
    if isinstance(v, dict):
        items = list(v.items())
    elif isinstance(v, tuple | list):
        if not all(isinstance(p, tuple | list) and len(p) == 2 for p in v):
            return False
        items = list(v)
    else:
        return False
    return all(isinstance(k, str) and k and _is_option_value(x) for k, x in items)


def _is_weights(v) -> bool:
    if isinstance(v, str | bytes | dict) or not hasattr(v, "__len__"):
        return False
    arr = np.asarray(v, dtype=object)
    return arr.ndim == 1 and arr.size > 0 and all(is_real(x) for x in arr.tolist())


def _int_field(lower: int, *, optional: str | None = None) -> Field:
    """An int >= ``lower``; ``optional`` says what None means, when it is allowed."""
    text = f"an int >= {lower}"
    if optional is not None:
        text = f"None ({optional}) or {text}"
    return Field(text, lambda v: is_int(v) and v >= lower, int, optional is not None)


_UNIT = Field("a number in [0, 1)", lambda v: is_real(v) and 0.0 <= v < 1.0, float)
_POSITIVE = Field("a finite number > 0", lambda v: is_real(v) and v > 0.0, float)

#: The check of every field, by name; the model cards (:mod:`pm_birl.experiments.cards`)
#: use them too.
FIELDS: dict[str, Field] = {
    "size": _int_field(2),
    "n_features": _int_field(1),
    "slip": _UNIT,
    "discount": _UNIT,
    "coverage": Field(
        "a number in (0, 1] (None with n_trajectories)",
        lambda v: is_real(v) and 0.0 < v <= 1.0,
        float,
        optional=True,
    ),
    "n_trajectories": _int_field(1, optional="the state-coverage design"),
    "horizon": _int_field(1, optional="the state-coverage design"),
    "expert_beta": Field(
        "None (the optimal expert) or a finite number > 0",
        _POSITIVE.ok,
        float,
        optional=True,
    ),
    "beta": _POSITIVE,
    "prior": Field(f"one of {list(PRIORS)}", lambda v: isinstance(v, str) and v in PRIORS, str),
    "prior_scale": _POSITIVE,
    "w_true": Field(
        "None or a non-empty 1-D sequence of finite numbers, one per feature",
        _is_weights,
        lambda v: tuple(float(x) for x in np.asarray(v, dtype=object).tolist()),
        optional=True,
    ),
    "draws": _int_field(1),
    "tune": _int_field(0),
    "chains": _int_field(1),
    "cores": _int_field(1, optional="PyMC's default"),
    "nuts_sampler": Field(
        f"None (PyMC's default) or one of {list(NUTS_SAMPLERS)}",
        lambda v: isinstance(v, str) and v in NUTS_SAMPLERS,
        str,
        optional=True,
    ),
    "mass_matrix": Field(
        f"None (low_rank with nutpie) or one of {list(MASS_MATRICES)} (nutpie only)",
        lambda v: isinstance(v, str) and v in MASS_MATRICES,
        str,
        optional=True,
    ),
    "seed": _int_field(0),
    "likelihood": Field(
        f"one of {list(LIKELIHOODS)}", lambda v: isinstance(v, str) and v in LIKELIHOODS, str
    ),
    "method": Field(
        f"None (the likelihood's default) or one of {list(METHODS)}",
        lambda v: isinstance(v, str) and v in METHODS,
        str,
        optional=True,
    ),
    "fit_options": Field(
        "a mapping of option names to numbers, strings or booleans",
        _is_options,
        _options,
    ),
    "rollout_betas": Field(
        "a non-empty 1-D sequence of finite numbers > 0",
        lambda v: _is_weights(v) and all(x > 0 for x in np.asarray(v, dtype=object).tolist()),
        lambda v: tuple(float(x) for x in np.asarray(v, dtype=object).tolist()),
    ),
    "n_pairs": _int_field(1, optional="every strictly ordered pair"),
    "normalize": Field('None (no gauge) or "unit"', lambda v: v == "unit", str, optional=True),
    "iterations": _int_field(1),
}


# --- the experiment ---------------------------------------------------------------------
@dataclass(frozen=True)
class GridworldExperiment:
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

    size: int = 8
    n_features: int = 4
    slip: float = 0.1
    discount: float = 0.95
    coverage: float | None = 0.5
    n_trajectories: int | None = None
    horizon: int | None = None
    expert_beta: float | None = None
    beta: float = 5.0
    prior: str = "normal"
    prior_scale: float = 1.0
    w_true: tuple[float, ...] | None = None
    draws: int = 1000
    tune: int = 1000
    chains: int = 4
    cores: int | None = None
    nuts_sampler: str | None = None
    mass_matrix: str | None = None
    seed: int = 0
    likelihood: str = "boltzmann"
    method: str | None = None
    fit_options: tuple[tuple[str, Any], ...] = ()
    rollout_betas: tuple[float, ...] = ROLLOUT_BETAS
    n_pairs: int | None = None
    normalize: str | None = None
    iterations: int = 10

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, FIELDS[f.name](f.name, getattr(self, f.name)))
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
                    f"{self.n_trajectories} are two different designs: pass coverage=None "
                    "for trajectories"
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
        if self.w_true is not None and len(self.w_true) != self.n_features:
            raise ParameterError(
                f"`w_true` must hold one weight per feature (n_features = {self.n_features}), "
                f"got {len(self.w_true)} weights {list(self.w_true)}"
            )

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
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        for key in ("w_true", "rollout_betas"):
            if out[key] is not None:
                out[key] = list(out[key])
        out["fit_options"] = dict(self.fit_options)
        return out


# --- the result -------------------------------------------------------------------------
def _json_float(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


@dataclass(frozen=True, eq=False, repr=False)
class ExperimentResult:
    """What :func:`run_experiment` returns.

    Attributes
    ----------
    experiment : GridworldExperiment
        The settings.
    world : GridWorld
    demos : Demonstrations or Preferences
        The demonstrations, or the ranked preferences of the preference likelihood.
    w_true : ndarray, shape (n_features,)
        True reward weights (given or drawn).
    model : pm.Model
        The fitted model (Boltzmann, preference, or the final trajectory model).
    idata : xarray.DataTree
        The fit (:attr:`pm_birl.fitting.fit.FitResult.idata`), with the groups
        ``posterior`` and ``log_likelihood`` (MCMC: also ``sample_stats``; the trajectory
        likelihood: also ``history``). A MAP fit is one draw with
        ``posterior.attrs["point_estimate"] = True``.
    diagnosis : Diagnosis or None
        :func:`pm_birl.diagnose` of ``w`` for the MCMC methods; None for MAP, ADVI and
        AVRIL, where R-hat and ESS do not apply.
    metrics : dict of str to float
        :func:`pm_birl.metrics.posterior_metrics`: ``nevd``, ``evd``,
        ``policy_accuracy``, ``cosine``.
    seconds : float
        Wall time of the whole fit: world, demonstrations, model, compilation, sampling
        and log likelihood.
    sample_seconds : float or None
        Sampling time reported by the sampler (``idata.posterior.attrs["sampling_time"]``),
        None when it is absent.
    """

    experiment: GridworldExperiment
    world: GridWorld
    demos: Demonstrations | Preferences
    w_true: np.ndarray
    model: pm.Model
    idata: xr.DataTree
    diagnosis: Diagnosis | None
    metrics: dict[str, float]
    seconds: float
    sample_seconds: float | None = field(default=None)

    @property
    def w_mean(self) -> np.ndarray:
        """Posterior mean of ``w``, shape ``(n_features,)``."""
        w = self.idata["posterior"]["w"]
        return np.asarray(w.mean(dim=("chain", "draw")).values, dtype=np.float64)

    def summary(self):
        """The ArviZ summary table of ``w`` (:func:`arviz.summary`).

        Returns
        -------
        pandas.DataFrame
            One row per feature, ``w[f0]`` ..., with the mean, sd, credible interval,
            bulk and tail ESS, R-hat and MCSE columns of ArviZ 1.x.
        """
        import arviz as az

        if self.diagnosis is None:  # a point or independent draws: no chain diagnostics
            return az.summary(self.idata, var_names=["w"], kind="stats")
        return az.summary(self.idata, var_names=["w"])

    def to_dict(self) -> dict[str, Any]:
        """The figures of the run as JSON-ready Python values (NaN and inf become None).

        Keys: ``method``, ``likelihood``; ``rhat_max``, ``ess_bulk_min``,
        ``ess_tail_min``, ``divergences``, ``ok`` (from :attr:`diagnosis`; None without
        one); ``nevd``, ``evd``, ``policy_accuracy``, ``cosine``
        (from :attr:`metrics`), ``seconds``, ``sample_seconds``, ``w_true``, ``w_mean``
        and ``experiment`` (:meth:`GridworldExperiment.to_dict`).
        """
        d = self.diagnosis
        out: dict[str, Any] = {
            "method": self.experiment.fit_method,
            "likelihood": self.experiment.likelihood,
            "rhat_max": None if d is None else _json_float(d.rhat_max),
            "ess_bulk_min": None if d is None else _json_float(d.ess_bulk_min),
            "ess_tail_min": None if d is None else _json_float(d.ess_tail_min),
            "divergences": None if d is None else int(d.divergences),
            "ok": None if d is None else bool(d.ok),
        }
        for key in ("nevd", "evd", "policy_accuracy", "cosine"):
            out[key] = _json_float(self.metrics[key])
        out["seconds"] = _json_float(self.seconds)
        out["sample_seconds"] = (
            None if self.sample_seconds is None else _json_float(self.sample_seconds)
        )
        out["w_true"] = [float(x) for x in self.w_true]
        out["w_mean"] = [_json_float(x) for x in self.w_mean]
        out["experiment"] = self.experiment.to_dict()
        return out

    def plot(self, path: str | PathLike[str]) -> Path:
        """Write the reward heatmap (true, posterior mean, posterior sd) as a PNG.

        Draws :func:`pm_birl.plotting.plot_reward_posterior` with ``w_true``, renders it
        with the Agg canvas (whatever the pyplot backend) and closes the figure.

        Parameters
        ----------
        path : str or path-like
            File to write; its directory must exist.

        Returns
        -------
        pathlib.Path
            ``path``.

        Raises
        ------
        ParameterError
            If the directory of ``path`` does not exist.
        """
        import matplotlib.pyplot as plt
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        from pm_birl.plotting import plot_reward_posterior

        path = Path(path)
        if not path.parent.is_dir():
            raise ParameterError(
                f"cannot write the PNG `path` = {str(path)!r}: directory "
                f"{str(path.parent)!r} does not exist"
            )
        fig = plot_reward_posterior(self.world, self.idata, w_true=self.w_true)
        try:
            FigureCanvasAgg(fig)
            fig.savefig(path, format="png", dpi=100)
        finally:
            plt.close(fig)
        logger.info("wrote %s", path)
        return path

    def __repr__(self) -> str:
        m = self.metrics
        return (
            f"ExperimentResult({self.experiment!r}, "
            f"ok={None if self.diagnosis is None else self.diagnosis.ok}, "
            f"nevd={m['nevd']:.4g}, cosine={m['cosine']:.4g}, seconds={self.seconds:.1f})"
        )


# --- running ---------------------------------------------------------------------------
def _data(exp: GridworldExperiment, world: GridWorld, w_true: np.ndarray, rng):
    """The demonstrations (or ranked preferences) of ``exp``."""
    if exp.likelihood == "preference":
        trajectories = rollouts(
            world,
            w_true,
            n_trajectories=exp.n_trajectories,
            horizon=exp.horizon,
            beta=list(exp.rollout_betas),
            rng=rng,
        )
        return rank_by_return(trajectories, w_true, world, n_pairs=exp.n_pairs, rng=rng)
    return demonstrate(
        world,
        w_true,
        coverage=exp.coverage,
        beta=exp.expert_beta,
        n_trajectories=exp.n_trajectories,
        horizon=exp.horizon,
        rng=rng,
    )


def run_experiment(exp: GridworldExperiment, *, progressbar: bool = False) -> ExperimentResult:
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
    method = exp.fit_method
    if exp.likelihood == "trajectory":
        traj_fit = fit_trajectory_birl(
            world,
            data,
            iterations=exp.iterations,
            method=method,
            beta=exp.beta,
            prior=exp.prior,
            prior_scale=exp.prior_scale,
            random_seed=exp.seed,
            progressbar=progressbar,
            **exp.fit_kwargs,
        )
        model, idata = traj_fit.model, traj_fit.idata
        mcmc = "sample_stats" in idata.children
        diagnosis = diagnose(idata, var_names="w") if mcmc else None
    else:
        if exp.likelihood == "preference":
            model = preference_model(
                world,
                data,
                beta=exp.beta,
                prior=exp.prior,
                prior_scale=exp.prior_scale,
                normalize=exp.normalize,
            )
        else:
            model = boltzmann_model(
                world, data, beta=exp.beta, prior=exp.prior, prior_scale=exp.prior_scale
            )
        result = fit(
            model,
            method=method,
            random_seed=exp.seed,
            progressbar=progressbar,
            **exp.fit_kwargs,
        )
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
