"""The one validation of trajectories, start states and policies against a world.

Every public entry point of the data layer (:class:`~pm_birl.Demonstrations`,
:class:`~pm_birl.Preferences`, :func:`~pm_birl.rollouts`, :func:`~pm_birl.demonstrate`,
:func:`~pm_birl.data.rollouts.sample_trajectories`) and the model builders above it check
their data here, once; what they pass on is valid, and the inner functions they call do
not check it again.

* :func:`as_step_lists`: the *form* of trajectories given as lists of ``(state, action)``
  steps;
* :func:`check_pairs`: state-action pairs against a world (in range, not terminal,
  available), the first offending pair named by its index or by trajectory and step;
* :func:`check_edges`: consecutive steps of each trajectory follow the world's transitions;
* :func:`check_starts`: start states of rollouts;
* :func:`as_policy`: a deterministic or stochastic policy as ``(S, A)`` probabilities (the
  stochastic check itself is :func:`pm_birl._validation.check_stochastic_policy`, shared
  with the planner's policy evaluation).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pm_birl._validation import as_index_array, check_stochastic_policy, is_int
from pm_birl.errors import DemonstrationError, ParameterError, PMBirlError
from pm_birl.mdp import CompiledMDP

__all__ = ["as_policy", "as_step_lists", "check_edges", "check_pairs", "check_starts"]


# --- trajectories ---------------------------------------------------------------------------
def as_step_lists(trajectories) -> list[np.ndarray]:
    """Trajectories given as a sequence of sequences of ``(state, action)`` integer pairs.

    Only the form is checked (the world is :func:`check_pairs`' business).

    Returns
    -------
    list of ndarray of int64, each of shape (T_i, 2)
        Element ``i`` is trajectory ``i``; row ``t`` its step ``t``. ``T_i`` may be 0.

    Raises
    ------
    DemonstrationError
        If ``trajectories`` is an array or not a sequence, or a step is not a pair of
        integers; the message names the trajectory and the step.
    """
    if isinstance(trajectories, np.ndarray | str | bytes) or not isinstance(
        trajectories, Sequence
    ):
        raise DemonstrationError(
            "`trajectories` must be pm_birl.Demonstrations with trajectory ids, or a list of "
            f"sequences of (state, action) pairs, got {type(trajectories).__name__}"
        )
    out = []
    for i, traj in enumerate(trajectories):
        try:
            steps = list(traj)
        except TypeError as exc:
            raise DemonstrationError(
                f"trajectory {i} must be a sequence of (state, action) pairs, got {traj!r:.80}"
            ) from exc
        for t, pair in enumerate(steps):
            ok = (
                isinstance(pair, Sequence | np.ndarray)
                and len(pair) == 2
                and all(is_int(v) for v in pair)
            )
            if not ok:
                raise DemonstrationError(
                    f"trajectory {i}, step {t} is {pair!r:.80}; each step must be a "
                    "(state, action) pair of integers"
                )
        out.append(np.array(steps, dtype=np.int64).reshape(len(steps), 2))
    return out


def check_step_lists(mdp: CompiledMDP, trajs: list[np.ndarray], ids: np.ndarray) -> None:
    """Check trajectories of :func:`as_step_lists` (or :meth:`Demonstrations.split`).

    Parameters
    ----------
    mdp : CompiledMDP
    trajs : list of ndarray of int64, each of shape (T_i, 2)
        ``(state, action)`` steps of each trajectory.
    ids : ndarray of int64, shape (len(trajs),)
        The id that names trajectory ``i`` in messages.

    Raises
    ------
    DemonstrationError
        If there is no trajectory, a trajectory is empty, or a step does not fit the
        world (see :func:`check_pairs`); the message names the trajectory id and step.
    """
    if not trajs:
        raise DemonstrationError("`trajectories` is empty: give at least two trajectories")
    lengths = np.array([t.shape[0] for t in trajs], dtype=np.int64)
    if (lengths == 0).any():
        i = int(np.flatnonzero(lengths == 0)[0])
        raise DemonstrationError(
            f"trajectory {int(ids[i])} is empty: every trajectory needs at least one "
            "(state, action) step"
        )
    pairs = np.concatenate(trajs)
    first = np.cumsum(lengths) - lengths
    owner = np.repeat(np.arange(len(trajs)), lengths)
    steps = (np.asarray(ids, dtype=np.int64)[owner], np.arange(pairs.shape[0]) - first[owner])
    check_pairs(mdp, pairs[:, 0], pairs[:, 1], steps=steps)


def check_pairs(
    mdp: CompiledMDP,
    states: np.ndarray,
    actions: np.ndarray,
    *,
    steps: tuple[np.ndarray, np.ndarray] | None = None,
) -> None:
    """Check state-action pairs against ``mdp``; raise on the first offending pair.

    A pair fits when its state is in ``[0, S)``, its action slot in ``[0, A)``, its state
    is not terminal (the episode has ended there) and the action is available in it. The
    error names the first pair that fails the first of these checks in that order, so
    pairs from another world are reported as out of range rather than as terminal.

    Parameters
    ----------
    mdp : CompiledMDP
    states, actions : ndarray of int64, shape (N,)
    steps : (ndarray, ndarray) of int64, each of shape (N,), optional
        Trajectory id and step index of each pair, to name a bad pair by "trajectory
        ``i``, step ``t``"; without it the pair is named by its index ``n`` in
        ``states[n]`` / ``actions[n]``.

    Raises
    ------
    DemonstrationError
        Naming the pair, its value and the expected form.
    """
    S, A = mdp.n_states, mdp.n_actions
    s_bad = (states < 0) | (states >= S)
    a_bad = (actions < 0) | (actions >= A)
    ok = ~s_bad & ~a_bad
    s_in = np.where(ok, states, 0)
    a_in = np.where(ok, actions, 0)
    term = ok & mdp.terminal[s_in]
    off = ok & ~term & ~mdp.action_mask[s_in, a_in]
    failed = [(k, m) for k, m in (("state", s_bad), ("action", a_bad), ("terminal", term),
                                   ("off", off)) if m.any()]  # fmt: skip
    if not failed:
        return
    kind, mask = failed[0]
    n = int(np.flatnonzero(mask)[0])
    s, a = int(states[n]), int(actions[n])
    if steps is None:
        messages = {
            "state": f"`states`[{n}] = {s} is out of range: the world has {S} states "
            f"(0 <= s < {S})",
            "action": f"`actions`[{n}] = {a} is out of range: the world has {A} action slots "
            f"(0 <= a < {A})",
            "terminal": f"pair {n} demonstrates an action in terminal state {s}, where the "
            "episode has ended",
            "off": f"pair {n}: action {a} is not available in state {s}",
        }
    else:
        where = f"trajectory {int(steps[0][n])}, step {int(steps[1][n])}"
        messages = {
            "state": f"{where}: state {s} is out of range (expected 0 <= state < {S})",
            "action": f"{where}: action {a} is out of range (expected 0 <= action < {A})",
            "terminal": f"{where}: state {s} is terminal, where the episode has ended; no "
            "action can be taken there",
            "off": f"{where}: action {a} is not available in state {s}",
        }
    if kind != "off":
        raise DemonstrationError(messages[kind])
    available = np.flatnonzero(mdp.action_mask[s]).tolist()
    raise DemonstrationError(f"{messages['off']} (available: {available})")


def check_edges(
    mdp: CompiledMDP, states: np.ndarray, actions: np.ndarray, trajectory: np.ndarray, *, name: str
) -> None:
    """Check that consecutive pairs of each trajectory follow the world's transitions.

    The pairs of one trajectory are those with the same id, in array order. Consecutive
    pairs ``(s_t, a_t), (s_{t+1}, a_{t+1})`` are connected when ``s_{t+1}`` is a successor
    of ``(s_t, a_t)`` with a positive probability (an entry of CSR row ``s_t * A + a_t``).

    Parameters
    ----------
    mdp : CompiledMDP
    states, actions, trajectory : ndarray of int64, shape (N,)
        Pairs that fit the world (:func:`check_pairs`) and their trajectory ids.
    name : str
        The argument's name, for the message.

    Raises
    ------
    DemonstrationError
        Naming the trajectory, the step where it leaves the graph and the successors.
    """
    A = mdp.n_actions
    order = np.argsort(trajectory, kind="stable")
    ids, states, actions = trajectory[order], states[order], actions[order]
    t = np.flatnonzero(ids[1:] == ids[:-1])
    if not t.size:
        return
    rows = states[t] * A + actions[t]
    nxt = states[t + 1]
    lo, hi = mdp.indptr[rows], mdp.indptr[rows + 1]
    ok = np.zeros(t.size, dtype=bool)
    for j in range(t.size):  # rows are short (a controller's outcomes): a scan per step
        seg = slice(lo[j], hi[j])
        ok[j] = bool(np.any((mdp.indices[seg] == nxt[j]) & (mdp.probs[seg] > 0)))
    if ok.all():
        return
    j = int(np.flatnonzero(~ok)[0])
    traj = int(ids[t[j]])
    step = int(t[j] - np.searchsorted(ids, traj, side="left"))
    seg = slice(lo[j], hi[j])
    succ = mdp.indices[seg][mdp.probs[seg] > 0].tolist()
    raise DemonstrationError(
        f"`{name}`: trajectory {traj} leaves the graph at step {step}: state "
        f"{int(nxt[j])} at step {step + 1} is not a successor of (state {int(states[t[j]])}, "
        f"action {int(actions[t[j]])}); its possible successors are {succ}"
    )


# --- rollout inputs -------------------------------------------------------------------------
def check_starts(
    mdp: CompiledMDP, start_states, *, error: type[PMBirlError] = ParameterError
) -> np.ndarray:
    """Start states of rollouts: ``mdp.start_states`` for None, else checked indices.

    Returns
    -------
    ndarray of int64, shape (n_starts,)
        At least one state, none terminal.

    Raises
    ------
    error
        For a start state that is not an integer, out of range or terminal, or none.
    """
    if start_states is None:
        starts = mdp.start_states
    else:
        starts = as_index_array(
            "start_states", start_states, upper=mdp.n_states, error=error, what="state"
        )
        if starts.size == 0:
            raise error("`start_states` must hold at least one state, got []")
    term = mdp.terminal[starts]
    if term.any():
        i = int(np.flatnonzero(term)[0])
        raise error(
            f"`start_states`[{i}] = {int(starts[i])} is terminal: a trajectory from it would "
            "have no step"
        )
    return starts


def as_policy(mdp: CompiledMDP, policy, *, name: str = "policy") -> np.ndarray:
    """A deterministic ``(S,)`` or stochastic ``(S, A)`` policy as ``(S, A)`` probabilities.

    Parameters
    ----------
    mdp : CompiledMDP
    policy : array_like
        Integers of shape ``(S,)``, ``policy[s]`` the action slot taken in ``s``; or
        floats of shape ``(S, A)``, ``policy[s, a]`` the probability of slot ``a`` in
        ``s`` (see :func:`pm_birl._validation.check_stochastic_policy`).
    name : str
        The argument's name, for messages.

    Returns
    -------
    ndarray of float64, shape (S, A)
        Rows of terminal states are 0; a deterministic policy is one-hot.

    Raises
    ------
    ParameterError
        For a policy of the wrong shape, an unavailable action, a negative or non-finite
        probability, or a row that does not sum to 1.
    """
    S, A = mdp.n_states, mdp.n_actions
    live = ~mdp.terminal
    arr = np.asarray(policy)
    if arr.ndim != 1:
        return check_stochastic_policy(
            name, arr, action_mask=mdp.action_mask, terminal=mdp.terminal, error=ParameterError
        )
    if arr.shape[0] != S:
        raise ParameterError(
            f"an integer 1-D `{name}` is a deterministic policy and must have shape (S,) = "
            f"({S},), got shape {arr.shape}; give reward weights as floats of shape (K,) = "
            f"({mdp.n_features},)"
        )
    pi = as_index_array(name, arr, upper=A, error=ParameterError, what="action")
    bad = live & ~mdp.action_mask[np.arange(S), pi]
    if bad.any():
        s = int(np.flatnonzero(bad)[0])
        raise ParameterError(
            f"`{name}`[{s}] = {int(pi[s])} is not an available action in state {s} "
            f"(available: {np.flatnonzero(mdp.action_mask[s]).tolist()})"
        )
    probs = np.zeros((S, A))
    probs[np.arange(S)[live], pi[live]] = 1.0
    return probs
