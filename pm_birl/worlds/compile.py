"""Compiling worlds to :class:`~pm_birl.mdp.CompiledMDP`: networkx graphs and transition arrays.

:class:`~pm_birl.worlds.graph.ControllerGraph` holds a world; this module turns its two
input forms into the planner arrays and back:

* :func:`compile_graph`: a networkx graph of controllers (see :mod:`pm_birl.worlds.graph`
  for the vertex and edge attributes) to a :class:`CompiledMDP`. It checks what only a
  graph has (vertex and edge labels, ``action`` slots, ``outcomes``, goals with out-edges)
  and names the vertex or edge at fault;
* :func:`compile_arrays`: transition and feature arrays in any accepted form to a
  :class:`CompiledMDP`. It only converts (sparse or dense to CSR, state features broadcast
  over the actions, rows of terminal states dropped, the default action mask);
  :class:`CompiledMDP` is the one validation of the arrays;
* :func:`graph_from_mdp`: the networkx graph of compiled arrays, for worlds built from
  arrays;
* :func:`gymnasium_arrays`: the arrays of a tabular gymnasium environment's model
  ``env.unwrapped.P`` (duck-typed: gymnasium itself is not imported here).

Index conventions are those of :mod:`pm_birl.mdp`: state-action pair ``(s, a)`` is CSR
row ``s * A + a``.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import Any

import networkx as nx
import numpy as np
import scipy.sparse as sp

from pm_birl._validation import as_finite_float_array, is_int, is_real
from pm_birl.errors import WorldError
from pm_birl.mdp import ROW_SUM_TOL, CompiledMDP

__all__ = ["compile_arrays", "compile_graph", "graph_from_mdp", "gymnasium_arrays"]

logger = logging.getLogger(__name__)


# ---------------------------------------------------------------------------------------
# transitions given as arrays
# ---------------------------------------------------------------------------------------
def compile_arrays(
    transitions,
    features,
    discount,
    *,
    action_mask=None,
    terminal=None,
    feature_names: Sequence[str] | None = None,
    start_states=None,
) -> tuple[CompiledMDP, np.ndarray | None]:
    """The :class:`CompiledMDP` of transition and feature arrays.

    Parameters are those of :meth:`ControllerGraph.from_arrays
    <pm_birl.worlds.graph.ControllerGraph.from_arrays>`.

    Returns
    -------
    mdp : CompiledMDP
    vertex_features : ndarray, shape (S, K), or None
        The state features when ``features`` was given as ``(S, K)``.

    Raises
    ------
    WorldError
        For transitions or features of the wrong form (the shape checks between the two
        inputs), and, from :class:`CompiledMDP`, for any malformed array.
    """
    csr, S, A = _transitions_csr(transitions)
    try:
        feats = np.asarray(features)
    except ValueError:  # a ragged nesting
        raise WorldError(
            f"`features` must be an array of real numbers, got {features!r:.80}"
        ) from None
    state_features = feats.ndim == 2
    if state_features:
        if feats.shape[0] != S:
            raise WorldError(
                f"`features` of shape (S, K) must have S = {S} rows (the number of states "
                f"in `transitions`), got shape {feats.shape}"
            )
        feats = np.broadcast_to(feats[:, None, :], (S, A, feats.shape[1]))
    elif feats.ndim != 3:
        raise WorldError(
            f"`features` must be a 2-D (S, K) or 3-D (S, A, K) array, got shape {feats.shape}"
        )
    elif feats.shape[:2] != (S, A):
        raise WorldError(
            f"`features` of shape (S, A, K) must start with (S, A) = {(S, A)} like "
            f"`transitions`, got shape {feats.shape}"
        )

    term = np.zeros(S, dtype=bool) if terminal is None else np.asarray(terminal)
    valid_term = term.shape == (S,) and term.dtype == bool  # else CompiledMDP raises
    indptr, indices, probs = csr.indptr, csr.indices, csr.data
    counts = np.diff(indptr)
    if valid_term and term.any():  # rows of terminal states are ignored: drop them
        keep_row = ~np.repeat(term, A)
        keep = np.repeat(keep_row, counts)
        indices, probs = indices[keep], probs[keep]
        counts = np.where(keep_row, counts, 0)
        indptr = np.concatenate(([0], np.cumsum(counts)))
    if action_mask is None:
        action_mask = counts.reshape(S, A) > 0
        if valid_term:
            action_mask &= ~term[:, None]
    mdp = CompiledMDP(
        indptr,
        indices,
        probs,
        feats,
        discount,
        action_mask=action_mask,
        terminal=terminal,
        feature_names=feature_names,
        start_states=start_states,
    )
    logger.debug("compiled transition arrays: %r", mdp)
    return mdp, (mdp.features[:, 0, :] if state_features else None)


def _transitions_csr(transitions) -> tuple[sp.csr_array, int, int]:
    """``transitions`` in any accepted form as a float CSR of shape (S*A, S), zeros dropped."""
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
    m.eliminate_zeros()
    return m, S, A


# ---------------------------------------------------------------------------------------
# compiling a networkx graph
# ---------------------------------------------------------------------------------------
def _edge_name(u, v, key, multi: bool) -> str:
    return f"({u!r}, {v!r}, key={key!r})" if multi else f"({u!r}, {v!r})"


def _probability(value, what: str) -> float:
    if not is_real(value) or not 0.0 <= value <= 1.0:
        raise WorldError(f"{what} must be a finite number in [0, 1], got {value!r}")
    return float(value)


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


def compile_graph(
    graph: nx.DiGraph,
    *,
    discount,
    goals,
    feature_names,
    start_states,
) -> tuple[CompiledMDP, list, np.ndarray]:
    """The :class:`CompiledMDP` of a networkx graph of controllers.

    Parameters are those of :class:`~pm_birl.worlds.graph.ControllerGraph`; the vertex and
    edge attributes are described in :mod:`pm_birl.worlds.graph`.

    Returns
    -------
    mdp : CompiledMDP
        State ``s`` is ``vertices[s]``; row ``s * A + a`` holds the outcomes of the
        controller with slot ``a`` at that vertex.
    vertices : list
        ``list(graph.nodes)``.
    goals : ndarray of int64, shape (n_goals,)
        State indices of the goals, increasing.

    Raises
    ------
    WorldError
        Naming the vertex or edge at fault; the arrays are then validated by
        :class:`CompiledMDP` through :func:`compile_arrays`.
    """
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
    first: list[tuple[int, str]] = []  # (K, where) of the first feature vector

    def features_of(value, where: str) -> np.ndarray:
        f = _feature_vector(value, where)
        if not first:
            first.append((f.shape[0], where))
        elif f.shape[0] != first[0][0]:
            raise WorldError(
                f"`features` of {where} have length {f.shape[0]}, but those of {first[0][1]} "
                f"have length {first[0][0]}; every feature vector must have the same length"
            )
        return f

    vfeat = {
        i: features_of(data["features"], f"vertex {v!r}")
        for i, (v, data) in enumerate(graph.nodes(data=True))
        if data.get("features") is not None
    }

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
            if not is_int(a) or a < 0:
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
        edge_feats.append((s, a, features_of(f, f"edge {name}")))
    if not first:
        raise WorldError(
            "no vertex or edge of `graph` has a `features` attribute; give each controller "
            "(edge) or its source vertex a 1-D `features` array"
        )

    features = np.zeros((S, A, first[0][0]))
    for i, f in vfeat.items():
        features[i] = f
    for s, a, f in edge_feats:
        features[s, a] = f
    mask = np.zeros((S, A), dtype=bool)
    for j, (u, *_rest) in enumerate(edges):
        mask[index[u], slots[j]] = True

    transitions = sp.coo_array((vals, (rows, cols)), shape=(S * A, S))
    starts = None
    if start_states is not None:
        starts = np.array([lookup(v, "start state") for v in start_states], dtype=np.int64)
    mdp, _ = compile_arrays(
        transitions,
        features,
        discount,
        action_mask=mask,
        terminal=term,
        feature_names=feature_names,
        start_states=starts,
    )
    return mdp, vertices, np.flatnonzero(term)


def _out_edges(graph: nx.DiGraph, u, multi: bool):
    if multi:
        yield from graph.out_edges(u, keys=True, data=True)
    else:
        for a, b, d in graph.out_edges(u, data=True):
            yield a, b, None, d


def graph_from_mdp(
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


# ---------------------------------------------------------------------------------------
# tabular gymnasium environments
# ---------------------------------------------------------------------------------------
#: Action names of the tabular toy-text environments, by the class of ``env.unwrapped``.
GYMNASIUM_ACTION_NAMES: dict[str, tuple[str, ...]] = {
    "FrozenLakeEnv": ("left", "down", "right", "up"),
    "CliffWalkingEnv": ("up", "right", "down", "left"),
    "TaxiEnv": ("south", "north", "east", "west", "pickup", "dropoff"),
}

#: The named feature sets of :func:`gymnasium_arrays`.
GYMNASIUM_FEATURES = ("arrival", "reward", "state")


def _gymnasium_model(env) -> tuple[Mapping, Any]:
    """``env.unwrapped.P`` and ``env.unwrapped``, or a WorldError saying what is missing."""
    unwrapped = getattr(env, "unwrapped", env)
    P = getattr(unwrapped, "P", None)
    if not isinstance(P, Mapping | Sequence) or not len(P):
        raise WorldError(
            f"`env` ({type(env).__name__}) has no tabular model `env.unwrapped.P`; expected "
            "P[s][a] = [(probability, next_state, reward, terminated), ...] as the toy-text "
            "environments (FrozenLake, CliffWalking, Taxi) have"
        )
    return P, unwrapped


def gymnasium_arrays(env, *, features="arrival") -> dict[str, Any]:
    """The transition and feature arrays of a tabular gymnasium environment.

    Parameters
    ----------
    env : gymnasium.Env
        An environment whose ``env.unwrapped.P[s][a]`` is a list of
        ``(probability, next_state, reward, terminated)`` outcomes, for states
        ``0 .. S-1`` and actions ``0 .. A-1``.
    features : str, sequence of str, or array_like
        See :meth:`ControllerGraph.from_gymnasium
        <pm_birl.worlds.graph.ControllerGraph.from_gymnasium>`.

    Returns
    -------
    dict
        ``transitions`` (sparse, shape ``(S' * A, S')``), ``features`` (``(S', A, K)``),
        ``terminal`` (``(S',)`` bool), ``feature_names`` (``K`` str or None),
        ``start_states`` (int array or None), ``action_names`` (``A`` str or None) and
        ``sink`` (bool: whether state ``S`` was added), with ``S' = S`` or ``S + 1``.

    Raises
    ------
    WorldError
        For an environment without ``P``, a malformed outcome (naming ``P[s][a]`` and the
        entry), a next state outside ``0 .. S-1``, states with different numbers of
        actions, or features of the wrong form.
    """
    P, unwrapped = _gymnasium_model(env)
    S = len(P)
    try:
        states = sorted(P.keys()) if isinstance(P, Mapping) else list(range(S))
    except TypeError:
        states = None
    if states != list(range(S)):
        raise WorldError(
            f"`env.unwrapped.P` must be indexed by the states 0 .. {S - 1}, got keys "
            f"{list(P.keys())[:5] if isinstance(P, Mapping) else '?'}"
        )
    A = len(P[0])
    rows: list[int] = []
    cols: list[int] = []
    probs: list[float] = []
    rewards: list[float] = []
    ended: list[bool] = []
    for s in range(S):
        acts = P[s]
        if len(acts) != A:
            raise WorldError(
                f"`env.unwrapped.P`[{s}] has {len(acts)} actions but P[0] has {A}; every state "
                "must list the same actions"
            )
        for a in range(A):
            try:
                outcomes = acts[a]
            except (KeyError, IndexError):
                raise WorldError(f"`env.unwrapped.P`[{s}] has no action {a}") from None
            for entry in outcomes:
                ok = isinstance(entry, Sequence) and len(entry) == 4
                if ok:
                    p, nxt, r, term = entry
                    ok = is_real(p) and is_int(nxt) and is_real(r)
                if not ok:
                    raise WorldError(
                        f"`env.unwrapped.P`[{s}][{a}] holds {entry!r:.80}; each outcome must be "
                        "(probability, next_state, reward, terminated)"
                    )
                if not 0 <= nxt < S:
                    raise WorldError(
                        f"`env.unwrapped.P`[{s}][{a}] leads to state {nxt!r}, outside 0 .. {S - 1}"
                    )
                rows.append(s * A + a)
                cols.append(int(nxt))
                probs.append(float(p))
                rewards.append(float(r))
                ended.append(bool(term))
    rows_a = np.asarray(rows, dtype=np.int64)
    cols_a = np.asarray(cols, dtype=np.int64)
    probs_a = np.asarray(probs, dtype=np.float64)
    ended_a = np.asarray(ended, dtype=bool)
    # a state is terminal when every outcome reaching it ends the episode (FrozenLake's holes
    # and goal); an ending outcome into a state that others reach without ending (Taxi's
    # drop-off) goes to one added absorbing state S instead
    reached = np.zeros(S, dtype=bool)
    reached[cols_a] = True
    continues = np.zeros(S, dtype=bool)
    continues[cols_a[~ended_a]] = True
    terminal = reached & ~continues
    source_state = rows_a // A
    live_row = ~terminal[source_state]
    redirect = ended_a & continues[cols_a] & live_row
    sink = bool(redirect.any())
    n = S + 1 if sink else S
    cols_a = np.where(redirect, S, cols_a)
    terminal = np.concatenate([terminal, [True]]) if sink else terminal
    transitions = sp.coo_array(
        (probs_a[live_row], (rows_a[live_row], cols_a[live_row])), shape=(n * A, n)
    )
    # expected immediate reward and arrival probabilities of the live rows
    exp_reward = np.zeros(n * A)
    np.add.at(exp_reward, rows_a[live_row], probs_a[live_row] * np.asarray(rewards)[live_row])
    live_states = ~terminal

    def named(kind: str) -> tuple[np.ndarray, list[str]]:
        if kind == "reward":
            return exp_reward.reshape(n, A, 1), ["reward"]
        if kind == "state":
            idx = np.flatnonzero(live_states)
            f = np.zeros((n, A, idx.size))
            f[idx, :, np.arange(idx.size)] = 1.0
            return f, [f"in_{s}" for s in idx]
        arrival = sp.coo_array(
            (probs_a[live_row], (rows_a[live_row], cols_a[live_row])), shape=(n * A, n)
        ).toarray()
        names = [f"arrive_{s}" for s in range(S)] + (["arrive_end"] if sink else [])
        return arrival.reshape(n, A, n), names

    kinds = [features] if isinstance(features, str) else features
    if isinstance(kinds, list | tuple) and kinds and all(isinstance(k, str) for k in kinds):
        unknown = [k for k in kinds if k not in GYMNASIUM_FEATURES]
        if unknown or len(set(kinds)) != len(kinds):
            raise WorldError(
                f"`features` = {features!r}: expected one or several distinct names of "
                f"{GYMNASIUM_FEATURES}, or an array of shape (S, K) or (S, A, K) with "
                f"(S, A) = ({S}, {A})"
            )
        parts = [named(k) for k in kinds]
        feats = np.concatenate([f for f, _ in parts], axis=-1)
        names: list[str] | None = [name for _, ns in parts for name in ns]
    else:
        feats = as_finite_float_array("features", features, ndim=(2, 3), error=WorldError)
        if feats.shape[0] not in (S, n) or (feats.ndim == 3 and feats.shape[1] != A):
            raise WorldError(
                f"`features` must have shape (S, K) or (S, A, K) with (S, A) = ({S}, {A}), "
                f"one row per state of the environment, got shape {feats.shape}"
            )
        if feats.ndim == 2:
            feats = np.broadcast_to(feats[:, None, :], (feats.shape[0], A, feats.shape[1]))
        if feats.shape[0] == S and sink:  # the added absorbing state has no features
            feats = np.concatenate([feats, np.zeros((1, *feats.shape[1:]))])
        names = None
    distrib = getattr(unwrapped, "initial_state_distrib", None)
    starts = None
    if distrib is not None and np.shape(distrib) == (S,):
        starts = np.flatnonzero(np.asarray(distrib) > 0)
        starts = starts[~terminal[starts]] if starts.size else None
        if starts is not None and not starts.size:
            starts = None
    return {
        "transitions": transitions,
        "features": feats,
        "terminal": terminal,
        "feature_names": names,
        "start_states": starts,
        "action_names": GYMNASIUM_ACTION_NAMES.get(type(unwrapped).__name__),
        "sink": sink,
    }
