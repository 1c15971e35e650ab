"""Learning a navigation behaviour with the trajectory-sample likelihood, as one experiment.

:class:`NavigationExperiment` holds every setting: the behaviour, the scene preset, the
seed, the controller-graph settings, the expert, the likelihood, the prior and the fit.
:func:`run_navigation_experiment`

1. builds the static scene (:func:`~pm_birl.experiments.behaviours.behaviour_scene`)
   and its controller graph (:func:`~pm_birl.worlds.navigation.builder.build_navigation_graph`);
2. rolls out ``n_demonstrations`` expert trajectories with the generating weights
   (:func:`~pm_birl.experiments.behaviours.behaviour_weights`, the paper's costs
   plus a time cost);
3. fits the weights with :func:`~pm_birl.fitting.trajectory.fit_trajectory_birl`;
4. scores the result: the uncentred cosine of the learned to the generating weights
   (navigation features are not one-hot, so their mean is identified) and the behaviour
   metrics of the learned policy against those of the expert of *every* behaviour the
   scene supports, each expert planned on the same graph
   (:func:`~pm_birl.experiments.behaviours.metric_distances`).

Randomness: ``numpy.random.SeedSequence(seed).spawn(4)`` gives the streams of the scene's
people, the graph builder, the demonstrations and the fit.

The prior ``"cost"`` (the default) is ``w_k = -c_k`` with ``c_k ~ HalfNormal(prior_scale)``
(a normal truncated above at 0): every navigation feature is a non-negative disturbance
or duration, and every behaviour of the paper weighs them as costs. With a prior that
allows positive weights, a weight on ``goal_deviation`` or ``time`` can turn positive and
the learned policy then circles instead of reaching the goal (see ``docs/behaviours.md``).
The MAP of the cost prior can sit on ``w_k = 0``; ``map_jacobian="best"`` (the default)
also fits the mode in the unconstrained space (with the Jacobian, interior) and keeps the
fit whose learned policy reaches the goal and agrees more with the expert.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping
from typing import Annotated, Any, ClassVar

import numpy as np
from pydantic import Field, Strict, field_validator, model_validator

from pm_birl._progress import progress_bar, resolve
from pm_birl.errors import ParameterError
from pm_birl.experiments.behaviours import (
    BEHAVIOURS,
    DEFAULT_TIME_COST,
    METRIC_NAMES,
    SCENES,
    behaviour_scene,
    behaviour_weights,
    behaviours_for,
    demonstration_paths,
    expert_demonstrations,
    metric_distances,
    metrics_table,
    path_metrics,
    policy_metrics,
)
from pm_birl.experiments.results import NavigationResult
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
from pm_birl.worlds.navigation.features import FEATURE_NAMES

__all__ = [
    "PRIORS",
    "FIT_METHODS",
    "SCENE_FEATURES",
    "NavigationExperiment",
    "NavigationResult",
    "run_navigation_experiment",
    "experiment_from_tables",
    "CARD_TABLES",
]

logger = logging.getLogger(__name__)

#: Priors of the weights: ``"cost"`` (w <= 0, half-normal costs) or a pm_birl prior.
PRIORS: tuple[str, ...] = ("cost", "normal", "laplace", "uniform")
#: Fit methods of each iteration of :func:`~pm_birl.fitting.trajectory.fit_trajectory_birl`.
FIT_METHODS: tuple[str, ...] = ("map", "nuts", "advi", "policy_walk")
#: When the MAP includes the prior's log-Jacobian (``NavigationExperiment.map_jacobian``).
MAP_JACOBIAN: tuple[str, ...] = ("best", "if_looping", "never", "always")
#: The features of each scene preset (``presets.lobby``, ``corridor``, ``airport``, ``street``).
SCENE_FEATURES: dict[str, tuple[str, ...]] = {
    "lobby": ("relation", "social", "goal_deviation", "time"),
    "corridor": ("density", "flow_heading", "goal_distance", "time"),
    "airport": FEATURE_NAMES,
    "street": ("social", "slipstream", "goal_deviation", "time"),
}

#: Card tables and keys -> the fields they set (a tuple: the values of a key that
#: selects a kind; None: read by :mod:`pm_birl.experiments.cards`).
CARD_TABLES: dict[str, dict[str, CardKey]] = {
    "world": {"kind": ("navigation",)}
    | same_names("scene", "seed", "crossing_pair", "max_vertices", "n_initial", "max_rounds")
    | same_names("connection_radius", "discount"),
    "behaviour": {"name": "behaviour", "time_cost": "time_cost"},
    "demonstrations": same_names("n_demonstrations")
    | {"expert": ("boltzmann", "optimal")}
    | same_names("expert_beta", "horizon"),
    "model": {"likelihood": ("trajectory",)} | same_names("beta", "prior", "prior_scale"),
    "fit": same_names("method", "iterations", "n_uniform", "map_jacobian"),
    # where the picture goes: read (and checked) by pm_birl.experiments.cards.read_card
    "output": {"png": None},
}


# --- the experiment ------------------------------------------------------------------------
class NavigationExperiment(ExpertCardConfig):
    """Every setting of a navigation-behaviour experiment, validated on construction.

    Parameters
    ----------
    behaviour : str, default "polite"
        The demonstrated behaviour, one of
        :data:`~pm_birl.experiments.behaviours.BEHAVIOURS`; it must weigh only
        features of the scene (``polite``, ``sociable``, ``rude`` on the lobby; ``merge``,
        ``no_merge`` on the corridor; the paper's five on the airport; ``slipstream``,
        ``direct`` on the street).
    scene : {"lobby", "corridor", "airport", "street"}, default "lobby"
        The static scene preset (:func:`~pm_birl.experiments.behaviours.behaviour_scene`).
    seed : int, default 0
        The one seed (see the module notes), >= 0.
    crossing_pair : bool, optional
        The lobby's related pair across the straight line to the goal; None (default) is
        True on the lobby and False elsewhere; True is only allowed on the lobby.
    max_vertices : int, default 150
        Graph builder: most vertices, in ``[3, 300]``.
    n_initial : int, default 80
        Graph builder: uniform initial samples of the free space.
    max_rounds : int, default 200
        Graph builder: most refinement rounds.
    connection_radius : float, default 1.8
        Graph builder: candidate controllers join vertices closer than this (m).
    discount : float, default 0.99
        Discount of the graph's MDP, in ``[0, 1)``.
    n_demonstrations : int, default 10
        Expert rollouts from the start vertex, >= 1.
    expert_beta : float or None, default 5.0
        Rationality of the Boltzmann expert, ``pi(a | s) ∝ exp(expert_beta Q*(s, a))``;
        None for the optimal expert (the only noise is then the controllers' failures).
    horizon : int, default 100
        Most controllers per expert rollout.
    time_cost : float, default 0.1
        Cost per second added to the paper's weights on the ``time`` feature.
    beta : float, default 0.3
        Rationality of the trajectory-sample likelihood. ``zeta`` sums ``Q*`` over a whole
        trajectory, so its differences are large; 0.3 recovered the lobby and corridor
        behaviours better than 1.0 (``docs/behaviours.md``).
    prior : {"cost", "normal", "laplace", "uniform"}, default "cost"
        Prior of the weights: ``"cost"`` is ``w = -c``, ``c ~ HalfNormal(prior_scale)``
        (see the module notes); the others are :func:`pm_birl.priors.weight_prior`'s.
    prior_scale : float, default 2.0
        Scale of the prior.
    iterations : int, default 10
        Fits of the iterative trajectory BIRL (one new generated trajectory per fit).
    method : {"map", "nuts", "advi", "policy_walk"}, default "map"
        How each iteration fits.
    n_uniform : int, default 5
        Trajectories of the uniform random policy generated before the first fit.
    map_jacobian : {"best", "if_looping", "never", "always"}, default "best"
        With ``method="map"``: whether the MAP includes the log-Jacobian of the prior's
        transform (``fit_trajectory_birl(jacobian=True)``, the mode in the unconstrained
        space, interior for the ``"cost"`` prior). ``"best"`` fits both ways from the same
        seed and keeps the fit whose learned policy reaches the goal, then the one whose
        greedy policy agrees with more expert actions (``expert_agreement``, ties to the
        fit without the Jacobian); ``"if_looping"`` refits with the Jacobian only when the
        learned policy never reaches the goal. ``"always"`` pulls zero costs (rude's
        social weights) off 0; ``"never"`` leaves time costs on 0, where looping ties
        arriving (``docs/behaviours.md``). Ignored by the other methods.

    Raises
    ------
    ParameterError
        Naming the field, the value and the expected form.
    """

    behaviour: choice(BEHAVIOURS) = "polite"
    scene: choice(SCENES) = "lobby"
    seed: integer(0) = 0
    crossing_pair: optional(
        Annotated[bool, Strict(), Expect("a bool (True on the lobby only)")],
        "True on the lobby, False elsewhere",
    ) = Field(None, validate_default=True)
    max_vertices: integer(3, 300) = 150
    n_initial: integer(0) = 80
    max_rounds: integer(0) = 200
    connection_radius: POSITIVE = 1.8
    discount: UNIT = 0.99
    n_demonstrations: integer(1) = 10
    expert_beta: optional(POSITIVE, "the optimal expert") = 5.0
    horizon: integer(1) = 100
    time_cost: NON_NEGATIVE = DEFAULT_TIME_COST
    beta: POSITIVE = 0.3
    prior: choice(PRIORS) = "cost"
    prior_scale: POSITIVE = 2.0
    iterations: integer(1) = 10
    method: choice(FIT_METHODS) = "map"
    n_uniform: integer(1) = 5
    map_jacobian: choice(MAP_JACOBIAN) = "best"

    card_tables: ClassVar[dict[str, dict[str, CardKey]]] = CARD_TABLES
    card_required: ClassVar[tuple[tuple[str, str], ...]] = (
        ("world", "kind"),
        ("model", "likelihood"),
    )

    @field_validator("crossing_pair")
    @classmethod
    def _crossing_pair_default(cls, value, info):
        """None is True on the lobby and False elsewhere."""
        return info.data.get("scene") == "lobby" if value is None else value

    @model_validator(mode="after")
    def _consistent(self) -> NavigationExperiment:
        """Checks between fields (raise ParameterError, never a pydantic error)."""
        if self.crossing_pair and self.scene != "lobby":
            raise ParameterError(
                f"NavigationExperiment `crossing_pair` = True needs scene 'lobby', got scene "
                f"{self.scene!r}; expected None or False"
            )
        allowed = behaviours_for(SCENE_FEATURES[self.scene])
        if self.behaviour not in allowed:
            raise ParameterError(
                f"NavigationExperiment `behaviour` = {self.behaviour!r} weighs features the "
                f"scene {self.scene!r} lacks (it has {SCENE_FEATURES[self.scene]}); expected "
                f"one of {list(allowed)}"
            )
        return self

    @property
    def feature_names(self) -> tuple[str, ...]:
        """The scene's features ``K``."""
        return SCENE_FEATURES[self.scene]

    @property
    def compared_behaviours(self) -> tuple[str, ...]:
        """The behaviours whose experts the learned policy is compared with."""
        return behaviours_for(self.feature_names)

    @property
    def generating_weights(self) -> np.ndarray:
        """The expert's weights, shape ``(K,)``."""
        return behaviour_weights(self.behaviour, self.feature_names, time_cost=self.time_cost)

    def graph_kwargs(self) -> dict[str, Any]:
        """Keywords of :func:`~pm_birl.worlds.navigation.builder.build_navigation_graph`."""
        return {
            "max_vertices": self.max_vertices,
            "n_initial": self.n_initial,
            "max_rounds": self.max_rounds,
            "connection_radius": self.connection_radius,
            "discount": self.discount,
        }

    def expert_kwargs(self) -> dict[str, Any]:
        """Keywords of :func:`~pm_birl.experiments.behaviours.expert_demonstrations`."""
        return {
            "n_demonstrations": self.n_demonstrations,
            "rationality": self.expert_beta,
            "horizon": self.horizon,
        }

    def fit_kwargs(self) -> dict[str, Any]:
        """Keywords of :func:`~pm_birl.fitting.trajectory.fit_trajectory_birl` but the prior
        (a distribution for ``"cost"``), the Jacobian choice and the seed."""
        return {
            "iterations": self.iterations,
            "method": self.method,
            "n_initial": self.n_uniform,
            "beta": self.beta,
            "prior_scale": self.prior_scale,
        }

    def to_dict(self) -> dict[str, Any]:
        """Every field, JSON-ready; ``NavigationExperiment(**d)`` rebuilds it."""
        return self.settings()


# --- running ---------------------------------------------------------------------------
def _prior(exp: NavigationExperiment):
    if exp.prior != "cost":
        return exp.prior
    import pymc as pm

    K = len(exp.feature_names)
    return pm.Truncated.dist(pm.Normal.dist(0.0, exp.prior_scale), upper=0.0, shape=K)


def _score(run) -> tuple[bool, float]:
    """Rank two fits: a learned policy that reaches the goal, then expert agreement."""
    fit, _, _, path = run
    return path is not None, float(fit.history["expert_agreement"].values[-1])


def run_navigation_experiment(
    exp: NavigationExperiment, *, progressbar: bool | None = None
) -> NavigationResult:
    """Build the scene and graph, demonstrate, fit and score (see the module notes).

    Parameters
    ----------
    exp : NavigationExperiment
    progressbar : bool or None, default None
        A progress bar over the steps (the graph, the demonstrations, each fit, the
        scoring), with the graph's and each fit's own bars inside it
        (:mod:`pm_birl._progress`): None shows them in a terminal or a notebook only, True
        wherever the output goes, False never.

    Returns
    -------
    NavigationResult

    Raises
    ------
    ParameterError
        If ``exp`` is not a :class:`NavigationExperiment`, or ``progressbar`` is not True,
        False or None.
    WorldError
        If the graph builder cannot reach the goal.
    """
    if not isinstance(exp, NavigationExperiment):
        raise ParameterError(f"`exp` must be a NavigationExperiment, got {type(exp).__name__}")
    shown = resolve(progressbar)
    # steps: the graph, the demonstrations, each fit (two with map_jacobian="best"; a
    # refit with "if_looping" adds one), the scoring
    steps = 4 + int(exp.method == "map" and exp.map_jacobian == "best")
    label = f"{exp.behaviour} on the {exp.scene}"
    with progress_bar(label, total=steps, progressbar=shown) as bar:
        return _run(exp, bar, shown)


def _run(exp: NavigationExperiment, bar, shown: bool) -> NavigationResult:
    from pm_birl.fitting.trajectory import fit_trajectory_birl
    from pm_birl.metrics import cosine_similarity
    from pm_birl.worlds.navigation.builder import build_navigation_graph

    t0 = time.perf_counter()
    bar.update(info="controller graph")
    s_scene, s_graph, s_demo, s_fit = np.random.SeedSequence(exp.seed).spawn(4)
    scene = behaviour_scene(
        exp.scene, rng=np.random.default_rng(s_scene), crossing_pair=exp.crossing_pair
    )
    nav = build_navigation_graph(
        scene, rng=np.random.default_rng(s_graph), progressbar=shown, **exp.graph_kwargs()
    )
    build_seconds = time.perf_counter() - t0
    bar.advance(info="expert demonstrations")
    w_true = exp.generating_weights
    rng_demo = np.random.default_rng(s_demo)
    demos = expert_demonstrations(nav, w_true, rng=rng_demo, **exp.expert_kwargs())
    bar.advance()
    t1 = time.perf_counter()

    def run_fit(jacobian: bool):
        bar.update(info="fit with the Jacobian" if jacobian else "fit")
        seed = np.random.default_rng(s_fit)
        fit = fit_trajectory_birl(
            nav, demos, prior=_prior(exp), jacobian=jacobian, random_seed=seed,
            progressbar=shown, **exp.fit_kwargs(),
        )  # fmt: skip
        w = np.asarray(fit.w, dtype=np.float64)
        out = fit, w, *policy_metrics(nav, w)
        bar.advance()
        return out

    jacobian = exp.method == "map" and exp.map_jacobian == "always"
    fit, w, learned, learned_path = run_fit(jacobian)
    if exp.method == "map" and exp.map_jacobian == "best":
        other = run_fit(True)
        if _score(other) > _score((fit, w, learned, learned_path)):
            jacobian = True
            fit, w, learned, learned_path = other
    if learned_path is None and exp.method == "map" and exp.map_jacobian == "if_looping":
        logger.info(
            "%s on %s (seed %d): the MAP's policy loops (w=%s); refitting with the Jacobian",
            exp.behaviour, exp.scene, exp.seed, np.array2string(w, precision=3),
        )  # fmt: skip
        jacobian = True
        bar.update(total=5)
        fit, w, learned, learned_path = run_fit(True)
    fit_seconds = time.perf_counter() - t1
    bar.update(info="behaviour metrics")
    rows = {"learned": learned}
    shown = demonstration_paths(nav, demos, horizon=exp.horizon)
    arrived = [path_metrics(scene, p, nav.dt) for p, ok in shown if ok]
    rows["demonstrated"] = (
        {m: float(np.mean([r[m] for r in arrived])) for m in METRIC_NAMES}
        if arrived
        else dict.fromkeys(METRIC_NAMES, math.nan)
    )
    for b in exp.compared_behaviours:
        wb = behaviour_weights(b, exp.feature_names, time_cost=exp.time_cost)
        rows[b] = policy_metrics(nav, wb)[0]
    table = metrics_table(rows)
    distances = metric_distances(learned, table.loc[list(exp.compared_behaviours)])
    cosine = cosine_similarity(w_true, w, centre=False)
    result = NavigationResult(
        experiment=exp,
        graph=nav,
        demonstrations=demos,
        fit=fit,
        w_true=w_true,
        w_learned=w,
        cosine=float(cosine),
        metrics=table,
        distances=distances,
        learned_path=learned_path,
        demonstrated_paths=[p for p, _ in shown],
        reached_fraction=float(np.mean([ok for _, ok in shown])),
        build_seconds=build_seconds,
        fit_seconds=fit_seconds,
        seconds=time.perf_counter() - t0,
        jacobian=jacobian,
    )
    bar.advance(info="")
    logger.info(
        "%s on %s (seed %d): cosine %.3f, closest %s, %d vertices, %.1f s",
        exp.behaviour, exp.scene, exp.seed, cosine, result.closest, nav.n_states,
        result.seconds,
    )  # fmt: skip
    return result


# --- model cards ------------------------------------------------------------------------
def experiment_from_tables(tables: Mapping[str, Any], *, source: str) -> NavigationExperiment:
    """Turn a parsed model card (TOML tables) into a :class:`NavigationExperiment`.

    The tables and keys (:data:`CARD_TABLES`; a key left out takes the field's default):
    ``[world]`` ``kind = "navigation"`` (required), ``scene``, ``seed``, ``crossing_pair``,
    ``max_vertices``, ``n_initial``, ``max_rounds``, ``connection_radius``, ``discount``;
    ``[behaviour]`` ``name`` (the field ``behaviour``), ``time_cost``;
    ``[demonstrations]`` ``n_demonstrations``, ``expert`` (``"boltzmann"``, the default,
    or ``"optimal"``, which must not come with ``expert_beta``), ``expert_beta``,
    ``horizon``; ``[model]`` ``likelihood = "trajectory"`` (required), ``beta``, ``prior``,
    ``prior_scale``; ``[fit]`` ``method``, ``iterations``, ``n_uniform``, ``map_jacobian``.

    Parameters
    ----------
    tables : mapping
        The parsed TOML (``tomllib.load``).
    source : str
        The card's file name, for messages.

    Returns
    -------
    NavigationExperiment

    Raises
    ------
    CardError
        For an unknown table or key, a missing required key, or a bad value, naming the
        file, ``table.key``, the value and what is allowed.
    """
    return NavigationExperiment.from_tables(tables, source=source)
