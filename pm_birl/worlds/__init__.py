"""Worlds: controller graphs and grid worlds, each compiled to a :class:`~pm_birl.mdp.CompiledMDP`.

* :class:`ControllerGraph` wraps a networkx graph of local controllers, or is built from
  transition arrays with :meth:`ControllerGraph.from_arrays`;
* :class:`GridWorld` is an ``n x n`` grid with slippery moves and one-hot cell types;
* :mod:`~pm_birl.worlds.compile` turns both forms into the :class:`CompiledMDP`, once, at
  construction (:class:`CompiledMDP` is the one validation of the arrays);
* :mod:`~pm_birl.worlds.navigation`: the robot-navigation world.

The worlds import only from the layers below them (``mdp``, ``planning``,
``_validation``, ``errors``), never from the data, likelihoods or fitting.
"""

from pm_birl.worlds.graph import ControllerGraph
from pm_birl.worlds.grid import GridWorld

__all__ = ["ControllerGraph", "GridWorld"]
