"""The busy-airport experiment: five behaviours learned in a moving crowd, run closed-loop.

:class:`AirportExperiment` holds every setting; :func:`run_airport_experiment` runs, for
each behaviour of :attr:`AirportExperiment.behaviours` (of :data:`AIRPORT_BEHAVIOURS`:
polite, sociable, rude, merge, slipstream), the pipeline

1. the busy airport (:func:`~pm_birl.worlds.navigation.presets.busy_airport`: standing
   groups, single people, a flow and walkers toward the goal, **moving** by the
   social-force model), its controller graph
   (:func:`~pm_birl.worlds.navigation.builder.build_navigation_graph`) and the
   time-expanded graph (:func:`~pm_birl.worlds.navigation.timed.build_timed_graph`:
   state = vertex x time slice, each controller's features scored at the time the robot
   would drive it) -- built once and shared by the behaviours;
2. the **reference** of every compared behaviour (:data:`COMPARED`: the five and the
   contrasts ``no_merge`` and ``direct``): ``n_expert_runs`` closed-loop runs
   (:func:`~pm_birl.experiments.closed_loop.run_closed_loop`) of its generating weights'
   optimal policy in the moving crowd, and the median of each metric
   (:func:`~pm_birl.experiments.crowd_metrics.closed_loop_metrics`);
3. ``n_demonstrations`` closed-loop expert demonstrations with the generating weights
   (:func:`~pm_birl.experiments.closed_loop.closed_loop_demonstrations`, a Boltzmann
   expert of rationality ``expert_beta``), as trajectories on the timed graph;
4. the iterative trajectory-sample fit
   (:func:`~pm_birl.fitting.trajectory.fit_trajectory_birl`, MAP iterations, the
   ``"cost"`` prior ``w <= 0``) on the timed graph, then **posterior draws**: NUTS
   (:func:`pm_birl.fit`) on the trajectory model of the final generated set, checked by
   :func:`pm_birl.diagnose` at its default settings;
5. the **posterior predictive** of behaviour: the optimal policies of ``n_policy_runs``
   posterior draws (evenly spaced over the chains) each run closed-loop once; every metric's
   median and 90% interval over those runs, the success rate and the collisions;
6. the distance of the posterior-predictive medians to each compared behaviour's reference
   (:func:`metric_distances`, as :func:`pm_birl.experiments.behaviour_metrics.metric_distances`:
   each metric scaled by its spread over the references) and whether the own behaviour's
   is the nearest (``matched``).

Randomness: ``numpy.random.SeedSequence(seed).spawn(3 + len(AIRPORT_BEHAVIOURS))`` gives
the streams of the scene, the graph builder, the references and one per behaviour of
:data:`AIRPORT_BEHAVIOURS` (spawned again into demonstrations, fit, posterior and
closed-loop runs), so a one-behaviour card gives that behaviour the same figures as
``models/airport.toml``.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Annotated, Any, ClassVar

import numpy as np
from pydantic import Field, Strict, field_validator, model_validator

from pm_birl._progress import progress_bar, resolve
from pm_birl.errors import ParameterError
from pm_birl.experiments.behaviour_metrics import metric_distances as behaviour_metric_distances
from pm_birl.experiments.behaviours import DEFAULT_TIME_COST
from pm_birl.experiments.crowd_metrics import CLOSED_LOOP_METRIC_NAMES
from pm_birl.experiments.results import json_float, write_png
from pm_birl.experiments.schema import (
    NON_NEGATIVE,
    POSITIVE,
    UNIT,
    CardKey,
    Expect,
    ExpertCardConfig,
    choice,
    integer,
    optional,
    same_names,
)

__all__ = [
    "AIRPORT_BEHAVIOURS",
    "CONTRASTS",
    "COMPARED",
    "POSTERIOR_METHODS",
    "AirportExperiment",
    "AirportResult",
    "BehaviourOutcome",
    "airport_references",
    "run_airport_experiment",
    "metric_distances",
    "interval",
    "plot_normativeness",
    "plot_frames",
    "CARD_TABLES",
]

logger = logging.getLogger(__name__)

#: The behaviours learned in the airport (the seed's five).
AIRPORT_BEHAVIOURS: tuple[str, ...] = ("polite", "sociable", "rude", "merge", "slipstream")
#: Their contrasts, compared but not learned.
CONTRASTS: tuple[str, ...] = ("no_merge", "direct")
#: Every behaviour whose closed-loop reference a learned policy is compared with.
COMPARED: tuple[str, ...] = AIRPORT_BEHAVIOURS + CONTRASTS
#: ADVI's steps by default: from the last MAP iteration, 600 Adam steps of 0.02 settle the
#: spread (about 50 ms a step on a 60-vertex airport's 2464 timed states at load 3-4).
ADVI_STEPS = 600
#: How the posterior draws are made after the MAP iterations.
POSTERIOR_METHODS: tuple[str, ...] = ("nuts", "advi")

_Names = Annotated[
    tuple[choice(AIRPORT_BEHAVIOURS), ...],
    Field(min_length=1),
    Expect(f"a non-empty list of distinct names from {list(AIRPORT_BEHAVIOURS)}"),
]

#: Card tables and keys -> the fields they set (a tuple: the values of a key that selects
#: a kind; None: read by :mod:`pm_birl.experiments.cards`).
CARD_TABLES: dict[str, dict[str, CardKey]] = {
    "world": {"kind": ("airport",)}
    | same_names("seed", "max_vertices", "n_initial", "max_rounds", "connection_radius")
    | same_names("discount", "slice", "n_slices"),
    "scene": same_names("n_people", "n_groups", "n_singles", "n_flow", "n_walkers"),
    "behaviour": {"names": "behaviours", "time_cost": "time_cost"},
    "demonstrations": same_names("n_demonstrations")
    | {"expert": ("boltzmann", "optimal")}
    | same_names("expert_beta"),
    "model": {"likelihood": ("trajectory",)} | same_names("beta", "prior_scale"),
    "fit": same_names("iterations", "n_uniform", "jacobian"),
    "posterior": {"method": "posterior_method"}
    | same_names("draws", "tune", "chains", "advi_steps"),
    "closed_loop": same_names(
        "n_expert_runs", "n_policy_runs", "max_time", "safety", "safety_margin"
    ),
    "output": {"png": None},
}


# --- the experiment ------------------------------------------------------------------------
class AirportExperiment(ExpertCardConfig):
    """Every setting of the busy-airport experiment, validated on construction.

    Parameters
    ----------
    behaviours : sequence of str, default the five of :data:`AIRPORT_BEHAVIOURS`
        The behaviours learned, distinct; each is compared with every behaviour of
        :data:`COMPARED`.
    seed : int, default 0
        The one seed (see the module notes), >= 0.
    n_people : int or None
        All the people of :func:`~pm_birl.worlds.navigation.presets.busy_airport` at once
        (split by :func:`~pm_birl.worlds.navigation.presets.airport_counts`), >= 2; then
        none of the four counts below may be given. None (default): the counts.
    n_groups, n_singles, n_flow, n_walkers : int or None
        People of :func:`~pm_birl.worlds.navigation.presets.busy_airport`: related
        groups, single people, flow members, walkers toward the goal (at most 4); None
        (default) takes the preset's own number (3, 3, 8, 3: 21 people).
    max_vertices : int, default 60
        Graph builder: most vertices, in ``[3, 300]``. Every gradient of the fit solves
        the timed graph (``max_vertices`` x about 44 slices), so its cost grows with it.
    n_initial : int, default 60
        Graph builder: uniform initial samples of the free space.
    max_rounds : int, default 200
        Graph builder: most refinement rounds.
    connection_radius : float, default 1.8
        Graph builder: candidate controllers join vertices closer than this (m).
    discount : float, default 0.99
        Discount of the graph's MDP, in ``[0, 1)``.
    slice : float, default 1.0
        Seconds per time slice of the timed graph, > 0.
    n_slices : int or None
        Time slices ``K`` of the timed graph (the last is the scene frozen at its time),
        >= 2; None (default): twice the fastest path's time, at least 20
        (:func:`~pm_birl.worlds.navigation.timed.build_timed_graph`).
    time_cost : float, default 0.1
        Cost per second on the ``time`` feature.
    n_demonstrations : int, default 10
        Closed-loop expert demonstrations per behaviour, >= 1.
    expert_beta : float or None, default 5.0
        Rationality of the Boltzmann expert; None for the optimal expert.
    beta : float, default 0.3
        Rationality of the trajectory-sample likelihood.
    prior_scale : float, default 2.0
        Scale of the ``"cost"`` prior: ``w_k = -c_k``, ``c_k ~ HalfNormal(prior_scale)``.
    iterations : int, default 10
        MAP fits of the iterative trajectory BIRL (one generated trajectory per fit).
    n_uniform : int, default 5
        Uniform-policy trajectories generated before the first fit.
    jacobian : bool, default True
        Whether the MAP iterations include the prior's log-Jacobian
        (``fit_trajectory_birl(jacobian=...)``).
    posterior_method : {"nuts", "advi"}, default "advi"
        How the posterior draws are made on the trajectory model of the final generated
        set (:func:`pm_birl.fit`): NUTS, Markov chains that :func:`pm_birl.diagnose`
        checks, or ADVI (mean-field, ``advi_steps`` steps, then ``draws`` independent
        draws; its diagnosis is "not applicable"). PolicyWalk, the package's other MCMC,
        takes the named priors only, not the cost prior.
    draws, tune, chains : int or None
        NUTS: draws and tuning steps per chain, and chains; ADVI: ``draws`` draws (``tune``
        and ``chains`` must be None). None (default) takes the method's defaults
        (:data:`~pm_birl.fitting.mcmc.NUTS_DEFAULTS`; ADVI: 1000 draws).
    advi_steps : int or None
        ADVI's optimisation steps (``pm.fit(n=...)``, Adam at
        :data:`ADVI_LEARNING_RATE` from the last MAP iteration), >= 1; None (default):
        :data:`ADVI_STEPS`; must be None with NUTS.
    n_expert_runs : int, default 6
        Closed-loop runs of each compared behaviour's reference, >= 1.
    n_policy_runs : int, default 12
        Posterior draws whose policies run closed-loop (one run each), >= 1, at most
        ``draws * chains``.
    max_time : float or None
        Seconds before a closed-loop run times out, > 0; None (default): the timed graph's
        horizon, ``(n_slices - 1) * slice``.
    safety : bool, default True
        Every closed-loop run (references, demonstrations, policies) drives with the safety
        layer of :func:`~pm_birl.experiments.closed_loop.run_closed_loop` (unsafe
        controllers masked at each decision, a protective stop while driving).
    safety_margin : float, default 0.1
        Metres beyond contact that the safety layer keeps, >= 0.

    Raises
    ------
    ParameterError
        Naming the field, the value and the expected form.
    """

    behaviours: _Names = AIRPORT_BEHAVIOURS
    seed: integer(0) = 0
    n_people: optional(integer(2), "the four counts") = None
    n_groups: optional(integer(0), "the preset's number") = None
    n_singles: optional(integer(0), "the preset's number") = None
    n_flow: optional(integer(0), "the preset's number") = None
    n_walkers: optional(integer(0, 4), "the preset's number") = None
    max_vertices: integer(3, 300) = 60
    n_initial: integer(0) = 60
    max_rounds: integer(0) = 200
    connection_radius: POSITIVE = 1.8
    discount: UNIT = 0.99
    slice: POSITIVE = 1.0
    n_slices: optional(integer(2), "twice the fastest path's time, at least 20") = None
    time_cost: NON_NEGATIVE = DEFAULT_TIME_COST
    n_demonstrations: integer(1) = 10
    expert_beta: optional(POSITIVE, "the optimal expert") = 5.0
    beta: POSITIVE = 0.3
    prior_scale: POSITIVE = 2.0
    iterations: integer(1) = 10
    n_uniform: integer(1) = 5
    jacobian: Annotated[bool, Strict(), Expect("true or false")] = True
    posterior_method: choice(POSTERIOR_METHODS) = "advi"
    draws: optional(integer(1), "the method's default") = None
    tune: optional(integer(0), "the method's default") = None
    chains: optional(integer(1), "the method's default") = None
    advi_steps: optional(integer(1), f"{ADVI_STEPS} with ADVI") = None
    n_expert_runs: integer(1) = 6
    n_policy_runs: integer(1) = 12
    max_time: optional(POSITIVE, "the timed graph's horizon") = None
    safety: Annotated[bool, Strict(), Expect("true or false")] = True
    safety_margin: NON_NEGATIVE = 0.1

    card_tables: ClassVar[dict[str, dict[str, CardKey]]] = CARD_TABLES
    card_required: ClassVar[tuple[tuple[str, str], ...]] = (
        ("world", "kind"),
        ("model", "likelihood"),
    )

    @field_validator("behaviours")
    @classmethod
    def _distinct(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        if len(set(value)) != len(value):
            raise ParameterError(
                f"AirportExperiment `behaviours` must be distinct names from "
                f"{list(AIRPORT_BEHAVIOURS)}, got {list(value)}"
            )
        return value

    @model_validator(mode="after")
    def _consistent(self) -> AirportExperiment:
        """Checks between fields (raise ParameterError, never a pydantic error)."""
        counts = {k: v for k, v in self.scene_kwargs().items() if k != "n_people"}
        if self.n_people is not None and counts:
            raise ParameterError(
                f"AirportExperiment `n_people` = {self.n_people} sets every count of the "
                f"scene, so {sorted(counts)} must be left out (None)"
            )
        nuts = self.posterior_method == "nuts"
        wrong = ["advi_steps"] if nuts else ["tune", "chains"]
        for name in wrong:
            if getattr(self, name) is not None:
                raise ParameterError(
                    f"AirportExperiment `{name}` = {getattr(self, name)!r} does not apply to "
                    f"posterior_method {self.posterior_method!r}; expected None"
                )
        n_draws = self.n_draws
        if self.n_policy_runs > n_draws:
            raise ParameterError(
                f"AirportExperiment `n_policy_runs` = {self.n_policy_runs} exceeds the "
                f"{n_draws} posterior draws; expected at most draws (x chains with NUTS)"
            )
        return self

    def scene_kwargs(self) -> dict[str, int]:
        """Keywords of :func:`~pm_birl.worlds.navigation.presets.busy_airport` (those set)."""
        names = ("n_people", "n_groups", "n_singles", "n_flow", "n_walkers")
        return {n: getattr(self, n) for n in names if getattr(self, n) is not None}

    def graph_kwargs(self) -> dict[str, Any]:
        """Keywords of :func:`~pm_birl.worlds.navigation.builder.build_navigation_graph`."""
        return {
            "max_vertices": self.max_vertices,
            "n_initial": self.n_initial,
            "max_rounds": self.max_rounds,
            "connection_radius": self.connection_radius,
            "discount": self.discount,
        }

    def fit_kwargs(self) -> dict[str, Any]:
        """Keywords of :func:`~pm_birl.fitting.trajectory.fit_trajectory_birl` but the prior
        and the seed."""
        return {
            "iterations": self.iterations,
            "method": "map",
            "n_initial": self.n_uniform,
            "beta": self.beta,
            "prior_scale": self.prior_scale,
            "jacobian": self.jacobian,
        }

    @property
    def n_draws(self) -> int:
        """Posterior draws in all: draws x chains (NUTS) or draws (ADVI)."""
        kw = self.sampler_kwargs()
        return kw["draws"] * kw["chains"] if "chains" in kw else kw["n_draws"]

    def sampler_kwargs(self) -> dict[str, Any]:
        """Keywords of :func:`pm_birl.fit` for the posterior draws but the method and seed:
        NUTS's ``draws``, ``tune``, ``chains``, or ADVI's ``n`` and ``n_draws``, the
        method's defaults where None."""
        if self.posterior_method == "advi":
            from pm_birl.fitting.advi import ADVI_DRAWS

            return {
                "n": ADVI_STEPS if self.advi_steps is None else self.advi_steps,
                "n_draws": ADVI_DRAWS if self.draws is None else self.draws,
            }
        from pm_birl.fitting.mcmc import NUTS_DEFAULTS as defaults

        return {
            k: defaults[k] if getattr(self, k) is None else getattr(self, k)
            for k in ("draws", "tune", "chains")
        }

    def to_dict(self) -> dict[str, Any]:
        """Every field, JSON-ready (tuples as lists); ``AirportExperiment(**d)`` rebuilds it."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self.settings().items()}


# --- figures of runs -------------------------------------------------------------------------
def interval(values, *, prob: float = 0.9) -> tuple[float, float, float]:
    """The median and the central ``prob`` interval of finite values.

    Parameters
    ----------
    values : array_like, shape (n,)
    prob : float, default 0.9
        Mass of the interval, in ``(0, 1)``.

    Returns
    -------
    (median, lower, upper) : tuple of float
        NaN where no value is finite.
    """
    x = np.asarray(values, dtype=np.float64).ravel()
    x = x[np.isfinite(x)]
    if not x.size:
        return math.nan, math.nan, math.nan
    lo, med, hi = np.quantile(x, [(1 - prob) / 2, 0.5, (1 + prob) / 2])
    return float(med), float(lo), float(hi)


def metric_distances(metrics: Mapping[str, float], references) -> dict[str, float]:
    """Distance of one metric vector to each behaviour's reference.

    As :func:`pm_birl.experiments.behaviour_metrics.metric_distances`, over the columns
    of ``references``: each metric is divided by its spread (max - min) over the
    references, metrics that are NaN for some reference or do not vary among them are left
    out, and the distance is the root mean square of the scaled differences.

    Parameters
    ----------
    metrics : mapping of str to float
        The compared policy's metrics (at least the columns of ``references``).
    references : pandas.DataFrame
        One row per behaviour (index: its name), one column per metric; >= 2 rows.

    Returns
    -------
    dict of str to float
        Behaviour to distance; inf where a metric used is not finite in ``metrics``.

    Raises
    ------
    ParameterError
        With fewer than two references, or when no metric separates them.
    """
    return behaviour_metric_distances(metrics, references, names=list(references.columns))


#: The metrics of the distance between behaviours: every closed-loop metric but the
#: outcome ones (success and collisions are reported, and targeted, on their own).
DISTANCE_METRICS: tuple[str, ...] = tuple(
    m for m in CLOSED_LOOP_METRIC_NAMES if m not in ("success", "collisions")
)


def _stopped(runs) -> dict[str, float | None]:
    """Seconds of the safety layer's protective stops over runs: median and total."""
    sec = np.array([r.stopped_seconds for r in runs], dtype=np.float64)
    return {
        "median": json_float(np.median(sec)) if sec.size else None,
        "total": float(sec.sum()),
    }


def _summary_table(rows):
    """Median and 90% interval of each metric over runs (a runs x metrics table).

    :func:`~pm_birl.experiments.crowd_metrics.closed_loop_summary` as a
    ``pandas.DataFrame``: rows the metrics, columns ``median``, ``lower``, ``upper``,
    ``n_defined``.
    """
    from pm_birl.experiments.crowd_metrics import closed_loop_summary

    summary = closed_loop_summary(rows)
    return summary[["median", "lower", "upper", "n_defined"]].to_dataframe()


def _interval_dict(table) -> dict[str, dict[str, float | int | None]]:
    """Each metric's ``median``, ``lower``, ``upper`` (JSON floats) and ``n_defined`` (int)."""
    return {
        str(m): {k: int(v) if k == "n_defined" else json_float(v) for k, v in row.items()}
        for m, row in table.iterrows()
    }


# --- results --------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Reference:
    """Closed-loop runs of one behaviour's generating weights (its optimal policy).

    Attributes
    ----------
    behaviour : str
    weights : ndarray, shape (K,)
    runs : list of ClosedLoopRun
    metrics : pandas.DataFrame
        One row per run, one column per metric
        (:func:`~pm_birl.experiments.crowd_metrics.closed_loop_metrics`).
    """

    behaviour: str
    weights: np.ndarray
    runs: list
    metrics: Any

    @property
    def summary(self):
        """Median and 90% interval of each metric over the runs (rows: metrics)."""
        return _summary_table(self.metrics)

    @property
    def medians(self):
        """The median of each metric over the runs, a ``pandas.Series``."""
        return self.summary["median"]


@dataclass(frozen=True, eq=False)
class BehaviourOutcome:
    """One learned behaviour: demonstrations, fit, posterior draws and their closed-loop runs.

    Attributes
    ----------
    behaviour : str
    w_true : ndarray, shape (K,)
        Generating weights.
    demonstrations : Demonstrations
        The expert's closed-loop demonstrations as trajectories on the timed graph.
    demonstration_runs : list of ClosedLoopRun
        The expert's runs they came from.
    fit : TrajectoryFit
        The MAP iterations on the timed graph.
    posterior : FitResult
        The posterior draws (NUTS on the final generated set).
    diagnosis : Diagnosis
        :func:`pm_birl.diagnose` of ``w`` at its default settings ("not applicable", ``ok``
        None, for ADVI's independent draws).
    draws : ndarray, shape (n_draws, K)
        Every posterior draw of ``w`` (chains stacked).
    run_weights : ndarray, shape (n_policy_runs, K)
        The draws whose optimal policies ran closed-loop.
    runs : list of ClosedLoopRun
        Their runs, one per row of ``run_weights``.
    metrics : pandas.DataFrame
        One row per run, one column per metric.
    distances : dict of str to float
        Distance of the posterior-predictive medians to each compared behaviour's
        reference (:func:`metric_distances`).
    seconds : dict of str to float
        Wall time of the demonstrations, the MAP iterations, the posterior draws and the
        closed-loop runs.
    """

    behaviour: str
    w_true: np.ndarray
    demonstrations: Any
    demonstration_runs: list
    fit: Any
    posterior: Any
    diagnosis: Any
    draws: np.ndarray
    run_weights: np.ndarray
    runs: list
    metrics: Any
    distances: dict[str, float]
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def w_map(self) -> np.ndarray:
        """The last MAP iteration's weights, shape ``(K,)``."""
        return np.asarray(self.fit.w, dtype=np.float64)

    @property
    def w_mean(self) -> np.ndarray:
        """Posterior mean of ``w``, shape ``(K,)``."""
        return self.draws.mean(axis=0)

    @property
    def cosine(self) -> float:
        """Uncentred cosine of the posterior mean to the generating weights."""
        from pm_birl.metrics import cosine_similarity

        return float(cosine_similarity(self.w_true, self.w_mean, centre=False))

    @property
    def cosines(self) -> np.ndarray:
        """Uncentred cosine of each posterior draw to the generating weights, ``(n_draws,)``."""
        w = self.w_true / np.linalg.norm(self.w_true)
        norms = np.linalg.norm(self.draws, axis=1)
        return self.draws @ w / np.where(norms > 0, norms, np.inf)

    def weight_table(self):
        """Per-feature recovery: generating, MAP, posterior median and 90% interval.

        Returns
        -------
        pandas.DataFrame
            Rows: the features; columns ``true``, ``map``, ``median``, ``lower``,
            ``upper``, ``covered`` (the generating weight inside the interval).
        """
        import pandas as pd

        names = list(self.fit.history["feature"].values)
        rows = []
        for k in range(len(names)):
            med, lo, hi = interval(self.draws[:, k])
            t = float(self.w_true[k])
            rows.append([t, float(self.w_map[k]), med, lo, hi, bool(lo <= t <= hi)])
        return pd.DataFrame(
            rows, index=names, columns=["true", "map", "median", "lower", "upper", "covered"]
        )

    @property
    def summary(self):
        """Posterior predictive of each metric: median and 90% interval (rows: metrics)."""
        return _summary_table(self.metrics)

    @property
    def success_rate(self) -> float:
        """Fraction of closed-loop runs that reached the goal without a collision."""
        return float(self.metrics["success"].mean())

    @property
    def collisions(self) -> np.ndarray:
        """Collisions per closed-loop run, shape ``(n_policy_runs,)``."""
        return np.array([r.collisions for r in self.runs], dtype=np.int64)

    @property
    def closest(self) -> str | None:
        """The compared behaviour whose reference is nearest (None if all are infinite)."""
        best = min(self.distances, key=self.distances.__getitem__)
        return best if math.isfinite(self.distances[best]) else None

    @property
    def matched(self) -> bool:
        """The own behaviour's reference is strictly the nearest."""
        own = self.distances[self.behaviour]
        others = [d for b, d in self.distances.items() if b != self.behaviour]
        return bool(math.isfinite(own) and all(own < d for d in others))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready figures (NaN and inf become None)."""
        weights = self.weight_table()
        cos = interval(self.cosines)
        return {
            "success_rate": json_float(self.success_rate),
            "n_runs": len(self.runs),
            "collisions": {
                "total": int(self.collisions.sum()),
                "runs_with_collision": int((self.collisions > 0).sum()),
            },
            "timed_out": int(sum(r.timed_out for r in self.runs)),
            "stopped_seconds": _stopped(self.runs),
            "metrics": _interval_dict(self.summary),
            "weights": {
                str(f): {k: (bool(v) if k == "covered" else json_float(v)) for k, v in r.items()}
                for f, r in weights.iterrows()
            },
            "cosine": {
                "posterior_mean": json_float(self.cosine),
                "median": json_float(cos[0]),
                "lower": json_float(cos[1]),
                "upper": json_float(cos[2]),
            },
            "distances": {b: json_float(d) for b, d in self.distances.items()},
            "closest": self.closest,
            "matched": self.matched,
            "diagnosis": self.diagnosis.to_dict(),
            "seconds": {k: json_float(v) for k, v in self.seconds.items()},
        }


@dataclass(frozen=True, eq=False)
class AirportResult:
    """What :func:`run_airport_experiment` returns.

    Attributes
    ----------
    experiment : AirportExperiment
    graph : NavigationGraph
        The controller graph (``graph.scene`` is the moving scene).
    timed : TimedGraph
        The time-expanded graph every fit and run uses.
    references : dict of str to Reference
        The closed-loop reference of each behaviour of :data:`COMPARED`.
    outcomes : dict of str to BehaviourOutcome
        One per learned behaviour, in the order of ``experiment.behaviours``.
    build_seconds, reference_seconds, seconds : float
        Wall time of the graphs, of the references and of the whole run.
    """

    experiment: AirportExperiment
    graph: Any
    timed: Any
    references: dict[str, Reference]
    outcomes: dict[str, BehaviourOutcome]
    build_seconds: float
    reference_seconds: float
    seconds: float

    @property
    def scene(self):
        """The moving scene."""
        return self.graph.scene

    def reference_table(self):
        """The median of each metric of each behaviour's reference (rows: behaviours)."""
        import pandas as pd

        return pd.DataFrame({b: r.medians for b, r in self.references.items()}).T

    def metrics_table(self):
        """Posterior-predictive median and 90% interval of every metric of every behaviour.

        Returns
        -------
        pandas.DataFrame
            Index ``(behaviour, metric)``, columns ``median``, ``lower``, ``upper``,
            ``n_defined`` and the reference's median as ``expert``.
        """
        import pandas as pd

        parts = {}
        for b, o in self.outcomes.items():
            t = o.summary.copy()
            t["expert"] = self.references[b].medians.reindex(t.index)
            parts[b] = t
        return pd.concat(parts, names=["behaviour", "metric"])

    @property
    def diagnoses_ok(self) -> bool | None:
        """Every behaviour's posterior passed :func:`pm_birl.diagnose` (None: not
        applicable, ADVI's draws)."""
        oks = [o.diagnosis.ok for o in self.outcomes.values()]
        return None if any(ok is None for ok in oks) else all(bool(ok) for ok in oks)

    def to_dict(self) -> dict[str, Any]:
        """The closed-loop figures, JSON-ready (NaN and inf become None).

        Keys: ``experiment``; ``graph`` (vertices, edges, slices, timed states);
        ``references`` (per compared behaviour: success rate and each metric's median
        and 90% interval over its runs); ``behaviours`` (per learned behaviour:
        :meth:`BehaviourOutcome.to_dict` -- success rate, collisions, each metric's
        posterior-predictive median and 90% interval, the per-feature weight recovery
        with intervals, the cosines, the distances, ``matched`` and the diagnosis);
        ``matched`` (how many matched), ``diagnoses_ok`` and the seconds.
        """
        refs = {
            b: {
                "success_rate": json_float(ref.metrics["success"].mean()),
                "n_runs": len(ref.runs),
                "collisions": int(sum(r.collisions for r in ref.runs)),
                "timed_out": int(sum(r.timed_out for r in ref.runs)),
                "stopped_seconds": _stopped(ref.runs),
                "weights": [float(x) for x in ref.weights],
                "metrics": _interval_dict(ref.summary),
            }
            for b, ref in self.references.items()
        }
        return {
            "experiment": self.experiment.to_dict(),
            "feature_names": list(self.timed.world.feature_names),
            "graph": {
                "n_vertices": int(self.graph.n_states),
                "n_edges": int(self.graph.n_edges),
                "n_slices": int(self.timed.n_states // self.timed.n_vertices),
                "n_timed_states": int(self.timed.world.n_states),
            },
            "references": refs,
            "behaviours": {b: o.to_dict() for b, o in self.outcomes.items()},
            "matched": int(sum(o.matched for o in self.outcomes.values())),
            "diagnoses_ok": self.diagnoses_ok,
            "build_seconds": json_float(self.build_seconds),
            "reference_seconds": json_float(self.reference_seconds),
            "seconds": json_float(self.seconds),
        }

    def plot(self, path: str | PathLike[str]) -> Path:
        """Write the normativeness-against-functionality figure as a PNG
        (:func:`plot_normativeness`).

        Parameters
        ----------
        path : str or path-like
            Where the PNG goes (its folder must exist).

        Returns
        -------
        pathlib.Path
        """
        return write_png(path, lambda: plot_normativeness(self), dpi=110, bbox_inches="tight")


# --- the figure -------------------------------------------------------------------------------
#: The figure's axes: functionality (y) against two normativeness metrics (x).
FUNCTIONALITY = "time_to_goal"
NORMATIVENESS: tuple[str, ...] = ("personal_time", "group_crossings")
_AXIS_LABELS = {
    "time_to_goal": "time to goal (s)",
    "personal_time": "time with someone in the personal zone, < 1.2 m (s)",
    "group_crossings": "crossings of a link between people together",
}


def plot_normativeness(result: AirportResult, *, axes=None):
    """Time to goal against intrusions and group crossings, per behaviour, with intervals.

    One panel per metric of :data:`NORMATIVENESS` (x) against :data:`FUNCTIONALITY` (y):
    each learned behaviour's posterior-predictive median (filled marker) with its 90%
    intervals as bars on both axes, and each compared behaviour's reference median
    (hollow marker, contrasts included).

    Parameters
    ----------
    result : AirportResult
    axes : sequence of matplotlib Axes, optional
        One per metric of :data:`NORMATIVENESS`; a new figure by default.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    if not isinstance(result, AirportResult):
        raise ParameterError(f"`result` must be an AirportResult, got {type(result).__name__}")
    if axes is None:
        fig, axes = plt.subplots(1, len(NORMATIVENESS), figsize=(5.5 * len(NORMATIVENESS), 4.5))
    else:
        fig = axes[0].figure
    colours = {b: f"C{i}" for i, b in enumerate(COMPARED)}
    for ax, xm in zip(np.atleast_1d(axes), NORMATIVENESS, strict=True):
        for b, o in result.outcomes.items():
            s = o.summary
            x, y = s.loc[xm], s.loc[FUNCTIONALITY]
            ax.errorbar(
                x["median"], y["median"],
                xerr=[[x["median"] - x["lower"]], [x["upper"] - x["median"]]],
                yerr=[[y["median"] - y["lower"]], [y["upper"] - y["median"]]],
                fmt="o", color=colours[b], capsize=3, label=f"{b} (learned)",
            )  # fmt: skip
        for b, ref in result.references.items():
            m = ref.medians
            ax.plot(m[xm], m[FUNCTIONALITY], "s", mfc="none", color=colours[b], ms=9,
                    label=f"{b} (expert)")  # fmt: skip
        ax.set_xlabel(_AXIS_LABELS.get(xm, xm.replace("_", " ")))
        ax.set_ylabel(_AXIS_LABELS[FUNCTIONALITY])
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[-1].legend(fontsize=7, loc="best")
    exp = result.experiment
    fig.suptitle(
        f"busy airport (seed {exp.seed}): normativeness against functionality, medians and "
        "90% intervals of closed-loop runs",
        fontsize=9,
    )
    return fig


def plot_frames(
    result: AirportResult, behaviour: str, *, n_frames: int = 4, run: int = 0, axes=None
):
    """A frame strip of one closed-loop run of a learned behaviour.

    ``n_frames`` instants evenly spaced over the run: the people where they were (flow
    members, walkers and the rest as the run recorded them, related people joined), the
    robot's trail so far and its pose, the flow lane and the goal.

    Parameters
    ----------
    result : AirportResult
    behaviour : str
        One of ``result.outcomes``.
    n_frames : int, default 4
        Frames, >= 1.
    run : int, default 0
        Which run of the posterior draws' policies (``outcomes[behaviour].runs``).
    axes : sequence of matplotlib Axes, optional
        ``n_frames`` of them; a new figure by default.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle as CirclePatch
    from matplotlib.patches import Rectangle as RectanglePatch

    if not isinstance(result, AirportResult):
        raise ParameterError(f"`result` must be an AirportResult, got {type(result).__name__}")
    if behaviour not in result.outcomes:
        raise ParameterError(
            f"`behaviour` must be one of {list(result.outcomes)}, got {behaviour!r}"
        )
    runs = result.outcomes[behaviour].runs
    if not (isinstance(run, int) and 0 <= run < len(runs)):
        raise ParameterError(f"`run` must be an int in [0, {len(runs) - 1}], got {run!r}")
    if not (isinstance(n_frames, int) and n_frames >= 1):
        raise ParameterError(f"`n_frames` must be an int >= 1, got {n_frames!r}")
    r = runs[run]
    scene = result.scene
    if axes is None:
        fig, axes = plt.subplots(1, n_frames, figsize=(3.2 * n_frames, 3.4))
    axes = np.atleast_1d(axes)
    fig = axes[0].figure
    ks = np.linspace(0, len(r.times) - 1, n_frames).round().astype(int)
    flow_members = {int(i) for f in scene.flows for i in f.members}
    for ax, k in zip(axes, ks, strict=True):
        for f in scene.flows:
            x0, y0, x1, y1 = f.region.bounds
            ax.add_patch(RectanglePatch((x0, y0), x1 - x0, y1 - y0, color="C0", alpha=0.08))
        for ob in scene.obstacles:
            if hasattr(ob, "radius"):
                ax.add_patch(CirclePatch(ob.center, ob.radius, color="0.5"))
        ax.add_patch(CirclePatch(scene.goal, scene.goal_radius, color="C2", alpha=0.4))
        xy = r.people[k]
        for a, b in scene.relations:
            ax.plot(xy[[a, b], 0], xy[[a, b], 1], "--", color="C4", lw=0.8)
        colours = ["C0" if i in flow_members else "C4" for i in range(len(xy))]
        ax.scatter(xy[:, 0], xy[:, 1], s=14, c=colours, zorder=3)
        ax.plot(r.poses[: k + 1, 0], r.poses[: k + 1, 1], "-", color="C3", lw=1.5)
        x, y, th = r.poses[k]
        ax.quiver(x, y, np.cos(th), np.sin(th), color="C3", scale=12, zorder=4)
        ax.set_xlim(0, scene.area[0])
        ax.set_ylim(0, scene.area[1])
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"t = {r.times[k] - r.times[0]:.1f} s", fontsize=8)
    end = "reached" if r.reached else ("timed out" if r.timed_out else "stopped")
    fig.suptitle(
        f"{behaviour}: a closed-loop run of a posterior draw's policy ({end}, "
        f"{r.collisions} collisions)",
        fontsize=9,
    )
    return fig


# --- running --------------------------------------------------------------------------------
def _prior(exp: AirportExperiment, n_features: int):
    import pymc as pm

    return pm.Truncated.dist(pm.Normal.dist(0.0, exp.prior_scale), upper=0.0, shape=n_features)


#: ADVI's learning rate (Adam), started at the last MAP iteration: the mean-field fit then
#: only has to find the spread (PyMC's default, adagrad at 1e-3 from the prior's centre,
#: had not left the centre after 5000 steps: every weight's median -0.25).
ADVI_LEARNING_RATE = 0.02


def _advi_start(exp: AirportExperiment, fit) -> dict[str, Any]:
    """ADVI's start (the last MAP, unconstrained) and optimiser; nothing for NUTS."""
    if exp.posterior_method != "advi":
        return {}
    import pymc as pm

    model = fit.model
    rv = model["w"]
    value = model.rvs_to_values[rv]
    transform = model.rvs_to_transforms.get(rv)
    w = np.asarray(fit.w, dtype=np.float64)
    w = np.minimum(w, -1e-6)  # inside the cost prior's support
    x = w if transform is None else transform.forward(w, *rv.owner.inputs).eval()
    return {
        "start": {value.name: np.asarray(x, dtype=np.float64)},
        "obj_optimizer": pm.adam(learning_rate=ADVI_LEARNING_RATE),
    }


def _closed_loop_runs(timed, weights, n, *, rng, exp: AirportExperiment):
    """``n`` closed-loop runs of the optimal policy of ``weights`` and their metrics."""

    from pm_birl.experiments.closed_loop import make_replanner, run_closed_loop

    W = np.atleast_2d(np.asarray(weights, dtype=np.float64))
    # one replanner per distinct weight vector: its values after the window are cached
    safety = {"safety": exp.safety, "safety_margin": exp.safety_margin}
    planners = [make_replanner(timed, w, **safety) for w in W]
    runs = [
        run_closed_loop(
            timed, W[i % len(W)], rng=rng, max_time=exp.max_time,
            replanner=planners[i % len(planners)], **safety,
        )
        for i in range(n)
    ]  # fmt: skip
    return runs, _run_metrics(timed.scene, runs)


def _run_metrics(scene, runs):
    """The closed-loop metrics of runs, one row per run."""
    import pandas as pd

    from pm_birl.experiments.crowd_metrics import closed_loop_metrics

    rows = [
        dict(
            closed_loop_metrics(
                scene, r.times, r.poses, r.people, r.people_velocities,
                reached=r.reached, collisions=r.collisions,
            )
        )
        for r in runs
    ]  # fmt: skip
    return pd.DataFrame(rows, columns=list(CLOSED_LOOP_METRIC_NAMES), dtype=np.float64)


def run_airport_experiment(
    exp: AirportExperiment, *, progressbar: bool | None = None
) -> AirportResult:
    """Build the airport and its graphs, then learn and run each behaviour (module notes).

    Parameters
    ----------
    exp : AirportExperiment
    progressbar : bool or None, default None
        A progress bar over the steps (the graphs, the references, and per behaviour the
        demonstrations, the MAP iterations, the posterior draws and the closed-loop runs):
        None shows it in a terminal or a notebook only, True wherever the output goes,
        False never.

    Returns
    -------
    AirportResult

    Raises
    ------
    ParameterError
        If ``exp`` is not an :class:`AirportExperiment`, or ``progressbar`` is not True,
        False or None.
    WorldError
        If the graph builder cannot reach the goal.
    """
    if not isinstance(exp, AirportExperiment):
        raise ParameterError(f"`exp` must be an AirportExperiment, got {type(exp).__name__}")
    shown = resolve(progressbar)
    steps = 2 + 4 * len(exp.behaviours)
    with progress_bar("busy airport", total=steps, progressbar=shown) as bar:
        return _run(exp, bar, shown)


def _run(exp: AirportExperiment, bar, shown: bool) -> AirportResult:
    from pm_birl.diagnostics import diagnose
    from pm_birl.experiments.behaviours import airport_weights
    from pm_birl.experiments.closed_loop import closed_loop_demonstrations
    from pm_birl.fitting.fit import fit as fit_model
    from pm_birl.fitting.trajectory import fit_trajectory_birl

    t0 = time.perf_counter()
    bar.update(info="controller graph")
    nav, timed, (s_ref, *s_behaviours) = _build(exp, shown)
    names = tuple(timed.world.feature_names)
    build_seconds = time.perf_counter() - t0
    bar.advance(info="closed-loop references")

    t1 = time.perf_counter()
    weights = {b: airport_weights(b, names, time_cost=exp.time_cost) for b in COMPARED}
    references = _references(exp, timed, s_ref)
    reference_seconds = time.perf_counter() - t1
    bar.advance()
    ref_table = _reference_medians(references)

    outcomes = {}
    for b in exp.behaviours:
        s_demo, s_fit, s_post, s_runs = s_behaviours[AIRPORT_BEHAVIOURS.index(b)].spawn(4)
        seconds = {}
        t = time.perf_counter()
        bar.update(info=f"{b}: demonstrations")
        demos, demo_runs = closed_loop_demonstrations(
            timed, weights[b], exp.n_demonstrations, rng=np.random.default_rng(s_demo),
            rationality=exp.expert_beta, max_time=exp.max_time, return_runs=True,
            safety=exp.safety, safety_margin=exp.safety_margin,
        )  # fmt: skip
        seconds["demonstrations"] = time.perf_counter() - t
        bar.advance(info=f"{b}: MAP iterations")
        t = time.perf_counter()
        fit = fit_trajectory_birl(
            timed.world, demos, prior=_prior(exp, len(names)),
            random_seed=np.random.default_rng(s_fit), progressbar=shown, **exp.fit_kwargs(),
        )  # fmt: skip
        seconds["map"] = time.perf_counter() - t
        bar.advance(info=f"{b}: posterior draws")
        t = time.perf_counter()
        post = fit_model(
            fit.model, method=exp.posterior_method,
            random_seed=int(np.random.default_rng(s_post).integers(2**31 - 1)),
            progressbar=False, log_likelihood=False, **exp.sampler_kwargs(),
            **_advi_start(exp, fit),
        )  # fmt: skip
        seconds["posterior"] = time.perf_counter() - t
        diagnosis = diagnose(post, var_names="w")
        w = post.idata["posterior"]["w"].stack(sample=("chain", "draw"))
        draws = np.asarray(w.transpose("sample", ...).values, dtype=np.float64)
        pick = np.linspace(0, len(draws) - 1, exp.n_policy_runs).round().astype(np.int64)
        if exp.posterior_method == "advi":  # a progress bar of ADVI's own is not shown
            logger.info("%s: ADVI %d steps, %d draws", b, *exp.sampler_kwargs().values())
        bar.advance(info=f"{b}: closed-loop runs")
        t = time.perf_counter()
        runs, table = _closed_loop_runs(
            timed, draws[pick], exp.n_policy_runs, rng=np.random.default_rng(s_runs), exp=exp
        )
        seconds["closed_loop"] = time.perf_counter() - t
        medians = _summary_table(table)["median"]
        distances = metric_distances(medians, ref_table[list(DISTANCE_METRICS)])
        outcomes[b] = BehaviourOutcome(
            behaviour=b, w_true=weights[b], demonstrations=demos, demonstration_runs=demo_runs,
            fit=fit, posterior=post,
            diagnosis=diagnosis, draws=draws, run_weights=draws[pick], runs=runs,
            metrics=table, distances=distances, seconds=seconds,
        )  # fmt: skip
        bar.advance(info="")
        o = outcomes[b]
        logger.info(
            "airport %s (seed %d): cosine %.3f, success %.2f, closest %s, diagnosis %s",
            b, exp.seed, o.cosine, o.success_rate, o.closest, diagnosis.ok,
        )  # fmt: skip
    return AirportResult(
        experiment=exp,
        graph=nav,
        timed=timed,
        references=references,
        outcomes=outcomes,
        build_seconds=build_seconds,
        reference_seconds=reference_seconds,
        seconds=time.perf_counter() - t0,
    )


def _build(exp: AirportExperiment, shown: bool):
    """The scene's navigation and timed graphs, and the streams of the references and of
    each behaviour of :data:`AIRPORT_BEHAVIOURS` (module notes)."""
    from pm_birl.experiments.behaviours import airport_scene
    from pm_birl.worlds.navigation.builder import build_navigation_graph
    from pm_birl.worlds.navigation.timed import build_timed_graph

    s_scene, s_graph, *streams = np.random.SeedSequence(exp.seed).spawn(
        3 + len(AIRPORT_BEHAVIOURS)
    )
    scene = airport_scene(rng=np.random.default_rng(s_scene), **exp.scene_kwargs())
    nav = build_navigation_graph(
        scene, rng=np.random.default_rng(s_graph), progressbar=shown, **exp.graph_kwargs()
    )
    timed = build_timed_graph(nav, slice=exp.slice, n_slices=exp.n_slices)
    return nav, timed, streams


def _references(exp: AirportExperiment, timed, stream) -> dict[str, Reference]:
    from pm_birl.experiments.behaviours import airport_weights

    names = tuple(timed.world.feature_names)
    references = {}
    for b, s in zip(COMPARED, stream.spawn(len(COMPARED)), strict=True):
        w = airport_weights(b, names, time_cost=exp.time_cost)
        runs, table = _closed_loop_runs(
            timed, w, exp.n_expert_runs, rng=np.random.default_rng(s), exp=exp
        )
        references[b] = Reference(b, w, runs, table)
    return references


def airport_references(exp: AirportExperiment) -> tuple[Any, dict[str, Reference]]:
    """The timed graph and the closed-loop references of :func:`run_airport_experiment`
    alone (the same seeds, so the same runs), without learning anything.

    Parameters
    ----------
    exp : AirportExperiment

    Returns
    -------
    timed : TimedGraph
    references : dict of str to Reference
        One per behaviour of :data:`COMPARED`.

    Raises
    ------
    ParameterError
        If ``exp`` is not an :class:`AirportExperiment`.
    """
    if not isinstance(exp, AirportExperiment):
        raise ParameterError(f"`exp` must be an AirportExperiment, got {type(exp).__name__}")
    _, timed, (s_ref, *_) = _build(exp, False)
    return timed, _references(exp, timed, s_ref)


def _reference_medians(references: Mapping[str, Reference]):
    import pandas as pd

    return pd.DataFrame({b: r.medians for b, r in references.items()}).T


# --- model cards ------------------------------------------------------------------------
def experiment_from_tables(tables: Mapping[str, Any], *, source: str) -> AirportExperiment:
    """Turn a parsed airport card (TOML tables) into an :class:`AirportExperiment`.

    The tables and keys (:data:`CARD_TABLES`; a key left out takes the field's default):
    ``[world]`` ``kind = "airport"`` (required), ``seed``, ``max_vertices``,
    ``n_initial``, ``max_rounds``, ``connection_radius``, ``discount``, ``slice``,
    ``n_slices``; ``[scene]`` ``n_people``, ``n_groups``, ``n_singles``, ``n_flow``, ``n_walkers``;
    ``[behaviour]`` ``names`` (the field ``behaviours``), ``time_cost``;
    ``[demonstrations]`` ``n_demonstrations``, ``expert`` (``"boltzmann"`` or
    ``"optimal"``, which must not come with ``expert_beta``), ``expert_beta``;
    ``[model]`` ``likelihood = "trajectory"`` (required), ``beta``, ``prior_scale``;
    ``[fit]`` ``iterations``, ``n_uniform``, ``jacobian``; ``[posterior]`` ``method``,
    ``draws``, ``tune``, ``chains``; ``[closed_loop]`` ``n_expert_runs``,
    ``n_policy_runs``, ``max_time``, ``safety``, ``safety_margin``; ``[output]`` ``png``.

    Parameters
    ----------
    tables : mapping
        The parsed TOML (``tomllib.load``).
    source : str
        The card's file name, for messages.

    Returns
    -------
    AirportExperiment

    Raises
    ------
    CardError
        For an unknown table or key, a missing required key, or a bad value, naming the
        file, ``table.key``, the value and what is allowed.
    """
    return AirportExperiment.from_tables(tables, source=source)
