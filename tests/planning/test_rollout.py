"""The one rollout loop, against a hand-written replay of its documented order of draws."""

from __future__ import annotations

import numpy as np

from pm_birl.mdp import CompiledMDP
from pm_birl.planning.rollout import simulate


def _chain() -> CompiledMDP:
    """States 0 -> 1 -> 2 (terminal); action 0 moves on with p 0.7 or stays, action 1 stays."""
    S, A = 3, 2
    indptr = [0, 2, 3, 5, 6, 6, 6]
    indices = [1, 0, 0, 2, 1, 1]
    probs = [0.7, 0.3, 1.0, 0.7, 0.3, 1.0]
    features = np.arange(S * A * 1, dtype=float).reshape(S, A, 1)
    mask = np.array([[True, True], [True, True], [False, False]])
    terminal = np.array([False, False, True])
    return CompiledMDP(indptr, indices, probs, features, 0.9, action_mask=mask, terminal=terminal)


def _replay(mdp: CompiledMDP, policy: np.ndarray, starts, n, horizon, seed):
    """The draws of the module docstring, written out with np.random.Generator.choice-free
    inversion, one trajectory at a time."""
    rng = np.random.default_rng(seed)
    A = mdp.n_actions
    out = []
    for _ in range(n):
        s = int(starts[rng.integers(len(starts))])
        steps = []
        for _ in range(horizon):
            if mdp.terminal[s]:
                break
            u = rng.random()
            a = int(np.flatnonzero(np.cumsum(policy[s]) > u * policy[s].sum())[0])
            lo, hi = mdp.indptr[s * A + a], mdp.indptr[s * A + a + 1]
            p = mdp.probs[lo:hi]
            v = rng.random()
            j = int(np.flatnonzero(np.cumsum(p) > v * p.sum())[0])
            steps.append((s, a))
            s = int(mdp.indices[lo + j])
        out.append((steps, s))
    return out


def test_simulate_follows_the_documented_draws():
    mdp = _chain()
    policy = np.array([[0.6, 0.4], [0.9, 0.1], [0.0, 0.0]])
    got = simulate(
        mdp.arrays, policy[None], np.array([0, 1]), n_trajectories=5, horizon=6,
        rng=np.random.default_rng(11), first_id=3,
    )  # fmt: skip
    want = _replay(mdp, policy, [0, 1], 5, 6, 11)
    for i, (steps, last) in enumerate(want):
        rows = got.trajectory == 3 + i
        assert got.states[rows].tolist() == [s for s, _ in steps]
        assert got.actions[rows].tolist() == [a for _, a in steps]
        assert got.last_states[i] == last
    assert set(got.trajectory.tolist()) <= set(range(3, 8))


def test_simulate_alternates_policies_and_stops_at_terminal_states():
    mdp = _chain()
    stay = np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 0.0]])
    go = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    got = simulate(
        mdp.arrays, np.stack([stay, go]), np.array([0]), n_trajectories=4, horizon=50,
        rng=np.random.default_rng(0),
    )  # fmt: skip
    for i in range(4):
        acts = got.actions[got.trajectory == i]
        if i % 2 == 0:  # "stay" never leaves state 0 and runs the whole horizon
            assert acts.tolist() == [1] * 50 and got.last_states[i] == 0
        else:  # "go" reaches the terminal state 2, which takes no action
            assert set(acts.tolist()) == {0} and got.last_states[i] == 2
            assert 2 not in got.states[got.trajectory == i]
