"""Controller graphs: worlds whose vertices are states and whose edges are local controllers.

A :class:`ControllerGraph` wraps a :class:`networkx.DiGraph` (or
:class:`networkx.MultiDiGraph`, for several controllers between the same two vertices,
such as several self-loops) and compiles it once, at construction, to the
:class:`~pm_birl.mdp.CompiledMDP` arrays that the planner works on.

Graph conventions
-----------------
Vertices are states; state index ``s`` is the position of the vertex in
``list(graph.nodes)``. A vertex may carry

* ``x``: its state vector (kept for the user, not used by the compiler);
* ``features``: a 1-D array of ``K`` floats, the *state* features, used for every
  controller leaving the vertex that has no ``features`` of its own.

Each edge ``u -> v`` is one local controller of ``u``, one action slot of state ``u``.
Its attributes:

* ``action``: the int slot ``a`` of the controller at ``u``, unique among the out-edges
  of ``u``. Either every edge of the graph has an ``action`` or none has; in the latter
  case the slots are ``0, 1, ...`` in the order of ``graph.out_edges(u)``.
* ``probability``: the probability that the controller reaches ``v`` (default 1.0).
* ``outcomes``: an optional dict ``{vertex: probability}`` holding the remaining mass
  ``1 - probability``. Without it the remaining mass stays at ``u``: a failed
  controller leaves the robot where it was unless the graph says otherwise. With it,
  ``probability + sum(outcomes.values())`` must be 1.
* ``features``: a 1-D array of ``K`` floats, the features ``phi(u, a)`` of the
  controller; the features of ``u`` by default.

The number of action slots ``A`` is the largest slot plus one; slots a vertex does not
use are unavailable (``action_mask[s, a]`` False, features 0 or the vertex's features).
Goal vertices are terminal: the episode ends on arrival and their value is 0, so they
must have no outgoing edge (a goal reward belongs on the edges into the goal).
"""

from __future__ import annotations

import logging
from collections.abc import Hashable, Iterable, Sequence

import networkx as nx
import numpy as np
import xarray as xr

from pm_birl._validation import is_int
from pm_birl.errors import WorldError
from pm_birl.mdp import CompiledMDP
from pm_birl.worlds.compile import compile_arrays, compile_graph, graph_from_mdp

__all__ = ["ControllerGraph"]

logger = logging.getLogger(__name__)


class ControllerGraph:
    """A world given as a graph of local controllers, compiled to a :class:`CompiledMDP`.

    Parameters
    ----------
    graph : networkx.DiGraph or networkx.MultiDiGraph
        Vertices are states, edges are controllers; see :mod:`pm_birl.worlds.graph` for
        the vertex and edge attributes. The graph is kept by reference: it is compiled
        once, here, and later changes to it are not seen by :attr:`mdp`.
    discount : float, default 0.95
        Discount factor in ``[0, 1)``.
    goals : iterable of vertices, optional
        Terminal (absorbing, value 0) vertices. Each must be a vertex of ``graph`` with no
        outgoing edge.
    feature_names : sequence of str, optional
        ``K`` distinct names; ``"f0", "f1", ...`` by default.
    start_states : iterable of vertices, optional
        Vertices that episodes start from; every non-goal vertex by default.

    Raises
    ------
    TypeError
        If ``graph`` is not a directed networkx graph.
    WorldError
        For a malformed graph: non-finite features or probabilities, probabilities outside
        ``[0, 1]`` or not summing to 1, a non-goal vertex with no outgoing edge, a goal
        with one, inconsistent feature lengths, unknown vertices in ``outcomes``,
        ``goals`` or ``start_states``, bad or duplicate ``action`` slots, or a discount
        outside ``[0, 1)``. The message names the vertex or edge and the bad value.

    Notes
    -----
    State ``s`` is vertex ``vertices[s]``; action ``a`` of state ``s`` is the controller
    with slot ``a`` at that vertex; ``mdp.features[s, a]`` are its features and the
    transition row ``s * A + a`` of :attr:`mdp` holds its outcome distribution.

    Examples
    --------
    >>> import networkx as nx
    >>> g = nx.DiGraph()
    >>> g.add_node("home", features=[1.0, 0.0])
    >>> g.add_node("dock", features=[0.0, 1.0])
    >>> g.add_edge("home", "dock", probability=0.9)  # fails back to "home" w.p. 0.1
    >>> g.add_edge("dock", "home")
    >>> world = ControllerGraph(g, discount=0.9)
    >>> world.n_states, world.n_actions, world.n_features
    (2, 1, 2)
    """

    def __init__(
        self,
        graph: nx.DiGraph,
        *,
        discount: float = 0.95,
        goals: Iterable[Hashable] | None = None,
        feature_names: Sequence[str] | None = None,
        start_states: Iterable[Hashable] | None = None,
    ) -> None:
        if not isinstance(graph, nx.DiGraph):
            raise TypeError(
                "`graph` must be a networkx.DiGraph or networkx.MultiDiGraph, "
                f"got {type(graph).__name__}"
            )
        mdp, vertices, goal_idx = compile_graph(
            graph,
            discount=discount,
            goals=goals,
            feature_names=feature_names,
            start_states=start_states,
        )
        self._setup(mdp, goals=goal_idx, vertices=vertices, graph=graph)

    # --- construction helpers -----------------------------------------------------------
    def _setup(
        self,
        mdp: CompiledMDP,
        *,
        goals: np.ndarray,
        vertices: list | None = None,
        graph: nx.DiGraph | None = None,
        vertex_features: np.ndarray | None = None,
    ) -> None:
        """Store the compiled arrays; ``vertices=None`` means the vertices are ``0..S-1``."""
        self._mdp = mdp
        self._goal_idx = np.asarray(goals, dtype=np.int64)
        self._vertices = vertices
        self._index: dict | None = None
        self._graph = graph
        self._vertex_features = vertex_features

    @classmethod
    def from_arrays(
        cls,
        transitions,
        features,
        discount: float = 0.95,
        *,
        action_mask=None,
        terminal=None,
        feature_names: Sequence[str] | None = None,
        start_states=None,
    ) -> ControllerGraph:
        """Build a controller graph directly from transition and feature arrays.

        The :class:`CompiledMDP` is assembled from the arrays with vectorised NumPy and
        SciPy (no Python loop over edges), so that large worlds (``10^5`` states and more)
        are cheap. The networkx graph is built lazily, the first time :attr:`graph` is
        read; see :attr:`graph` for its form.

        Parameters
        ----------
        transitions : ndarray, scipy sparse, or list of scipy sparse
            ``P[s, a, s']`` given as one of

            * a dense array of shape ``(S, A, S)``;
            * a SciPy sparse matrix or array of shape ``(S * A, S)``, row ``s * A + a``;
            * a list of ``A`` SciPy sparse (or dense 2-D) arrays of shape ``(S, S)``,
              item ``a`` holding ``P[:, a, :]``.

            A row that is all zero means that the action is unavailable in that state
            (unless ``action_mask`` says it is available, which is an error). Every other
            row must hold probabilities in ``[0, 1]`` that sum to 1. Rows of terminal
            states are ignored (an absorbing self-loop there is customary and harmless).
        features : ndarray, shape (S, K) or (S, A, K)
            Reward features; state features of shape ``(S, K)`` are broadcast over the
            actions.
        discount : float, default 0.95
            Discount factor in ``[0, 1)``.
        action_mask : ndarray of bool, shape (S, A), optional
            Available actions; by default the pairs with a non-zero row.
        terminal : ndarray of bool, shape (S,), optional
            Terminal (goal) states; none by default.
        feature_names : sequence of str, optional
            ``K`` distinct names; ``"f0", "f1", ...`` by default.
        start_states : ndarray of int, optional
            State indices that episodes start from; every non-terminal state by default.

        Returns
        -------
        ControllerGraph
            Whose vertices are the ints ``0 .. S-1``.

        Raises
        ------
        WorldError
            For transitions or features of the wrong form or of shapes that disagree;
            then, from :class:`CompiledMDP` (the one validation of the arrays), for
            non-finite or negative entries, rows not summing to 1, a non-terminal state
            without available action, or an ``action_mask`` that disagrees with the rows.
        """
        mdp, vertex_features = compile_arrays(
            transitions,
            features,
            discount,
            action_mask=action_mask,
            terminal=terminal,
            feature_names=feature_names,
            start_states=start_states,
        )
        obj = ControllerGraph.__new__(ControllerGraph)
        obj._setup(mdp, goals=np.flatnonzero(mdp.terminal), vertex_features=vertex_features)
        logger.debug("ControllerGraph.from_arrays: %r", mdp)
        return obj

    # --- properties -----------------------------------------------------------------
    @property
    def mdp(self) -> CompiledMDP:
        """The compiled planner arrays (see :mod:`pm_birl.mdp`)."""
        return self._mdp

    @property
    def n_states(self) -> int:
        """Number of states ``S`` (vertices)."""
        return self._mdp.n_states

    @property
    def n_actions(self) -> int:
        """Number of action slots ``A``: the most controllers of any vertex."""
        return self._mdp.n_actions

    @property
    def n_features(self) -> int:
        """Number of reward features ``K``."""
        return self._mdp.n_features

    @property
    def feature_names(self) -> tuple[str, ...]:
        """The ``K`` feature names."""
        return tuple(self._mdp.feature_names)

    @property
    def discount(self) -> float:
        """The discount factor."""
        return self._mdp.discount

    @property
    def vertices(self) -> list:
        """The vertices; ``vertices[s]`` is state ``s``."""
        if self._vertices is None:
            self._vertices = list(range(self.n_states))
        return list(self._vertices)

    @property
    def goals(self) -> list:
        """The goal (terminal) vertices."""
        if self._vertices is None:
            return [int(s) for s in self._goal_idx]
        return [self._vertices[s] for s in self._goal_idx]

    @property
    def features(self) -> xr.DataArray:
        """The features, dims ``("state", "action", "feature")``, shape ``(S, A, K)``."""
        return self._mdp.features_xarray()

    @property
    def graph(self) -> nx.DiGraph:
        """The controller graph.

        For a world built from a graph this is that graph. For one built by
        :meth:`from_arrays` (or a grid) a :class:`networkx.MultiDiGraph` is built on first
        access and cached: vertices ``0 .. S-1``; one edge per available pair
        ``(s, a)`` of a non-terminal state, with key ``a``, whose target is the most
        likely successor (lowest index on ties) and attributes ``action=a``,
        ``probability`` (mass on the target), ``outcomes`` (dict of the other successors)
        and ``features`` (``features[s, a]``; when the features were given as state
        features ``(S, K)`` they are the vertex attribute ``features`` instead).
        ``ControllerGraph(world.graph, goals=world.goals, discount=world.discount)``
        compiles to the same arrays, except for the features of unavailable and
        terminal pairs, which no edge carries.
        """
        if self._graph is None:
            self._graph = self._build_graph()
            logger.debug(
                "built the graph of %s: %d vertices, %d edges",
                type(self).__name__,
                self._graph.number_of_nodes(),
                self._graph.number_of_edges(),
            )
        return self._graph

    def vertex_index(self, v: Hashable) -> int:
        """The state index ``s`` of vertex ``v``.

        Raises
        ------
        WorldError
            If ``v`` is not a vertex.
        """
        if self._vertices is None:
            if is_int(v) and 0 <= v < self.n_states:
                return int(v)
            raise WorldError(
                f"{v!r} is not a vertex: expected an int state 0 <= s < {self.n_states}"
            )
        if self._index is None:
            self._index = {u: i for i, u in enumerate(self._vertices)}
        try:
            return self._index[v]
        except (KeyError, TypeError):
            raise WorldError(f"{v!r} is not a vertex of the graph") from None

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(n_states={self.n_states}, n_actions={self.n_actions}, "
            f"n_features={self.n_features}, n_goals={len(self._goal_idx)}, "
            f"discount={self.discount}, features={list(self.feature_names)})"
        )

    # --- lazy graph -----------------------------------------------------------------
    def _build_graph(self) -> nx.MultiDiGraph:
        return graph_from_mdp(self._mdp, vertex_features=self._vertex_features)
