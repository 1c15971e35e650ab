"""A standard BIRL experiment on a grid world, described by one frozen configuration.

:class:`GridworldExperiment` holds every choice of the experiment: the world, the
demonstrations, the model, the true reward and the sampler. :func:`run_experiment`
builds the world, draws the demonstrations from the true reward, samples the
Boltzmann-action posterior with :func:`pymc.sample` and returns an
:class:`ExperimentResult` with the DataTree, the convergence :class:`~pm_birl.Diagnosis`
and the recovery metrics of :func:`pm_birl.metrics.posterior_metrics`.

Randomness
----------
One seed, :attr:`GridworldExperiment.seed`, drives everything, and no global random state
is used: it lays out the cell types (``GridWorld(seed=seed)``), it is the ``random_seed``
of :func:`pymc.sample`, and ``numpy.random.SeedSequence(seed).spawn(2)`` gives the two
independent streams of the random true weights (``w_true = None``) and of the
demonstrations. Giving ``w_true`` explicitly therefore leaves the demonstrated states
unchanged.
"""

from __future__ import annotations

import logging
import math
import numbers
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
import pymc as pm
import xarray as xr

from pm_birl.demonstrations import Demonstrations, demonstrate
from pm_birl.diagnostics import Diagnosis, diagnose
from pm_birl.errors import ParameterError
from pm_birl.likelihoods import boltzmann_model
from pm_birl.metrics import posterior_metrics
from pm_birl.priors import PRIORS
from pm_birl.worlds import GridWorld

__all__ = ["NUTS_SAMPLERS", "GridworldExperiment", "ExperimentResult", "run_experiment"]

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


# --- field checks -----------------------------------------------------------------------
def _is_int(v) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def _is_real(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)


def _is_weights(v) -> bool:
    if isinstance(v, str | bytes | dict) or not hasattr(v, "__len__"):
        return False
    arr = np.asarray(v, dtype=object)
    return arr.ndim == 1 and arr.size > 0 and all(_is_real(x) for x in arr.tolist())


@dataclass(frozen=True)
class _Field:
    """How one field of :class:`GridworldExperiment` is checked and normalised."""

    expected: str
    ok: Callable[[Any], bool]
    convert: Callable[[Any], Any]
    optional: bool = False

    def __call__(self, name: str, value):
        if value is None and self.optional:
            return None
        if not self.ok(value):
            raise ParameterError(f"`{name}` must be {self.expected}, got {value!r}")
        return self.convert(value)


def _int_field(lower: int, *, optional: str | None = None) -> _Field:
    """An int >= ``lower``; ``optional`` says what None means, when it is allowed."""
    text = f"an int >= {lower}"
    if optional is not None:
        text = f"None ({optional}) or {text}"
    return _Field(text, lambda v: _is_int(v) and v >= lower, int, optional is not None)


_UNIT = _Field("a number in [0, 1)", lambda v: _is_real(v) and 0.0 <= v < 1.0, float)
_POSITIVE = _Field("a finite number > 0", lambda v: _is_real(v) and v > 0.0, float)

#: The check of every field, by name; the model cards (:mod:`pm_birl.cards`) use them too.
FIELDS: dict[str, _Field] = {
    "size": _int_field(2),
    "n_features": _int_field(1),
    "slip": _UNIT,
    "discount": _UNIT,
    "coverage": _Field(
        "a number in (0, 1] (None with n_trajectories)",
        lambda v: _is_real(v) and 0.0 < v <= 1.0,
        float,
        optional=True,
    ),
    "n_trajectories": _int_field(1, optional="the state-coverage design"),
    "horizon": _int_field(1, optional="the state-coverage design"),
    "expert_beta": _Field(
        "None (the optimal expert) or a finite number > 0",
        _POSITIVE.ok,
        float,
        optional=True,
    ),
    "beta": _POSITIVE,
    "prior": _Field(f"one of {list(PRIORS)}", lambda v: isinstance(v, str) and v in PRIORS, str),
    "prior_scale": _POSITIVE,
    "w_true": _Field(
        "None or a non-empty 1-D sequence of finite numbers, one per feature",
        _is_weights,
        lambda v: tuple(float(x) for x in np.asarray(v, dtype=object).tolist()),
        optional=True,
    ),
    "draws": _int_field(1),
    "tune": _int_field(0),
    "chains": _int_field(1),
    "cores": _int_field(1, optional="PyMC's default"),
    "nuts_sampler": _Field(
        f"None (PyMC's default) or one of {list(NUTS_SAMPLERS)}",
        lambda v: isinstance(v, str) and v in NUTS_SAMPLERS,
        str,
        optional=True,
    ),
    "mass_matrix": _Field(
        f"None (low_rank with nutpie) or one of {list(MASS_MATRICES)} (nutpie only)",
        lambda v: isinstance(v, str) and v in MASS_MATRICES,
        str,
        optional=True,
    ),
    "seed": _int_field(0),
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
        if self.w_true is not None and len(self.w_true) != self.n_features:
            raise ParameterError(
                f"`w_true` must hold one weight per feature (n_features = {self.n_features}), "
                f"got {len(self.w_true)} weights {list(self.w_true)}"
            )

    @property
    def sample_kwargs(self) -> dict:
        """Sampler-specific keyword arguments of :func:`pymc.sample` (nutpie's adaptation)."""
        if self.nuts_sampler not in (None, "nutpie"):
            return {}
        return {"nuts": {"adaptation": self.mass_matrix or "low_rank"}}

    def to_dict(self) -> dict[str, Any]:
        """The settings as a JSON-ready dict (``w_true`` as a list or None)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        if out["w_true"] is not None:
            out["w_true"] = list(out["w_true"])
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
    demos : Demonstrations
    w_true : ndarray, shape (n_features,)
        True reward weights (given or drawn).
    model : pm.Model
        The Boltzmann-action model (:func:`pm_birl.boltzmann_model`).
    idata : xarray.DataTree
        Result of :func:`pymc.sample`, with the groups ``posterior``, ``sample_stats`` and
        ``log_likelihood`` (among others).
    diagnosis : Diagnosis
        :func:`pm_birl.diagnose` of ``w``.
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
    demos: Demonstrations
    w_true: np.ndarray
    model: pm.Model
    idata: xr.DataTree
    diagnosis: Diagnosis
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

        return az.summary(self.idata, var_names=["w"])

    def to_dict(self) -> dict[str, Any]:
        """The figures of the run as JSON-ready Python values (NaN and inf become None).

        Keys: ``rhat_max``, ``ess_bulk_min``, ``ess_tail_min``, ``divergences``, ``ok``
        (from :attr:`diagnosis`), ``nevd``, ``evd``, ``policy_accuracy``, ``cosine``
        (from :attr:`metrics`), ``seconds``, ``sample_seconds``, ``w_true``, ``w_mean``
        and ``experiment`` (:meth:`GridworldExperiment.to_dict`).
        """
        d = self.diagnosis
        out: dict[str, Any] = {
            "rhat_max": _json_float(d.rhat_max),
            "ess_bulk_min": _json_float(d.ess_bulk_min),
            "ess_tail_min": _json_float(d.ess_tail_min),
            "divergences": int(d.divergences),
            "ok": bool(d.ok),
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
            f"ExperimentResult({self.experiment!r}, ok={self.diagnosis.ok}, "
            f"nevd={m['nevd']:.4g}, cosine={m['cosine']:.4g}, seconds={self.seconds:.1f})"
        )


# --- running ----------------------------------------------------------------------------
def run_experiment(exp: GridworldExperiment, *, progressbar: bool = False) -> ExperimentResult:
    """Build the world and demonstrations of ``exp``, sample the posterior and score it.

    Steps: ``GridWorld(size, n_features, slip, discount, seed)``; the true weights
    (``exp.w_true`` or ``N(0, 1)`` draws); :func:`pm_birl.demonstrate` from them;
    :func:`pm_birl.boltzmann_model`; :func:`pymc.sample` with ``random_seed=exp.seed``
    and PyMC's own convergence checks off (:func:`pm_birl.diagnose` does them);
    :func:`pymc.compute_log_likelihood`; then :func:`pm_birl.diagnose` of ``w`` and
    :func:`pm_birl.metrics.posterior_metrics`. Failed convergence checks are logged as a
    warning on the ``pm_birl.experiments`` logger, not raised.

    Parameters
    ----------
    exp : GridworldExperiment
    progressbar : bool, default False
        Show PyMC's progress bar.

    Returns
    -------
    ExperimentResult

    Raises
    ------
    ParameterError
        If ``exp`` is not a :class:`GridworldExperiment`, or from the metrics when the
        true reward makes every policy equally good (normalized EVD undefined).
    """
    if not isinstance(exp, GridworldExperiment):
        raise ParameterError(
            f"`exp` must be a GridworldExperiment, got {type(exp).__name__}; build one with "
            "GridworldExperiment(...) or pm_birl.cards.load_card(path)"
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
    demos = demonstrate(
        world,
        w_true,
        coverage=1.0 if exp.coverage is None else exp.coverage,
        beta=exp.expert_beta,
        n_trajectories=exp.n_trajectories,
        horizon=exp.horizon,
        rng=np.random.default_rng(demo_stream),
    )
    model = boltzmann_model(
        world, demos, beta=exp.beta, prior=exp.prior, prior_scale=exp.prior_scale
    )
    with model:
        idata = pm.sample(
            draws=exp.draws,
            tune=exp.tune,
            chains=exp.chains,
            cores=exp.cores,
            nuts_sampler=exp.nuts_sampler,
            random_seed=exp.seed,
            progressbar=progressbar,
            compute_convergence_checks=False,
            **exp.sample_kwargs,
        )
    idata = pm.compute_log_likelihood(idata, model=model, progressbar=False)
    seconds = time.perf_counter() - start
    raw = idata["posterior"].attrs.get("sampling_time")
    sample_seconds = float(raw) if isinstance(raw, numbers.Real) else None

    diagnosis = diagnose(idata, var_names="w")
    metrics = posterior_metrics(world, w_true, idata)
    logger.info("fit in %.1f s (sampling %s s): %s", seconds, sample_seconds, metrics)
    if not diagnosis.ok:
        logger.warning("convergence checks failed: %s", "; ".join(diagnosis.failures))
    return ExperimentResult(
        experiment=exp,
        world=world,
        demos=demos,
        w_true=w_true,
        model=model,
        idata=idata,
        diagnosis=diagnosis,
        metrics=metrics,
        seconds=seconds,
        sample_seconds=sample_seconds,
    )
