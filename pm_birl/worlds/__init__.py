"""Worlds: controller graphs and grid worlds, each compiled to a :class:`~pm_birl.mdp.CompiledMDP`.

* :class:`ControllerGraph` wraps a networkx graph of local controllers, or is built from
  transition arrays with :meth:`ControllerGraph.from_arrays`;
* :class:`GridWorld` is an ``n x n`` grid with slippery moves and one-hot cell types.
"""

from pm_birl.worlds.graph import ControllerGraph
from pm_birl.worlds.grid import GridWorld

__all__ = ["ControllerGraph", "GridWorld"]
