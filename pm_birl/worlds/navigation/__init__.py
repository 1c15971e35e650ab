"""The continuous navigation world of Okal & Arras (ICRA 2016): scenes, crowds, features.

* :mod:`~pm_birl.worlds.navigation.scene`: :class:`Scene` (area, start, goal, obstacles,
  people, relations, flows);
* :mod:`~pm_birl.worlds.navigation.geometry`: its parts, :class:`Circle` and
  :class:`Rectangle` obstacles, :class:`People` and :class:`Flow`;
* :mod:`~pm_birl.worlds.navigation.features`: the social and flow features along a path
  (names, units, parameters, formulas), with their numba kernels in
  :mod:`~pm_birl.worlds.navigation.feature_kernels`;
* :mod:`~pm_birl.worlds.navigation.crowd`: a Helbing social-force model for moving scenes;
* :mod:`~pm_birl.worlds.navigation.presets`: :func:`lobby`, :func:`corridor`,
  :func:`airport`, :func:`street` (people walking toward the goal, for slipstreaming) and
  the paper's :func:`reference_weights`;
* :mod:`~pm_birl.worlds.navigation.plotting`: :func:`plot_scene`;
* :mod:`~pm_birl.worlds.navigation.controllers`: the POSQ steering controller of a
  differential-drive robot, simulated under noise (:class:`POSQController`);
* :mod:`~pm_birl.worlds.navigation.builder`: :func:`build_navigation_graph`, which samples
  and refines the controller graph of a scene (growing it with
  :mod:`~pm_birl.worlds.navigation.sampler`);
* :mod:`~pm_birl.worlds.navigation.graph`: its result, :class:`NavigationGraph` (poses,
  controller trajectories, policy paths, rollouts, drawing);
* :mod:`~pm_birl.worlds.navigation.timed`: :func:`build_timed_graph`, the time-expanded
  :class:`TimedGraph` of a moving scene, re-scored in a receding window.

See ``docs/navigation.md`` for the formulas and units and ``docs/controller_graphs.md``
for the controller and the construction.
"""

from pm_birl.worlds.navigation.builder import build_navigation_graph
from pm_birl.worlds.navigation.controllers import EdgeEvaluation, POSQController, Rollouts
from pm_birl.worlds.navigation.crowd import SocialForceModel
from pm_birl.worlds.navigation.features import (
    ALL_FEATURE_NAMES,
    FEATURE_NAMES,
    FEATURE_UNITS,
    FeatureParameters,
)
from pm_birl.worlds.navigation.geometry import Circle, Flow, People, Rectangle
from pm_birl.worlds.navigation.graph import NavigationGraph
from pm_birl.worlds.navigation.plotting import plot_scene
from pm_birl.worlds.navigation.presets import (
    REFERENCE_COSTS,
    airport,
    corridor,
    lobby,
    reference_weights,
    street,
)
from pm_birl.worlds.navigation.scene import Scene
from pm_birl.worlds.navigation.timed import TimedGraph, build_timed_graph

__all__ = [
    "ALL_FEATURE_NAMES",
    "FEATURE_NAMES",
    "FEATURE_UNITS",
    "REFERENCE_COSTS",
    "Circle",
    "EdgeEvaluation",
    "NavigationGraph",
    "POSQController",
    "Rollouts",
    "build_navigation_graph",
    "build_timed_graph",
    "FeatureParameters",
    "Flow",
    "People",
    "Rectangle",
    "Scene",
    "SocialForceModel",
    "TimedGraph",
    "airport",
    "corridor",
    "lobby",
    "plot_scene",
    "reference_weights",
    "street",
]
