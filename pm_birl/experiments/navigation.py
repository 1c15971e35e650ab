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
from dataclasses import asdict, dataclass, fields
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from pm_birl._validation import Field, is_int, is_real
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
from pm_birl.worlds.navigation.features import FEATURE_NAMES

__all__ = [
    "PRIORS",
    "FIT_METHODS",
    "SCENE_FEATURES",
    "NavigationExperiment",
    "NavigationResult",
    "run_navigation_experiment",
    "experiment_from_tables",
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


# --- field checks ------------------------------------------------------------------------
def _int_range(lo: int, hi: int | None = None) -> Field:
    text = f"an integer >= {lo}" if hi is None else f"an integer in [{lo}, {hi}]"
    return Field(text, lambda v: is_int(v) and v >= lo and (hi is None or v <= hi), int)


def _choice(options: tuple[str, ...]) -> Field:
    return Field(f"one of {list(options)}", lambda v: isinstance(v, str) and v in options, str)


_POSITIVE = Field("a finite number > 0", lambda v: is_real(v) and v > 0, float)

#: The check of every field of :class:`NavigationExperiment`, by name.
CHECKS: dict[str, Field] = {
    "behaviour": _choice(BEHAVIOURS),
    "scene": _choice(SCENES),
    "seed": _int_range(0),
    "crossing_pair": Field(
        "None (True on the lobby, False elsewhere) or a bool (True on the lobby only)",
        lambda v: isinstance(v, bool),
        bool,
        optional=True,
    ),
    "max_vertices": _int_range(3, 300),
    "n_initial": _int_range(0),
    "max_rounds": _int_range(0),
    "connection_radius": _POSITIVE,
    "discount": Field("a number in [0, 1)", lambda v: is_real(v) and 0 <= v < 1, float),
    "n_demonstrations": _int_range(1),
    "expert_beta": Field(
        "None (the optimal expert) or a finite number > 0", _POSITIVE.ok, float, optional=True
    ),
    "horizon": _int_range(1),
    "time_cost": Field("a finite number >= 0", lambda v: is_real(v) and v >= 0, float),
    "beta": _POSITIVE,
    "prior": _choice(PRIORS),
    "prior_scale": _POSITIVE,
    "iterations": _int_range(1),
    "method": _choice(FIT_METHODS),
    "n_uniform": _int_range(1),
    "map_jacobian": _choice(MAP_JACOBIAN),
}


# --- the experiment ------------------------------------------------------------------------
@dataclass(frozen=True)
class NavigationExperiment:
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

    behaviour: str = "polite"
    scene: str = "lobby"
    seed: int = 0
    crossing_pair: bool | None = None
    max_vertices: int = 150
    n_initial: int = 80
    max_rounds: int = 200
    connection_radius: float = 1.8
    discount: float = 0.99
    n_demonstrations: int = 10
    expert_beta: float | None = 5.0
    horizon: int = 100
    time_cost: float = DEFAULT_TIME_COST
    beta: float = 0.3
    prior: str = "cost"
    prior_scale: float = 2.0
    iterations: int = 10
    method: str = "map"
    n_uniform: int = 5
    map_jacobian: str = "best"

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(
                self,
                f.name,
                CHECKS[f.name](f.name, getattr(self, f.name), owner="NavigationExperiment"),
            )
        if self.crossing_pair is None:
            object.__setattr__(self, "crossing_pair", self.scene == "lobby")
        elif self.crossing_pair and self.scene != "lobby":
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

    def to_dict(self) -> dict[str, Any]:
        """Every field, JSON-ready; ``NavigationExperiment(**d)`` rebuilds it."""
        return asdict(self)


# --- the result ----------------------------------------------------------------------------
def _json(x):
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(x) else None
    return x


@dataclass(frozen=True, eq=False)
class NavigationResult:
    """What :func:`run_navigation_experiment` returns.

    Attributes
    ----------
    experiment : NavigationExperiment
    graph : NavigationGraph
        The controller graph (``graph.scene`` is the scene).
    demonstrations : Demonstrations
        The expert's trajectories.
    fit : TrajectoryFit
        The trajectory BIRL fit.
    w_true, w_learned : ndarray, shape (K,)
        Generating and learned weights (dims: the scene's features).
    cosine : float
        Uncentred cosine of ``w_learned`` to ``w_true``.
    metrics : pandas.DataFrame
        Columns :data:`~pm_birl.experiments.behaviours.METRIC_NAMES`; rows
        ``"learned"`` (the learned weights' optimal policy, nominal path),
        ``"demonstrated"`` (mean over the expert's demonstrations that reached the goal)
        and one per compared behaviour (its generating weights' optimal policy on the same
        graph, nominal path).
    distances : dict of str to float
        Distance of the learned metrics to each compared behaviour's
        (:func:`~pm_birl.experiments.behaviours.metric_distances`).
    learned_path : ndarray of shape (T, 3), or None
        Nominal path of the learned policy (None when it loops without reaching the goal).
    demonstrated_paths : list of ndarray, shape (T_i, 3)
        The expert's driven paths.
    reached_fraction : float
        Fraction of demonstrations that reached the goal.
    build_seconds, fit_seconds, seconds : float
        Wall time of the graph, of the fit, and of the whole run.
    """

    experiment: NavigationExperiment
    graph: Any
    demonstrations: Any
    fit: Any
    w_true: np.ndarray
    w_learned: np.ndarray
    cosine: float
    metrics: Any
    distances: dict[str, float]
    learned_path: np.ndarray | None
    demonstrated_paths: list[np.ndarray]
    reached_fraction: float
    build_seconds: float
    fit_seconds: float
    seconds: float
    jacobian: bool = False

    @property
    def closest(self) -> str | None:
        """The compared behaviour whose metrics are nearest the learned policy's.

        None when every distance is infinite (the learned policy never reaches the goal).
        """
        best = min(self.distances, key=self.distances.__getitem__)
        return best if math.isfinite(self.distances[best]) else None

    @property
    def matches(self) -> bool:
        """The learned metrics are strictly closer to the own expert's than to any other's."""
        own = self.distances[self.experiment.behaviour]
        others = [d for b, d in self.distances.items() if b != self.experiment.behaviour]
        return bool(math.isfinite(own) and all(own < d for d in others))

    @property
    def n_vertices(self) -> int:
        """Vertices of the graph."""
        return int(self.graph.n_states)

    @property
    def n_edges(self) -> int:
        """Controllers of the graph."""
        return int(self.graph.n_edges)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary (NaN and inf become None)."""
        names = list(self.experiment.feature_names)
        return {
            "experiment": self.experiment.to_dict(),
            "cosine": _json(self.cosine),
            "n_vertices": self.n_vertices,
            "n_edges": self.n_edges,
            "seconds": _json(self.seconds),
            "build_seconds": _json(self.build_seconds),
            "fit_seconds": _json(self.fit_seconds),
            "feature_names": names,
            "w_true": dict(zip(names, (float(x) for x in self.w_true), strict=True)),
            "w_learned": dict(zip(names, (float(x) for x in self.w_learned), strict=True)),
            "metrics": {
                row: {m: _json(float(v)) for m, v in self.metrics.loc[row].items()}
                for row in self.metrics.index
            },
            "distances": {b: _json(d) for b, d in self.distances.items()},
            "closest": self.closest,
            "matches": self.matches,
            "reached_fraction": float(self.reached_fraction),
            "learned_reaches_goal": self.learned_path is not None,
            "jacobian": bool(self.jacobian),
        }

    def plot(self, path: str | PathLike[str]) -> Path:
        """Write a PNG: scene, graph, the learned policy's path and the expert trajectories.

        Parameters
        ----------
        path : str or path-like
            Where the PNG goes (its folder must exist).

        Returns
        -------
        pathlib.Path
        """
        import matplotlib.pyplot as plt
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        out = Path(path)
        if not out.parent.is_dir():
            raise ParameterError(
                f"cannot write the PNG `path` = {str(out)!r}: directory "
                f"{str(out.parent)!r} does not exist"
            )
        fig, ax = plt.subplots(figsize=(7, 7))
        try:
            FigureCanvasAgg(fig)  # render with Agg whatever the pyplot backend
            self.graph.plot(ax)
            for i, p in enumerate(self.demonstrated_paths):
                ax.plot(
                    p[:, 0], p[:, 1], "-", color="C1", lw=1.0, alpha=0.7, zorder=3,
                    label="expert" if i == 0 else None,
                )  # fmt: skip
            if self.learned_path is not None:
                lp = self.learned_path
                ax.plot(lp[:, 0], lp[:, 1], "-", color="C3", lw=2.5, zorder=4, label="learned")
            exp = self.experiment
            reach = "" if self.learned_path is not None else " (learned policy loops)"
            ax.set_title(
                f"{exp.behaviour} on {exp.scene} (seed {exp.seed}): cosine {self.cosine:.2f}, "
                f"closest {self.closest}{reach}",
                fontsize=9,
            )
            ax.legend(loc="upper left", fontsize=8)
            fig.savefig(out, dpi=110, bbox_inches="tight")
        finally:
            plt.close(fig)
        return out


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


def run_navigation_experiment(exp: NavigationExperiment) -> NavigationResult:
    """Build the scene and graph, demonstrate, fit and score (see the module notes).

    Parameters
    ----------
    exp : NavigationExperiment

    Returns
    -------
    NavigationResult

    Raises
    ------
    ParameterError
        If ``exp`` is not a :class:`NavigationExperiment`.
    WorldError
        If the graph builder cannot reach the goal.
    """
    from pm_birl.fitting.trajectory import fit_trajectory_birl
    from pm_birl.metrics import cosine_similarity
    from pm_birl.worlds.navigation.builder import build_navigation_graph

    if not isinstance(exp, NavigationExperiment):
        raise ParameterError(f"`exp` must be a NavigationExperiment, got {type(exp).__name__}")
    t0 = time.perf_counter()
    s_scene, s_graph, s_demo, s_fit = np.random.SeedSequence(exp.seed).spawn(4)
    scene = behaviour_scene(
        exp.scene, rng=np.random.default_rng(s_scene), crossing_pair=exp.crossing_pair
    )
    nav = build_navigation_graph(scene, rng=np.random.default_rng(s_graph), **exp.graph_kwargs())
    build_seconds = time.perf_counter() - t0
    w_true = exp.generating_weights
    demos = expert_demonstrations(
        nav,
        w_true,
        n_demonstrations=exp.n_demonstrations,
        rationality=exp.expert_beta,
        horizon=exp.horizon,
        rng=np.random.default_rng(s_demo),
    )
    t1 = time.perf_counter()

    def run_fit(jacobian: bool):
        fit = fit_trajectory_birl(
            nav,
            demos,
            iterations=exp.iterations,
            method=exp.method,
            n_initial=exp.n_uniform,
            beta=exp.beta,
            prior=_prior(exp),
            prior_scale=exp.prior_scale,
            jacobian=jacobian,
            random_seed=np.random.default_rng(s_fit),
        )
        w = np.asarray(fit.w, dtype=np.float64)
        return fit, w, *policy_metrics(nav, w)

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
        fit, w, learned, learned_path = run_fit(True)
    fit_seconds = time.perf_counter() - t1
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
    logger.info(
        "%s on %s (seed %d): cosine %.3f, closest %s, %d vertices, %.1f s",
        exp.behaviour, exp.scene, exp.seed, cosine, result.closest, nav.n_states,
        result.seconds,
    )  # fmt: skip
    return result


# --- model cards -----------------------------------------------------------------------
#: Card tables and keys -> experiment fields (None: a key checked but not a field).
CARD_TABLES: dict[str, dict[str, str | None]] = {
    "world": {
        "kind": None,
        "scene": "scene",
        "seed": "seed",
        "crossing_pair": "crossing_pair",
        "max_vertices": "max_vertices",
        "n_initial": "n_initial",
        "max_rounds": "max_rounds",
        "connection_radius": "connection_radius",
        "discount": "discount",
    },
    "behaviour": {"name": "behaviour", "time_cost": "time_cost"},
    "demonstrations": {
        "n_demonstrations": "n_demonstrations",
        "expert": None,
        "expert_beta": "expert_beta",
        "horizon": "horizon",
    },
    "model": {
        "likelihood": None,
        "beta": "beta",
        "prior": "prior",
        "prior_scale": "prior_scale",
    },
    "fit": {
        "method": "method",
        "iterations": "iterations",
        "n_uniform": "n_uniform",
        "map_jacobian": "map_jacobian",
    },
    # where the picture goes: read (and checked) by pm_birl.experiments.cards.read_card, not a
    # setting of the experiment
    "output": {"png": None},
}
_REQUIRED = {("world", "kind"): "navigation", ("model", "likelihood"): "trajectory"}
_EXPERTS = ("boltzmann", "optimal")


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
    pm_birl.experiments.cards.CardError
        For an unknown table or key, a missing required key, or a bad value, naming the
        file, ``table.key``, the value and what is allowed.
    """
    from pm_birl.errors import CardError

    def fail(where: str, value, allowed: str):
        raise CardError(f"{source}: {where} = {value!r} is not allowed; expected {allowed}")

    if not isinstance(tables, Mapping):
        raise CardError(f"{source}: expected TOML tables, got {type(tables).__name__}")
    for name, table in tables.items():
        if name not in CARD_TABLES:
            fail(f"[{name}]", table, f"the tables {['[' + t + ']' for t in CARD_TABLES]}")
        if not isinstance(table, Mapping):
            fail(f"[{name}]", table, "a table")
        for key in table:
            if key not in CARD_TABLES[name]:
                fail(
                    f"{name}.{key}", table[key], f"the keys of [{name}]: {list(CARD_TABLES[name])}"
                )
    for (t, k), want in _REQUIRED.items():
        if k not in tables.get(t, {}):
            raise CardError(f"{source}: {t}.{k} is required; expected {t}.{k} = {want!r}")
        if tables[t][k] != want:
            fail(f"{t}.{k}", tables[t][k], f"{want!r}")
    kwargs: dict[str, Any] = {}
    for t, keys in CARD_TABLES.items():
        for k, field_name in keys.items():
            if field_name is None or k not in tables.get(t, {}):
                continue
            value = tables[t][k]
            chk = CHECKS[field_name]
            if not chk.ok(value):
                fail(f"{t}.{k}", value, chk.expected)
            kwargs[field_name] = value
    demo = tables.get("demonstrations", {})
    expert = demo.get("expert", "boltzmann")
    if expert not in _EXPERTS:
        fail("demonstrations.expert", expert, f"one of {list(_EXPERTS)}")
    if expert == "optimal":
        if "expert_beta" in demo:
            fail(
                "demonstrations.expert_beta", demo["expert_beta"],
                'no expert_beta with expert = "optimal" (the optimal expert has none)',
            )  # fmt: skip
        kwargs["expert_beta"] = None
    try:
        return NavigationExperiment(**kwargs)
    except ParameterError as exc:  # consistency between fields (scene and behaviour, ...)
        given = [
            f"{t}.{k} = {tables[t][k]!r}"
            for t, keys in CARD_TABLES.items()
            for k, fld in keys.items()
            if fld is not None and f"`{fld}`" in str(exc) and k in tables.get(t, {})
        ]
        raise CardError(f"{source}: {', '.join(given) or 'the card'}: {exc}") from exc
