"""The continuous navigation world of Okal & Arras (ICRA 2016): scenes, crowds, features.

* :mod:`~pm_birl.worlds.navigation.scene`: :class:`Scene` (area, start, goal, obstacles,
  people, relations, flows), :class:`People`, :class:`Flow`, :class:`Circle`,
  :class:`Rectangle`;
* :mod:`~pm_birl.worlds.navigation.features`: the social and flow features along a path;
* :mod:`~pm_birl.worlds.navigation.crowd`: a Helbing social-force model for moving scenes;
* :mod:`~pm_birl.worlds.navigation.presets`: :func:`lobby`, :func:`corridor`,
  :func:`airport` and the paper's :func:`reference_weights`;
* :mod:`~pm_birl.worlds.navigation.plotting`: :func:`plot_scene`.

See ``docs/navigation.md`` for the formulas and units.
"""

from pm_birl.worlds.navigation.crowd import SocialForceModel
from pm_birl.worlds.navigation.features import FEATURE_NAMES, FEATURE_UNITS, FeatureParameters
from pm_birl.worlds.navigation.plotting import plot_scene
from pm_birl.worlds.navigation.presets import (
    REFERENCE_COSTS,
    airport,
    corridor,
    lobby,
    reference_weights,
)
from pm_birl.worlds.navigation.scene import Circle, Flow, People, Rectangle, Scene

__all__ = [
    "FEATURE_NAMES",
    "FEATURE_UNITS",
    "REFERENCE_COSTS",
    "Circle",
    "FeatureParameters",
    "Flow",
    "People",
    "Rectangle",
    "Scene",
    "SocialForceModel",
    "airport",
    "corridor",
    "lobby",
    "plot_scene",
    "reference_weights",
]
