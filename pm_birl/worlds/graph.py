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
import numbers
from collections.abc import Hashable, Iterable, Mapping, Sequence
from typing import Any

import networkx as nx
import numpy as np
import scipy.sparse as sp
import xarray as xr

from pm_birl._validation import as_finite_float_array, check_discount
from pm_birl.errors import WorldError
from pm_birl.mdp import ROW_SUM_TOL, CompiledMDP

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
        mdp, vertices, goal_idx = _compile_graph(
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
            For non-finite or out-of-range entries, rows not summing to 1, shape
            mismatches, a non-terminal state without available action, or an
            ``action_mask`` that disagrees with the rows.
        """
        discount = check_discount(discount, error=WorldError)
        csr, S, A = _transitions_csr(transitions)
        feats = as_finite_float_array("features", features, ndim=(2, 3), error=WorldError)
        vertex_features = None
        if feats.ndim == 2:
            if feats.shape[0] != S:
                raise WorldError(
                    f"`features` of shape (S, K) must have S = {S} rows (the number of states "
                    f"in `transitions`), got shape {feats.shape}"
                )
            vertex_features = feats
            feats = np.broadcast_to(feats[:, None, :], (S, A, feats.shape[1]))
        elif feats.shape[:2] != (S, A):
            raise WorldError(
                f"`features` of shape (S, A, K) must start with (S, A) = {(S, A)} like "
                f"`transitions`, got shape {feats.shape}"
            )

        if terminal is None:
            term = np.zeros(S, dtype=bool)
        else:
            term = np.asarray(terminal)
            if term.shape != (S,) or term.dtype != bool:
                raise WorldError(
                    f"`terminal` must be a boolean array of shape (S,) = ({S},), "
                    f"got {term.dtype} array of shape {term.shape}"
                )
        indptr, indices, probs = csr.indptr, csr.indices, csr.data
        counts = np.diff(indptr)
        if term.any():  # drop the rows of terminal states
            keep_row = ~np.repeat(term, A)
            keep = np.repeat(keep_row, counts)
            indices, probs = indices[keep], probs[keep]
            counts = np.where(keep_row, counts, 0)
            indptr = np.concatenate(([0], np.cumsum(counts)))
        counts = counts.reshape(S, A)
        nonempty = counts > 0

        if action_mask is None:
            mask = nonempty & ~term[:, None]
        else:
            mask = np.asarray(action_mask)
            if mask.shape != (S, A) or mask.dtype != bool:
                raise WorldError(
                    f"`action_mask` must be a boolean array of shape (S, A) = {(S, A)}, "
                    f"got {mask.dtype} array of shape {mask.shape}"
                )
            missing = mask & ~nonempty & ~term[:, None]
            if missing.any():
                s, a = (int(i) for i in np.argwhere(missing)[0])
                raise WorldError(
                    f"`action_mask`[{s}, {a}] is True but `transitions` row P[{s}, {a}, :] is "
                    "all zero: an available action needs an outcome distribution summing to 1"
                )
            stray = ~mask & nonempty
            if stray.any():
                s, a = (int(i) for i in np.argwhere(stray)[0])
                raise WorldError(
                    f"`action_mask`[{s}, {a}] is False but `transitions` row P[{s}, {a}, :] has "
                    f"{int(counts[s, a])} non-zero entries; the row of an unavailable action "
                    "must be all zero"
                )
        rows = np.repeat(np.arange(S * A), counts.ravel())
        sums = np.bincount(rows, weights=probs, minlength=S * A).reshape(S, A)
        wrong = mask & ~term[:, None] & (np.abs(sums - 1.0) > ROW_SUM_TOL)
        if wrong.any():
            s, a = (int(i) for i in np.argwhere(wrong)[0])
            raise WorldError(
                f"`transitions` row P[{s}, {a}, :] sums to {sums[s, a]:.12g}; each available "
                f"action's row must sum to 1 (tolerance {ROW_SUM_TOL})"
            )
        dead = ~term & ~mask.any(axis=1)
        if dead.any():
            s = int(np.flatnonzero(dead)[0])
            raise WorldError(
                f"state {s} has no available action (every `transitions` row P[{s}, a, :] is "
                "zero) and is not `terminal`; give it an action or mark it terminal"
            )
        mdp = CompiledMDP(
            indptr=indptr,
            indices=indices,
            probs=probs,
            features=feats,
            discount=discount,
            action_mask=mask,
            terminal=term,
            feature_names=feature_names,
            start_states=start_states,
        )
        obj = ControllerGraph.__new__(ControllerGraph)
        obj._setup(mdp, goals=np.flatnonzero(term), vertex_features=vertex_features)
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
            if isinstance(v, numbers.Integral) and not isinstance(v, bool):
                if 0 <= int(v) < self.n_states:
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
        return _graph_from_mdp(self._mdp, vertex_features=self._vertex_features)


# ---------------------------------------------------------------------------------------
# compiling a networkx graph
# ---------------------------------------------------------------------------------------
def _edge_name(u, v, key, multi: bool) -> str:
    return f"({u!r}, {v!r}, key={key!r})" if multi else f"({u!r}, {v!r})"


def _probability(value, what: str) -> float:
    if isinstance(value, bool):
        raise WorldError(f"{what} must be a number in [0, 1], got {value!r}")
    try:
        p = float(value)
    except (TypeError, ValueError):
        raise WorldError(f"{what} must be a number in [0, 1], got {value!r}") from None
    if not np.isfinite(p) or not (0.0 <= p <= 1.0):
        raise WorldError(f"{what} must be a finite number in [0, 1], got {value!r}")
    return p


def _feature_vector(value, where: str) -> np.ndarray:
    try:
        f = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise WorldError(
            f"`features` of {where} must be a 1-D array of K floats, got {value!r:.80}"
        ) from None
    if f.ndim != 1 or f.shape[0] == 0:
        raise WorldError(
            f"`features` of {where} must be a 1-D array of K >= 1 floats, got shape {f.shape}"
        )
    bad = ~np.isfinite(f)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise WorldError(
            f"`features` of {where} must be finite, but features[{k}] = {f[k]} "
            f"(expected a 1-D array of K finite floats)"
        )
    return f


def _compile_graph(
    graph: nx.DiGraph,
    *,
    discount,
    goals,
    feature_names,
    start_states,
) -> tuple[CompiledMDP, list, np.ndarray]:
    discount = check_discount(discount, error=WorldError)
    vertices = list(graph.nodes)
    if not vertices:
        raise WorldError("`graph` has no vertices; a world needs at least one state")
    S = len(vertices)
    index = {v: i for i, v in enumerate(vertices)}
    multi = graph.is_multigraph()

    def lookup(v, what: str) -> int:
        try:
            return index[v]
        except (KeyError, TypeError):
            raise WorldError(f"{what} {v!r} is not a vertex of `graph`") from None

    # goals
    if isinstance(goals, str):
        goals = [goals]
    if isinstance(start_states, str):
        start_states = [start_states]
    term = np.zeros(S, dtype=bool)
    for g in [] if goals is None else goals:
        i = lookup(g, "goal")
        if graph.out_degree(g) > 0:
            out = [_edge_name(*e[:3], multi) for e in _out_edges(graph, g, multi)][:3]
            raise WorldError(
                f"goal {g!r} has {graph.out_degree(g)} outgoing edge(s) {', '.join(out)}; a goal "
                "is terminal (the episode ends there) and must have no outgoing edge"
            )
        term[i] = True
    for i, v in enumerate(vertices):
        if not term[i] and graph.out_degree(v) == 0:
            raise WorldError(
                f"vertex {v!r} has no outgoing edge and is not a goal; give it a controller "
                "(an edge) or list it in `goals`"
            )

    # vertex features
    K: int | None = None
    k_source = ""
    vfeat: dict[int, np.ndarray] = {}
    for i, (v, data) in enumerate(graph.nodes(data=True)):
        if data.get("features") is not None:
            f = _feature_vector(data["features"], f"vertex {v!r}")
            if K is None:
                K, k_source = f.shape[0], f"vertex {v!r}"
            elif f.shape[0] != K:
                raise WorldError(
                    f"`features` of vertex {v!r} have length {f.shape[0]}, but those of "
                    f"{k_source} have length {K}; every feature vector must have the same length"
                )
            vfeat[i] = f

    # edges: (u, v, key, data) in out-edge order of each vertex
    edges = [e for u in vertices for e in _out_edges(graph, u, multi)]
    with_action = [e for e in edges if "action" in e[3]]
    if with_action and len(with_action) != len(edges):
        lacking = next(e for e in edges if "action" not in e[3])
        having = with_action[0]
        raise WorldError(
            f"edge {_edge_name(*lacking[:3], multi)} has no `action` attribute but edge "
            f"{_edge_name(*having[:3], multi)} has one; give every edge an int `action` slot "
            "or none (then slots follow the out-edge order of each vertex)"
        )
    slots = np.empty(len(edges), dtype=np.int64)
    seen: dict[tuple[int, int], tuple] = {}
    next_slot = np.zeros(S, dtype=np.int64)
    for j, (u, v, k, d) in enumerate(edges):
        s = index[u]
        if with_action:
            a = d["action"]
            if not isinstance(a, numbers.Integral) or isinstance(a, bool) or a < 0:
                raise WorldError(
                    f"edge {_edge_name(u, v, k, multi)} has `action` = {a!r}; expected an int "
                    "slot >= 0"
                )
            a = int(a)
            if (s, a) in seen:
                raise WorldError(
                    f"edges {_edge_name(*seen[(s, a)], multi)} and {_edge_name(u, v, k, multi)} "
                    f"both have `action` = {a} at vertex {u!r}; slots must be unique per source"
                )
            seen[(s, a)] = (u, v, k)
        else:
            a = int(next_slot[s])
            next_slot[s] += 1
        slots[j] = a
    A = int(slots.max()) + 1 if len(edges) else 1

    rows: list[int] = []
    cols: list[int] = []
    vals: list[float] = []
    edge_feats: list[tuple[int, int, np.ndarray]] = []
    for j, (u, v, k, d) in enumerate(edges):
        s, a, t = index[u], int(slots[j]), index[v]
        name = _edge_name(u, v, k, multi)
        r = s * A + a
        p = _probability(d.get("probability", 1.0), f"`probability` of edge {name}")
        outcomes = d.get("outcomes")
        rows.append(r)
        cols.append(t)
        vals.append(p)
        if outcomes is None:
            if p < 1.0:  # a failed controller leaves the robot where it was
                rows.append(r)
                cols.append(s)
                vals.append(1.0 - p)
        else:
            if not isinstance(outcomes, Mapping):
                raise WorldError(
                    f"`outcomes` of edge {name} must be a dict {{vertex: probability}}, "
                    f"got {type(outcomes).__name__}"
                )
            total = p
            for w, q in outcomes.items():
                tw = lookup(w, f"`outcomes` of edge {name}: key")
                q = _probability(q, f"`outcomes`[{w!r}] of edge {name}")
                rows.append(r)
                cols.append(tw)
                vals.append(q)
                total += q
            if abs(total - 1.0) > ROW_SUM_TOL:
                raise WorldError(
                    f"edge {name}: `probability` = {p!r} plus `outcomes` {dict(outcomes)!r} "
                    f"sum to {total:.12g}; they must sum to 1 (the outcomes hold the mass "
                    "1 - probability of a failed controller)"
                )
        f = d.get("features")
        if f is None:
            if s not in vfeat:
                raise WorldError(
                    f"edge {name} has no `features` attribute and neither has its source "
                    f"vertex {u!r}; give the edge or the vertex a 1-D `features` array"
                )
            continue
        f = _feature_vector(f, f"edge {name}")
        if K is None:
            K, k_source = f.shape[0], f"edge {name}"
        elif f.shape[0] != K:
            raise WorldError(
                f"`features` of edge {name} have length {f.shape[0]}, but those of {k_source} "
                f"have length {K}; every feature vector must have the same length"
            )
        edge_feats.append((s, a, f))
    if K is None:
        raise WorldError(
            "no vertex or edge of `graph` has a `features` attribute; give each controller "
            "(edge) or its source vertex a 1-D `features` array"
        )

    features = np.zeros((S, A, K))
    for i, f in vfeat.items():
        features[i] = f
    for s, a, f in edge_feats:
        features[s, a] = f
    mask = np.zeros((S, A), dtype=bool)
    for j, (u, *_rest) in enumerate(edges):
        mask[index[u], slots[j]] = True

    indptr, indices, probs = _csr_arrays(
        np.asarray(rows, dtype=np.int64),
        np.asarray(cols, dtype=np.int64),
        np.asarray(vals, dtype=np.float64),
        (S * A, S),
    )
    starts = None
    if start_states is not None:
        starts = np.array([lookup(v, "start state") for v in start_states], dtype=np.int64)
    mdp = CompiledMDP(
        indptr=indptr,
        indices=indices,
        probs=probs,
        features=features,
        discount=discount,
        action_mask=mask,
        terminal=term,
        feature_names=feature_names,
        start_states=starts,
    )
    logger.debug("compiled a controller graph: %r", mdp)
    return mdp, vertices, np.flatnonzero(term)


def _out_edges(graph: nx.DiGraph, u, multi: bool):
    if multi:
        yield from graph.out_edges(u, keys=True, data=True)
    else:
        for a, b, d in graph.out_edges(u, data=True):
            yield a, b, None, d


def _csr_arrays(
    rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Canonical CSR arrays (duplicates summed, indices sorted, zeros dropped) from COO."""
    m = sp.coo_array((vals, (rows, cols)), shape=shape).tocsr()
    m.sum_duplicates()
    m.eliminate_zeros()
    return m.indptr.astype(np.int64), m.indices.astype(np.int64), m.data


# ---------------------------------------------------------------------------------------
# transitions given as arrays
# ---------------------------------------------------------------------------------------
def _transitions_csr(transitions) -> tuple[sp.csr_array, int, int]:
    """``transitions`` in any accepted form as a canonical float CSR of shape (S*A, S)."""
    if sp.issparse(transitions):
        R, S = transitions.shape
        if S == 0 or R == 0 or R % S:
            raise WorldError(
                f"sparse `transitions` must have shape (S * A, S) with row s * A + a, got "
                f"shape {transitions.shape} ({R} rows is not a positive multiple of {S})"
            )
        A = R // S
        m = sp.csr_array(transitions, dtype=np.float64, copy=True)
    elif isinstance(transitions, list | tuple):
        if not transitions:
            raise WorldError("`transitions` as a list must hold A >= 1 arrays of shape (S, S)")
        A = len(transitions)
        parts = []
        S = None
        for a, Pa in enumerate(transitions):
            if not sp.issparse(Pa):
                Pa = as_finite_float_array(f"transitions[{a}]", Pa, ndim=2, error=WorldError)
            if Pa.shape[0] != Pa.shape[1] or (S is not None and Pa.shape[0] != S):
                want = "(S, S)" if S is None else f"(S, S) = {(S, S)}"
                raise WorldError(
                    f"`transitions`[{a}] must have shape {want}, one row per state, got "
                    f"shape {Pa.shape}"
                )
            S = Pa.shape[0]
            parts.append(sp.coo_array(Pa, dtype=np.float64))
        if S == 0:
            raise WorldError("`transitions` must have at least one state")
        rows = np.concatenate([p.row.astype(np.int64) * A + a for a, p in enumerate(parts)])
        cols = np.concatenate([p.col.astype(np.int64) for p in parts])
        vals = np.concatenate([p.data for p in parts])
        m = sp.coo_array((vals, (rows, cols)), shape=(S * A, S)).tocsr()
    else:
        P = as_finite_float_array("transitions", transitions, ndim=3, error=WorldError)
        S, A, S2 = P.shape
        if S2 != S or S == 0 or A == 0:
            raise WorldError(
                f"dense `transitions` must have shape (S, A, S) with S, A >= 1, got {P.shape}"
            )
        m = sp.csr_array(P.reshape(S * A, S))
    m.sum_duplicates()
    data = m.data
    bad = ~np.isfinite(data)
    if bad.any() or (data < 0).any() or (data > 1.0 + ROW_SUM_TOL).any():
        j = int(np.flatnonzero(bad | (data < 0) | (data > 1.0 + ROW_SUM_TOL))[0])
        r = int(np.searchsorted(m.indptr, j, side="right") - 1)
        raise WorldError(
            f"`transitions` entry P[{r // A}, {r % A}, {int(m.indices[j])}] = {float(data[j])} is "
            "not a probability: expected a finite number in [0, 1]"
        )
    m.eliminate_zeros()
    return m, S, A


def _graph_from_mdp(
    mdp: CompiledMDP,
    *,
    vertex_features: np.ndarray | None = None,
    targets: np.ndarray | None = None,
    edge_key=None,
    vertex_attrs=None,
) -> nx.MultiDiGraph:
    """The controller graph of compiled arrays (vertices ``0..S-1``); see ``graph``.

    ``targets[s, a]`` (optional) picks the edge target of each pair, ``edge_key(a)`` its
    key, ``vertex_attrs(s)`` extra vertex attributes.
    """
    S, A = mdp.n_states, mdp.n_actions
    G = nx.MultiDiGraph()
    for s in range(S):
        attrs: dict[str, Any] = {} if vertex_attrs is None else dict(vertex_attrs(s))
        if vertex_features is not None:
            attrs["features"] = np.array(vertex_features[s])
        G.add_node(s, **attrs)
    indptr, indices, probs = mdp.indptr, mdp.indices, mdp.probs
    for s in np.flatnonzero(~mdp.terminal):
        s = int(s)
        for a in np.flatnonzero(mdp.action_mask[s]):
            a = int(a)
            lo, hi = indptr[s * A + a], indptr[s * A + a + 1]
            succ, p = indices[lo:hi], probs[lo:hi]
            t = int(succ[np.argmax(p)]) if targets is None else int(targets[s, a])
            on = succ == t
            attrs = {
                "action": a,
                "probability": float(p[on].sum()),
                "outcomes": {int(x): float(q) for x, q in zip(succ[~on], p[~on], strict=True)},
            }
            if vertex_features is None:
                attrs["features"] = np.array(mdp.features[s, a])
            G.add_edge(s, t, key=a if edge_key is None else edge_key(a), **attrs)
    return G
