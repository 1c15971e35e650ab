"""What an experiment returns: its figures, as JSON-ready dicts and a PNG.

:class:`ExperimentResult` is the result of a grid-world experiment
(:func:`~pm_birl.experiments.gridworld.run_experiment`), :class:`NavigationResult` that of
a navigation experiment (:func:`~pm_birl.experiments.navigation.run_navigation_experiment`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
import pymc as pm
import xarray as xr

from pm_birl.data import Demonstrations, Preferences
from pm_birl.diagnostics import Diagnosis
from pm_birl.errors import ParameterError
from pm_birl.experiments.schema import Config
from pm_birl.worlds import GridWorld

__all__ = ["ExperimentResult", "NavigationResult", "json_float", "write_png"]

logger = logging.getLogger(__name__)


def json_float(x) -> float | None:
    """``x`` as a JSON-ready float: NaN and inf become None."""
    x = float(x)
    return x if math.isfinite(x) else None


def write_png(path: str | PathLike[str], make: Callable[[], Any], *, dpi: int, **savefig) -> Path:
    """Write the figure that ``make()`` draws as a PNG, with the Agg canvas (whatever the
    pyplot backend), and close it.

    Parameters
    ----------
    path : str or path-like
        File to write; its directory must exist.
    make : callable
        Returns the :class:`matplotlib.figure.Figure` to write.
    dpi : int
    **savefig
        More keywords of ``Figure.savefig``.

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

    out = Path(path)
    if not out.parent.is_dir():
        raise ParameterError(
            f"cannot write the PNG `path` = {str(out)!r}: directory "
            f"{str(out.parent)!r} does not exist"
        )
    fig = make()
    try:
        FigureCanvasAgg(fig)
        fig.savefig(out, format="png", dpi=dpi, **savefig)
    finally:
        plt.close(fig)
    logger.info("wrote %s", out)
    return out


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
        ``posterior`` and ``log_likelihood`` (the latter left out by
        ``run_experiment(..., log_likelihood=False)``; MCMC: also ``sample_stats``; the trajectory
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

    experiment: Config  # a GridworldExperiment (results sit below the experiments)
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
            "rhat_max": None if d is None else json_float(d.rhat_max),
            "ess_bulk_min": None if d is None else json_float(d.ess_bulk_min),
            "ess_tail_min": None if d is None else json_float(d.ess_tail_min),
            "divergences": None if d is None else int(d.divergences),
            "ok": None if d is None else bool(d.ok),
        }
        for key in ("nevd", "evd", "policy_accuracy", "cosine"):
            out[key] = json_float(self.metrics[key])
        out["seconds"] = json_float(self.seconds)
        out["sample_seconds"] = (
            None if self.sample_seconds is None else json_float(self.sample_seconds)
        )
        out["w_true"] = [float(x) for x in self.w_true]
        out["w_mean"] = [json_float(x) for x in self.w_mean]
        out["experiment"] = self.experiment.to_dict()
        return out

    def plot(self, path: str | PathLike[str]) -> Path:
        """Write the reward heatmap (true, posterior mean, posterior sd) as a PNG.

        Draws :func:`pm_birl.plotting.plot_reward_posterior` with ``w_true`` and writes it
        with :func:`write_png` (the Agg canvas, whatever the pyplot backend; the figure is
        closed).

        Parameters
        ----------
        path : str or path-like
            File to write; its directory must exist, or :class:`ParameterError` is raised.

        Returns
        -------
        pathlib.Path
            ``path``.
        """
        from pm_birl.plotting import plot_reward_posterior

        return write_png(
            path,
            lambda: plot_reward_posterior(self.world, self.idata, w_true=self.w_true),
            dpi=100,
        )

    def __repr__(self) -> str:
        m = self.metrics
        return (
            f"ExperimentResult({self.experiment!r}, "
            f"ok={None if self.diagnosis is None else self.diagnosis.ok}, "
            f"nevd={m['nevd']:.4g}, cosine={m['cosine']:.4g}, seconds={self.seconds:.1f})"
        )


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

    experiment: Config  # a NavigationExperiment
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

    def weight_draws(self) -> np.ndarray:
        """The learned weights as draws: the fit's posterior draws of ``w``, or the point.

        Returns
        -------
        ndarray, shape (D, K)
            ``D = chains x draws`` of ``fit.idata["posterior"]["w"]`` when the fit sampled
            (NUTS, ADVI, PolicyWalk); ``[w_learned]`` (``D = 1``) for a point estimate
            (MAP: ``posterior.attrs["point_estimate"]``) or a fit without a posterior.
        """
        idata = getattr(self.fit, "idata", None)
        try:
            post = idata["posterior"]
            w = post["w"]
        except (KeyError, TypeError):
            return np.asarray(self.w_learned, dtype=np.float64)[None]
        if post.attrs.get("point_estimate") or w.sizes["chain"] * w.sizes["draw"] <= 1:
            return np.asarray(self.w_learned, dtype=np.float64)[None]
        other = [d for d in w.dims if d not in ("chain", "draw")]
        flat = w.transpose("chain", "draw", *other).values
        return np.asarray(flat, dtype=np.float64).reshape(-1, flat.shape[-1])

    def costmap(
        self,
        *,
        resolution: float = 0.1,
        time: float | None = None,
        quantile: float = 0.95,
        headings: int | str = 16,
        inflation: float | None = None,
    ):
        """The learned cost rate over the result's scene, for a motion planner.

        :func:`pm_birl.experiments.costmap.costmap` of :meth:`weight_draws` (posterior
        draws where the fit has them, else the learned point) on ``graph.scene``, the
        weight columns in the order of the experiment's features.

        Parameters
        ----------
        resolution : float, default 0.1
            Cell size (m), > 0.
        time : float, optional
            Scene time (s) of the people; the scene's clock by default.
        quantile : float, default 0.95
            Level of the layer ``upper``, in ``(0, 1)``.
        headings : int or "goal", default 16
        inflation : float, optional
            As for :func:`~pm_birl.experiments.costmap.costmap`.

        Returns
        -------
        xarray.Dataset
            Dims ``("y", "x")`` (m); layers ``mean``, ``upper`` and ``lethal``; see
            :func:`~pm_birl.experiments.costmap.costmap`.
        """
        from pm_birl.experiments.costmap import costmap

        return costmap(
            self.graph.scene,
            self.weight_draws(),
            resolution=resolution,
            time=time,
            quantile=quantile,
            headings=headings,
            feature_names=tuple(self.experiment.feature_names),
            inflation=inflation,
        )

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary (NaN and inf become None)."""
        names = list(self.experiment.feature_names)
        return {
            "experiment": self.experiment.to_dict(),
            "cosine": json_float(self.cosine),
            "n_vertices": self.n_vertices,
            "n_edges": self.n_edges,
            "seconds": json_float(self.seconds),
            "build_seconds": json_float(self.build_seconds),
            "fit_seconds": json_float(self.fit_seconds),
            "feature_names": names,
            "w_true": dict(zip(names, (float(x) for x in self.w_true), strict=True)),
            "w_learned": dict(zip(names, (float(x) for x in self.w_learned), strict=True)),
            "metrics": {
                row: {m: json_float(float(v)) for m, v in self.metrics.loc[row].items()}
                for row in self.metrics.index
            },
            "distances": {b: json_float(d) for b, d in self.distances.items()},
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

        def draw():
            import matplotlib.pyplot as plt

            fig, ax = plt.subplots(figsize=(7, 7))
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
            return fig

        return write_png(path, draw, dpi=110, bbox_inches="tight")
