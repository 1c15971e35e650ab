"""pm_birl: Bayesian inverse reinforcement learning on controller graphs, as PyMC models.

Build a world (:class:`GridWorld`, :class:`ControllerGraph`, or a robot-navigation scene's
controller graph from :func:`build_navigation_graph`), bring or draw demonstrations
(:func:`demonstrate`) or preferences (:func:`rollouts`, :func:`rank_by_return`), build a
model (:func:`boltzmann_model`, :func:`preference_model`, :func:`trajectory_model`) and fit
it with ``pm.sample()`` or :func:`fit` (NUTS, :class:`PolicyWalk`, MAP, ADVI, :func:`avril`;
:meth:`FitResult.save` and :func:`load` keep a result);
the iterative trajectory-sample fit is :func:`fit_trajectory_birl`. Check the fit with
:func:`diagnose` and :mod:`pm_birl.metrics`; rank fits of different likelihoods on
held-out demonstrations with :func:`compare`.

Every public name is imported on first use (PEP 562), so ``import pm_birl`` loads no
PyMC, numba kernels, experiments or plotting until they are needed.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from pm_birl.errors import (
    CardError,
    DemonstrationError,
    ParameterError,
    PMBirlError,
    WorldError,
)

__version__ = "0.1.0"

#: Public name -> module that defines it.
_LAZY_NAMES = {
    "CompiledMDP": "pm_birl.mdp",
    "ControllerGraph": "pm_birl.worlds.graph",
    "GridWorld": "pm_birl.worlds.grid",
    "NavigationGraph": "pm_birl.worlds.navigation",
    "Scene": "pm_birl.worlds.navigation",
    "build_navigation_graph": "pm_birl.worlds.navigation",
    "optimal_policy": "pm_birl.planning",
    "optimal_q": "pm_birl.planning",
    "Demonstrations": "pm_birl.data.demonstrations",
    "demonstrate": "pm_birl.data.rollouts",
    "Preferences": "pm_birl.data.preferences",
    "rank_by_return": "pm_birl.data.preferences",
    "rollouts": "pm_birl.data.rollouts",
    "boltzmann_model": "pm_birl.likelihoods",
    "preference_model": "pm_birl.likelihoods",
    "trajectory_model": "pm_birl.likelihoods",
    "swap_data": "pm_birl.likelihoods.swap",
    "Diagnosis": "pm_birl.diagnostics",
    "diagnose": "pm_birl.diagnostics",
    "FitResult": "pm_birl.fitting.result",
    "load": "pm_birl.fitting.result",
    "fit": "pm_birl.fitting.fit",
    "compile_nutpie": "pm_birl.fitting.compile_nutpie",
    "PolicyWalk": "pm_birl.fitting.policy_walk",
    "avril": "pm_birl.fitting.avril",
    "TrajectoryFit": "pm_birl.fitting.trajectory",
    "fit_trajectory_birl": "pm_birl.fitting.trajectory",
    "compare": "pm_birl.metrics.compare",
}
#: Public submodules, imported on first attribute access.
_LAZY_MODULES = ("data", "experiments", "metrics", "planning", "plotting", "worlds", "testing")

__all__ = sorted(
    [
        *_LAZY_NAMES,
        *_LAZY_MODULES,
        "CardError",
        "DemonstrationError",
        "ParameterError",
        "PMBirlError",
        "WorldError",
    ]
)


def __getattr__(name: str) -> Any:
    if name in _LAZY_NAMES:
        value = getattr(importlib.import_module(_LAZY_NAMES[name]), name)
    elif name in _LAZY_MODULES:
        value = importlib.import_module(f"pm_birl.{name}")
    else:
        raise AttributeError(f"module 'pm_birl' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs only
    from pm_birl import data, experiments, metrics, planning, plotting, testing, worlds
    from pm_birl.data.demonstrations import Demonstrations
    from pm_birl.data.preferences import Preferences, rank_by_return
    from pm_birl.data.rollouts import demonstrate, rollouts
    from pm_birl.diagnostics import Diagnosis, diagnose
    from pm_birl.fitting.avril import avril
    from pm_birl.fitting.compile_nutpie import compile_nutpie
    from pm_birl.fitting.fit import fit
    from pm_birl.fitting.policy_walk import PolicyWalk
    from pm_birl.fitting.result import FitResult, load
    from pm_birl.fitting.trajectory import TrajectoryFit, fit_trajectory_birl
    from pm_birl.likelihoods import boltzmann_model, preference_model, trajectory_model
    from pm_birl.likelihoods.swap import swap_data
    from pm_birl.mdp import CompiledMDP
    from pm_birl.metrics.compare import compare
    from pm_birl.planning import optimal_policy, optimal_q
    from pm_birl.worlds import ControllerGraph, GridWorld
    from pm_birl.worlds.navigation import NavigationGraph, Scene, build_navigation_graph
