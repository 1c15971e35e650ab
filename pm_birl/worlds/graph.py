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
from pm_birl.worlds.compile import (
    compile_arrays,
    compile_graph,
    graph_from_mdp,
    gymnasium_arrays,
)

__all__ = ["ControllerGraph", "GYM_INSTALL_HINT"]

logger = logging.getLogger(__name__)

#: What :meth:`ControllerGraph.from_gymnasium` says when gymnasium is missing.
GYM_INSTALL_HINT = "pip install pm_birl[gym]"

#: How many labels an error message lists before it says how many there are.
_LABELS_SHOWN = 8


def _check_action_names(action_names, n_actions: int) -> tuple[str, ...] | None:
    """``action_names`` as ``A`` distinct non-empty strings, or None."""
    if action_names is None:
        return None
    names = [action_names] if isinstance(action_names, str) else list(action_names)
    if (
        len(names) != n_actions
        or len(set(names)) != n_actions
        or not all(isinstance(n, str) and n for n in names)
    ):
        raise WorldError(
            f"`action_names` must be {n_actions} distinct non-empty strings (one per action "
            f"slot), got {action_names!r:.120}"
        )
    return tuple(names)


def format_labels(labels: Sequence, *, shown: int = _LABELS_SHOWN) -> str:
    """``labels`` for an error message: the first ``shown`` and how many there are in all."""
    labels = list(labels)
    head = ", ".join(repr(x) for x in labels[:shown])
    if len(labels) > shown:
        return f"{head}, ... ({len(labels)} in all)"
    return head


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
    action_names : sequence of str, optional
        ``A`` distinct names of the action slots (the models' ``action`` coords, and labels
        that :meth:`~pm_birl.Demonstrations.from_dataframe` maps to slots); the slots
        ``0 .. A-1`` by default.

    Raises
    ------
    TypeError
        If ``graph`` is not a directed networkx graph.
    WorldError
        For a malformed graph: non-finite features or probabilities, probabilities outside
        ``[0, 1]`` or not summing to 1, a non-goal vertex with no outgoing edge, a goal
        with one, inconsistent feature lengths, unknown vertices in ``outcomes``,
        ``goals`` or ``start_states``, bad or duplicate ``action`` slots, a discount
        outside ``[0, 1)``, or ``action_names`` that are not ``A`` distinct strings. The
        message names the vertex or edge and the bad value.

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
        action_names: Sequence[str] | None = None,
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
        self._setup(
            mdp,
            goals=goal_idx,
            vertices=vertices,
            graph=graph,
            action_names=_check_action_names(action_names, mdp.n_actions),
        )

    # --- construction helpers -----------------------------------------------------------
    def _setup(
        self,
        mdp: CompiledMDP,
        *,
        goals: np.ndarray,
        vertices: list | None = None,
        graph: nx.DiGraph | None = None,
        vertex_features: np.ndarray | None = None,
        action_names: tuple[str, ...] | None = None,
    ) -> None:
        """Store the compiled arrays; ``vertices=None`` means the vertices are ``0..S-1``."""
        self._action_names = action_names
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
        action_names: Sequence[str] | None = None,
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
        action_names : sequence of str, optional
            ``A`` distinct names of the action slots; the slots ``0 .. A-1`` by default.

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
        obj._setup(
            mdp,
            goals=np.flatnonzero(mdp.terminal),
            vertex_features=vertex_features,
            action_names=_check_action_names(action_names, mdp.n_actions),
        )
        logger.debug("ControllerGraph.from_arrays: %r", mdp)
        return obj

    @classmethod
    def from_gymnasium(
        cls,
        env,
        *,
        features="arrival",
        discount: float = 0.95,
        feature_names: Sequence[str] | None = None,
        action_names: Sequence[str] | None = None,
        make_kwargs: dict | None = None,
    ) -> ControllerGraph:
        """Build the world of a tabular gymnasium environment from its model ``env.unwrapped.P``.

        ``P[s][a]`` is a list of ``(probability, next_state, reward, terminated)``
        outcomes, as the toy-text environments FrozenLake, CliffWalking and Taxi have.
        State ``s`` and action slot ``a`` of the world are the environment's own
        (observations and actions of :class:`gymnasium.spaces.Discrete` spaces), so
        recorded episodes index the world directly.

        Parameters
        ----------
        env : gymnasium.Env or str
            The environment, or its id for :func:`gymnasium.make` (then gymnasium is
            imported; install it with ``pip install pm_birl[gym]``).
        features : str, sequence of str, or array_like
            The reward features ``phi(s, a)``:

            * ``"arrival"`` (the default): ``phi_k(s, a) = P(s' = k | s, a)``, one feature per
              state (named ``"arrive_k"``): ``w[k]`` is the reward of arriving in state
              ``k``. It can express any reward of the state reached, such as FrozenLake's
              goal and holes, which a feature of the current state cannot (terminal states
              take no action, so their own features never count; a goal's reward belongs
              on the transitions into it).
            * ``"reward"``: one feature, the expected immediate reward
              ``sum P(s' | s, a) r(s, a, s')`` of the environment (named ``"reward"``):
              ``w`` is then how strongly the demonstrator follows the environment's reward.
            * ``"state"``: one-hot indicators of the current non-terminal state (named
              ``"in_s"``).
            * several of these names, concatenated in the order given, e.g.
              ``("reward", "state")``.
            * an array of shape ``(S, K)`` (state features) or ``(S, A, K)``, ``features[s,
              a, k]`` with ``(S, A)`` the environment's; name them with ``feature_names``.

            The one-hot sets sum to 1 over the features for every pair, so that the
            likelihood hardly constrains ``sum(w)``: fit them with the low-rank mass matrix
            (``pm_birl.fit``'s default).
        discount : float, default 0.95
            Discount factor in ``[0, 1)``.
        feature_names : sequence of str, optional
            ``K`` distinct names; the names above for named features, ``"f0", ...`` for
            an array.
        action_names : sequence of str, optional
            ``A`` distinct names of the actions; FrozenLake's ``("left", "down", "right",
            "up")``, CliffWalking's ``("up", "right", "down", "left")`` and Taxi's
            ``("south", "north", "east", "west", "pickup", "dropoff")`` are known, other
            environments' slots are ``0 .. A-1``.
        make_kwargs : dict, optional
            Keyword arguments of :func:`gymnasium.make` when ``env`` is an id, e.g.
            ``{"map_name": "4x4", "is_slippery": True}``.

        Returns
        -------
        ControllerGraph
            Whose vertices are the ints ``0 .. S-1`` (``0 .. S``, see Notes). A state is
            terminal when every outcome that reaches it has ``terminated`` True
            (FrozenLake's holes and goal, CliffWalking's goal); terminal states take no
            action and have value 0. Episodes start in the states of
            ``env.unwrapped.initial_state_distrib`` where the environment has one.

        Raises
        ------
        ImportError
            If ``env`` is an id and gymnasium is not installed (the message says
            ``pip install pm_birl[gym]``).
        WorldError
            For an environment without a tabular ``P``, a malformed outcome (the state,
            action and entry named), unknown feature names, features of the wrong shape,
            or bad ``feature_names`` / ``action_names`` / ``discount``.

        Notes
        -----
        Where an outcome ends the episode in a state that other outcomes reach without
        ending it (Taxi's successful drop-off), the episode's end cannot be a property
        of that state: such outcomes lead instead to one added absorbing terminal state
        ``S`` (the last state, named ``"arrive_end"`` among the arrival features, with
        features 0). The environment's own states keep their indices.

        Examples
        --------
        >>> import gymnasium as gym  # doctest: +SKIP
        >>> env = gym.make("FrozenLake-v1", map_name="4x4", is_slippery=True)  # doctest: +SKIP
        >>> world = ControllerGraph.from_gymnasium(env, discount=0.95)  # doctest: +SKIP
        >>> world.n_states, world.n_actions, world.action_names  # doctest: +SKIP
        (16, 4, ('left', 'down', 'right', 'up'))
        """
        if isinstance(env, str):
            env = _make_gymnasium(env, make_kwargs)
        elif make_kwargs is not None:
            raise WorldError(
                "`make_kwargs` applies only when `env` is an environment id (str); got an "
                f"environment of type {type(env).__name__}"
            )
        arrays = gymnasium_arrays(env, features=features)
        names = feature_names if feature_names is not None else arrays["feature_names"]
        world = cls.from_arrays(
            arrays["transitions"],
            arrays["features"],
            discount,
            terminal=arrays["terminal"],
            feature_names=names,
            start_states=arrays["start_states"],
            action_names=action_names if action_names is not None else arrays["action_names"],
        )
        logger.debug("ControllerGraph.from_gymnasium(%s): %r", type(env).__name__, world)
        return world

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
    def action_names(self) -> tuple[str, ...] | None:
        """Names of the action slots ``0 .. A-1``, or None when the slots are unnamed."""
        return self._action_names

    @property
    def state_labels(self) -> list:
        """The label of each state, ``state_labels[s]``: its vertex.

        :meth:`state_index` maps a label back; :meth:`~pm_birl.Demonstrations.from_dataframe`
        maps a column of labels.
        """
        return self.vertices

    @property
    def action_labels(self) -> list:
        """The label of each action slot: :attr:`action_names`, or the slots ``0 .. A-1``."""
        if self._action_names is None:
            return list(range(self.n_actions))
        return list(self._action_names)

    def state_index(self, label: Hashable) -> int:
        """The state index ``s`` whose label (:attr:`state_labels`) is ``label``.

        Raises
        ------
        WorldError
            If ``label`` is not a state label; the message lists the labels (truncated).
        """
        return _lookup(self._label_index("state"), label, "state", self.state_labels)

    def action_index(self, label: Hashable) -> int:
        """The action slot ``a`` whose label (:attr:`action_labels`) is ``label``.

        Raises
        ------
        WorldError
            If ``label`` is not an action label; the message lists the labels.
        """
        return _lookup(self._label_index("action"), label, "action", self.action_labels)

    def _label_index(self, kind: str) -> dict:
        """``{label: index}`` of the states or actions (cached)."""
        cache = self.__dict__.setdefault("_label_indices", {})
        if kind not in cache:
            labels = self.state_labels if kind == "state" else self.action_labels
            cache[kind] = {label: i for i, label in enumerate(labels)}
        return cache[kind]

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
            f"discount={self.discount}, features=[{format_labels(self.feature_names)}])"
        )

    # --- lazy graph -----------------------------------------------------------------
    def _build_graph(self) -> nx.MultiDiGraph:
        return graph_from_mdp(self._mdp, vertex_features=self._vertex_features)


def _lookup(index: dict, label, kind: str, labels: list) -> int:
    try:
        return index[label]
    except (KeyError, TypeError):
        raise WorldError(
            f"{label!r:.80} is not {'an' if kind == 'action' else 'a'} {kind} label of the world; "
            f"its {kind} labels are "
            f"{format_labels(labels)}"
        ) from None


def _make_gymnasium(env_id: str, make_kwargs: dict | None):
    """``gymnasium.make(env_id, **make_kwargs)``, importing gymnasium only now."""
    try:
        import gymnasium
    except ImportError as exc:
        raise ImportError(
            f"ControllerGraph.from_gymnasium({env_id!r}) needs gymnasium, an optional "
            f"dependency of pm_birl: {GYM_INSTALL_HINT}"
        ) from exc
    try:
        return gymnasium.make(env_id, **(make_kwargs or {}))
    except gymnasium.error.Error as exc:
        raise WorldError(f"`env` = {env_id!r}: gymnasium.make failed: {exc}") from exc
