"""The simulators: demonstrations and rollouts drawn through one rollout loop.

Every entry point that draws trajectories -- :func:`demonstrate` (its trajectory design),
:func:`rollouts`, :func:`sample_trajectories` (the iterative trajectory fit, the navigation
experts) -- validates its arguments once, turns what acts into ``(S, A)`` action
probabilities and calls :func:`pm_birl.planning.rollout.simulate`, whose documented order
of draws makes one seed and one policy give one trajectory whatever the entry point:

* the greedy expert of reward weights ``w`` is the one-hot policy of ``argmax Q*`` over
  the available actions (the first best action on ties), :func:`greedy_policy`;
* a Boltzmann expert is :func:`pm_birl.planning.boltzmann_policy` of ``Q*``.
"""

from __future__ import annotations

import numpy as np

from pm_birl._validation import (
    as_finite_float_array,
    check_fraction,
    check_int,
    check_positive,
    check_stochastic_policy,
    is_real,
)
from pm_birl.data.demonstrations import Demonstrations
from pm_birl.data.validation import as_policy, check_starts
from pm_birl.errors import DemonstrationError, ParameterError
from pm_birl.mdp import CompiledMDP
from pm_birl.planning import as_mdp, boltzmann_policy, optimal_q, uniform_policy
from pm_birl.planning.rollout import Rollout, simulate

__all__ = ["demonstrate", "greedy_policy", "rollouts", "sample_trajectories"]


# --- policies -------------------------------------------------------------------------------
def greedy_policy(mdp: CompiledMDP, Q: np.ndarray) -> np.ndarray:
    """The one-hot policy of ``argmax_a Q[s, a]`` over the available actions.

    Parameters
    ----------
    mdp : CompiledMDP
    Q : ndarray of float64, shape (S, A)

    Returns
    -------
    ndarray of float64, shape (S, A)
        ``1`` at the first best available action of each non-terminal state, else ``0``.
    """
    q = np.where(mdp.action_mask, Q, -np.inf)
    pol = np.zeros(Q.shape)
    pol[np.arange(mdp.n_states), np.argmax(q, axis=1)] = 1.0
    pol[mdp.terminal] = 0.0
    return pol


def _boltzmann(mdp: CompiledMDP, Q: np.ndarray, beta: float) -> np.ndarray:
    """``pi[s, a] ∝ exp(beta Q[s, a])`` over the available actions; terminal rows 0."""
    pol = boltzmann_policy(Q, beta, mdp.action_mask)
    pol[mdp.terminal] = 0.0
    return pol


def _weight_policies(mdp: CompiledMDP, Q: np.ndarray, betas: list, epsilons: list) -> np.ndarray:
    """The ``(P, S, A)`` action probabilities of each quality level, from ``Q*``.

    Level ``i * len(epsilons) + j`` is Boltzmann with ``betas[i]`` if it is not None, else
    epsilon-greedy with ``epsilons[j]`` if that is not None, else greedy.
    """
    greedy = greedy_policy(mdp, Q)
    uniform = uniform_policy(mdp)
    uniform[mdp.terminal] = 0.0
    out = []
    for b in betas:
        for e in epsilons:
            if b is not None:
                out.append(_boltzmann(mdp, Q, b))
            elif e is not None:
                out.append((1.0 - e) * greedy + e * uniform)
            else:
                out.append(greedy)
    return np.stack(out)


def _demonstrations(mdp: CompiledMDP, out: Rollout) -> Demonstrations:
    """What :func:`~pm_birl.planning.rollout.simulate` drew in ``mdp``, as Demonstrations.

    Every simulator calls ``simulate`` with valid policies and start states, so the result
    is marked valid for ``mdp`` (its pairs fit and follow the transitions) and the model
    builders do not check it again. Trajectories that start in a terminal state have no
    step and so no id in the result.

    Raises
    ------
    DemonstrationError
        If no trajectory has a step.
    """
    if out.states.size == 0:
        raise DemonstrationError(
            "every rollout started in a terminal state: no pairs were demonstrated"
        )
    return Demonstrations(out.states, out.actions, out.trajectory)._mark_valid(mdp, edges=True)


def _count(name: str, value) -> int:
    """A count ``>= 1``."""
    return check_int(name, value, lower=1, noun="integer")


# --- demonstrate ----------------------------------------------------------------------------
def demonstrate(
    world,
    w,
    *,
    coverage: float | None = None,
    beta: float | None = None,
    n_trajectories: int | None = None,
    horizon: int | None = None,
    rng: np.random.Generator | int | None = None,
) -> Demonstrations:
    """Draw demonstrations from the optimal (``beta=None``) or Boltzmann policy of ``w``.

    Two designs:

    * **state coverage** (default): a random ``coverage`` fraction of the non-terminal
      states (at least one), each with one demonstrated action; the survey's 25/50/75/100%
      coverage;
    * **trajectories** (``n_trajectories`` given): rollouts of ``horizon`` steps from
      start states drawn uniformly from the world's ``start_states``, through the world's
      stochastic transitions, ending early at terminal states. They are the rollouts of
      :func:`rollouts` with the same weights, ``beta`` and ``rng``: the greedy expert is
      the one-hot policy of ``argmax Q*`` (:func:`greedy_policy`).

    Parameters
    ----------
    world : world or CompiledMDP
    w : array_like, shape (K,)
        True reward weights.
    coverage : float, optional
        Fraction of non-terminal states that carry a demonstrated action, in ``(0, 1]``;
        1.0 (every non-terminal state) by default. Not allowed with ``n_trajectories``.
    beta : float, optional
        Rationality of a Boltzmann expert, ``P(a | s) ∝ exp(beta Q*(s, a))``; ``None`` for
        the optimal (greedy) expert.
    n_trajectories : int, optional
        Number of rollouts; selects the trajectory design.
    horizon : int, optional
        Steps per rollout (required with ``n_trajectories``).
    rng : Generator or int, optional

    Returns
    -------
    Demonstrations
        Trajectory ids ``0 .. n_trajectories - 1`` in the trajectory design (a rollout from
        a terminal start state has no step and so no id); ``0 .. N-1`` (every pair on its
        own) in the coverage design.

    Raises
    ------
    ParameterError
        For a bad ``coverage``, ``beta``, ``n_trajectories`` or ``horizon``, or the two
        designs mixed.
    DemonstrationError
        If every rollout starts in a terminal state.
    """
    mdp = as_mdp(world)
    rng = np.random.default_rng(rng)
    if coverage is not None:
        coverage = check_fraction("coverage", coverage)
    if beta is not None:
        beta = check_positive("beta", beta)
    if n_trajectories is None:
        if horizon is not None:
            raise ParameterError("`horizon` applies to trajectories: give `n_trajectories` too")
    else:
        if coverage is not None:
            raise ParameterError(
                "`coverage` applies to state-coverage demonstrations; "
                "do not combine it with `n_trajectories`"
            )
        n_trajectories = _count("n_trajectories", n_trajectories)
        if horizon is None:
            raise ParameterError(
                "`horizon` must be an integer >= 1 with `n_trajectories`, got None"
            )
        horizon = _count("horizon", horizon)
    policy = _weight_policies(mdp, optimal_q(mdp, w), [beta], [None])
    if n_trajectories is not None:
        out = simulate(
            mdp.arrays, policy, mdp.start_states, n_trajectories=n_trajectories,
            horizon=horizon, rng=rng,
        )  # fmt: skip
        return _demonstrations(mdp, out)
    live = np.flatnonzero(~mdp.terminal)
    n = max(1, int(round((1.0 if coverage is None else coverage) * live.size)))
    states = np.sort(rng.choice(live, size=n, replace=False)).astype(np.int64)
    rows = policy[0, states]
    if beta is None:
        actions = np.argmax(rows, axis=1)
    else:
        actions = np.array([rng.choice(rows.shape[1], p=p) for p in rows])
    return Demonstrations(states, actions.astype(np.int64))._mark_valid(mdp, edges=True)


# --- rollouts -------------------------------------------------------------------------------
def _levels(name: str, value, *, check) -> list:
    """A scalar or a non-empty sequence of quality parameters (``None`` entries allowed)."""
    if value is None or np.ndim(value) == 0:
        return [None if value is None else check(value)]
    items = list(value)
    if not items:
        raise ParameterError(f"`{name}` must be a number or a non-empty sequence, got []")
    return [None if v is None else check(v) for v in items]


def _check_epsilon(value) -> float:
    if not is_real(value) or not 0.0 <= value <= 1.0:
        raise ParameterError(f"`epsilon` must be a number in [0, 1], got {value!r}")
    return float(value)


def _check_beta(value) -> float:
    return check_positive("beta", value)


def rollouts(
    world,
    policy_or_weights,
    *,
    n_trajectories: int,
    horizon: int,
    beta=None,
    epsilon=None,
    start_states=None,
    rng: np.random.Generator | int | None = None,
) -> Demonstrations:
    """Roll out trajectories, of one quality or a mix, through the world's transitions.

    Each trajectory starts in a state drawn uniformly from ``start_states``, takes up to
    ``horizon`` steps, drawing the action from the acting policy and the next state from
    ``P[s, a, .]`` (the CSR row ``s * A + a``), and ends early on reaching a terminal state
    (the draws of :func:`pm_birl.planning.rollout.simulate`).

    Parameters
    ----------
    world : world or CompiledMDP
    policy_or_weights : array_like
        What acts:

        * **reward weights**, floats of shape ``(K,)``: the optimal policy of
          ``R = features @ w`` (greedy in ``Q*``, first best action on ties), or the
          Boltzmann policy ``pi(a | s) ∝ exp(beta Q*(s, a))`` when ``beta`` is given, or
          the epsilon-greedy policy (a uniformly random available action with probability
          ``epsilon``, else the greedy one) when ``epsilon`` is given;
        * **a deterministic policy**, integers of shape ``(S,)``, ``pi[s]`` the action slot;
        * **a stochastic policy**, floats of shape ``(S, A)``, rows over the available
          actions summing to 1 (rows of terminal states are ignored).

        A 1-D integer array is read as a policy, a 1-D float array as weights.
    n_trajectories : int
        Number of trajectories (>= 1).
    horizon : int
        Most steps per trajectory (>= 1).
    beta : float or sequence of (float or None), optional
        Rationality of a Boltzmann actor (weights only). A **sequence** gives a batch of
        mixed quality: trajectory ``i`` uses ``beta[i % len(beta)]``, and a ``None`` entry
        is the optimal actor. ``[None, 5.0, 1.0, 0.2]`` with ``n_trajectories=20`` gives
        five trajectories of each, interleaved.
    epsilon : float or sequence of (float or None), optional
        Exploration rate in ``[0, 1]`` of an epsilon-greedy actor (weights only);
        a sequence cycles as for ``beta`` (``epsilon=1`` acts uniformly at random).
        Not allowed together with ``beta``.
    start_states : array_like of int, optional
        Non-terminal states to start from; the world's ``start_states`` by default.
    rng : Generator or int, optional

    Returns
    -------
    Demonstrations
        Trajectory ids ``0 .. n_trajectories - 1``, every trajectory with at least one
        step; trajectory ``i`` was acted by quality level ``i % n_levels``.

    Raises
    ------
    ParameterError
        For bad counts, ``beta``, ``epsilon``, start states (out of range or terminal),
        weights of the wrong shape, a malformed policy, or ``beta`` / ``epsilon`` given with
        a policy or together.
    """
    mdp = as_mdp(world)
    n = _count("n_trajectories", n_trajectories)
    T = _count("horizon", horizon)
    rng = np.random.default_rng(rng)
    if beta is not None and epsilon is not None:
        raise ParameterError(
            "give `beta` (Boltzmann) or `epsilon` (epsilon-greedy), not both; for a mix of "
            "both kinds, concatenate two calls"
        )
    arr = np.asarray(policy_or_weights)
    if arr.ndim == 1 and arr.dtype == object:
        raise ParameterError(
            "`policy_or_weights` must be a numeric array: weights (K,) floats, a policy (S,) "
            f"ints or (S, A) probabilities, got {policy_or_weights!r:.80}"
        )
    if arr.ndim == 1 and not np.issubdtype(arr.dtype, np.integer):
        w = as_finite_float_array("policy_or_weights", arr, ndim=1, error=ParameterError)
        if w.shape[0] != mdp.n_features:
            raise ParameterError(
                f"reward weights `policy_or_weights` must have shape ({mdp.n_features},), one "
                f"per feature {list(mdp.feature_names)}, got shape {w.shape}"
            )
        betas = _levels("beta", beta, check=_check_beta)
        epsilons = _levels("epsilon", epsilon, check=_check_epsilon)
        policies = _weight_policies(mdp, optimal_q(mdp, w), betas, epsilons)
    else:
        if beta is not None or epsilon is not None:
            raise ParameterError(
                "`beta` and `epsilon` apply to reward weights; with a given policy leave them None"
            )
        if arr.ndim not in (1, 2):
            raise ParameterError(
                "`policy_or_weights` must be weights (K,), a policy (S,) or probabilities "
                f"(S, A), got shape {arr.shape}"
            )
        policies = as_policy(mdp, arr, name="policy_or_weights")[None]
    starts = check_starts(mdp, start_states, error=ParameterError)
    out = simulate(mdp.arrays, policies, starts, n_trajectories=n, horizon=T, rng=rng)
    return _demonstrations(mdp, out)


def sample_trajectories(
    world,
    policy,
    *,
    n_trajectories: int,
    horizon: int,
    start_states=None,
    rng: np.random.Generator | int | None = None,
    first_id: int = 0,
) -> Demonstrations:
    """Roll out a stochastic policy through the world's transitions.

    The draws are those of :func:`rollouts` given the same policy and ``rng``
    (:func:`pm_birl.planning.rollout.simulate`).

    Parameters
    ----------
    world : world or CompiledMDP
    policy : array_like, shape (S, A)
        ``policy[s, a]``: probability of action slot ``a`` in state ``s``; each
        non-terminal row sums to 1 over the available actions only.
    n_trajectories : int
        Number of rollouts, >= 1.
    horizon : int
        Steps per rollout, >= 1; a rollout ends early on reaching a terminal state.
    start_states : array_like of int, optional
        Each rollout starts from a state drawn uniformly from these (non-terminal states);
        ``mdp.start_states`` by default.
    rng : Generator or int, optional
    first_id : int
        Trajectory id of the first rollout; the others follow consecutively.

    Returns
    -------
    Demonstrations
        Trajectory ids ``first_id .. first_id + n_trajectories - 1``.

    Raises
    ------
    ParameterError
        For a bad count or horizon, or a policy of the wrong shape, with negative or
        non-finite entries, mass on unavailable actions, or rows that do not sum to 1.
    DemonstrationError
        For a start state that is out of range or terminal.
    """
    mdp: CompiledMDP = as_mdp(world)
    n = _count("n_trajectories", n_trajectories)
    horizon = _count("horizon", horizon)
    first_id = check_int("first_id", first_id, lower=0, noun="integer")
    rng = np.random.default_rng(rng)
    pol = check_stochastic_policy(
        "policy", policy, action_mask=mdp.action_mask, terminal=mdp.terminal
    )
    starts = check_starts(mdp, start_states, error=DemonstrationError)
    out = simulate(
        mdp.arrays, pol[None], starts, n_trajectories=n, horizon=horizon, rng=rng,
        first_id=first_id,
    )  # fmt: skip
    return _demonstrations(mdp, out)
