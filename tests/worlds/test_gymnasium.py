"""ControllerGraph.from_gymnasium: tabular gymnasium environments (FrozenLake, Taxi, ...)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from pm_birl import ControllerGraph, WorldError
from pm_birl.worlds.graph import GYM_INSTALL_HINT


class _Env:
    """A duck-typed tabular environment: ``unwrapped.P`` and nothing else."""

    def __init__(self, P, initial=None):
        self.P = P
        if initial is not None:
            self.initial_state_distrib = np.asarray(initial)

    @property
    def unwrapped(self):
        return self


def _chain_env():
    # 0 -a0-> 1 (reward 1) w.p. 0.8, else stays; a1 stays (reward 0); 2 is terminal (hole);
    # from 1: a0 -> 2 ends the episode with reward -1, a1 back to 0
    P = {
        0: {0: [(0.8, 1, 1.0, False), (0.2, 0, 0.0, False)], 1: [(1.0, 0, 0.0, False)]},
        1: {0: [(1.0, 2, -1.0, True)], 1: [(1.0, 0, 0.0, False)]},
        2: {0: [(1.0, 2, 0.0, True)], 1: [(1.0, 2, 0.0, True)]},
    }
    return _Env(P, initial=[1.0, 0.0, 0.0])


def test_arrays_of_a_small_environment():
    world = ControllerGraph.from_gymnasium(_chain_env(), discount=0.9)
    assert (world.n_states, world.n_actions) == (3, 2)
    assert world.goals == [2] and world.mdp.start_states.tolist() == [0]
    assert world.feature_names == ("arrive_0", "arrive_1", "arrive_2")
    phi = world.features.values
    assert np.allclose(phi[0, 0], [0.2, 0.8, 0.0]) and np.allclose(phi[1, 0], [0, 0, 1])
    assert world.action_names is None and world.action_labels == [0, 1]
    reward = ControllerGraph.from_gymnasium(_chain_env(), features=("reward", "state"))
    assert reward.feature_names == ("reward", "in_0", "in_1")
    f = reward.features.values
    assert np.allclose(f[0, 0], [0.8, 1, 0]) and np.allclose(f[1, 0], [-1.0, 0, 1])
    given = ControllerGraph.from_gymnasium(
        _chain_env(), features=np.eye(3)[:, :2], feature_names=["a", "b"]
    )
    assert given.feature_names == ("a", "b") and np.allclose(given.features.values[1, 1], [0, 1])


def test_an_ending_outcome_into_a_continuing_state_goes_to_an_added_terminal_state():
    # like Taxi's drop-off: state 1 is reached with and without the episode ending
    P = {
        0: {0: [(1.0, 1, 20.0, True)], 1: [(1.0, 1, -1.0, False)]},
        1: {0: [(1.0, 0, -1.0, False)], 1: [(1.0, 1, -1.0, False)]},
    }
    world = ControllerGraph.from_gymnasium(_Env(P), features=("reward", "arrival"))
    assert world.n_states == 3 and world.goals == [2]
    assert world.feature_names == ("reward", "arrive_0", "arrive_1", "arrive_end")
    assert np.allclose(world.features.values[0, 0], [20.0, 0, 0, 1])
    assert np.allclose(world.features.values[0, 1], [-1.0, 0, 1, 0])


@pytest.mark.parametrize(
    ("env", "kwargs", "match"),
    [
        (object(), {}, "has no tabular model `env.unwrapped.P`"),
        (_Env({0: {0: [(1.0, 3, 0.0, False)]}}), {}, r"P`\[0\]\[0\] leads to state 3"),
        (_Env({0: {0: [(1.0, 0)]}}), {}, r"P`\[0\]\[0\] holds \(1.0, 0\)"),
        (
            _Env({0: {0: [(1.0, 1, 0, False)]}, 1: {0: [], 1: []}}),
            {},
            r"P`\[1\] has 2 actions but P\[0\] has 1",
        ),
        (_chain_env(), {"features": "cells"}, "expected one or several distinct names"),
        (_chain_env(), {"features": np.ones((4, 2))}, r"\(S, A\) = \(3, 2\)"),
        (_chain_env(), {"action_names": ["go"]}, "`action_names` must be 2 distinct"),
        (_chain_env(), {"make_kwargs": {"map_name": "4x4"}}, "applies only when `env` is"),
    ],
)
def test_bad_environments_are_named(env, kwargs, match):
    with pytest.raises(WorldError, match=match):
        ControllerGraph.from_gymnasium(env, **kwargs)


def test_missing_gymnasium_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "gymnasium", None)  # import gymnasium raises ImportError
    with pytest.raises(ImportError, match=r"pip install pm_birl\[gym\]"):
        ControllerGraph.from_gymnasium("FrozenLake-v1")
    assert GYM_INSTALL_HINT == "pip install pm_birl[gym]"


@pytest.mark.parametrize(
    ("env_id", "make_kwargs", "shape", "n_goals", "actions"),
    [
        ("FrozenLake-v1", {"map_name": "4x4", "is_slippery": True}, (16, 4), 5, "left"),
        ("CliffWalking-v1", {}, (48, 4), 1, "up"),
        ("Taxi-v4", {}, (501, 6), 1, "south"),
    ],
)
def test_toy_text_environments(env_id, make_kwargs, shape, n_goals, actions):
    gym = pytest.importorskip("gymnasium")
    env = gym.make(env_id, **make_kwargs)
    world = ControllerGraph.from_gymnasium(env)
    assert (world.n_states, world.n_actions) == shape
    assert len(world.goals) == n_goals and world.action_names[0] == actions
    assert f"... ({world.n_states} in all)]" in repr(world)  # the names, truncated
    P = env.unwrapped.P
    # every live transition of the environment is the world's (duplicates summed)
    mdp = world.mdp
    for s in np.flatnonzero(~mdp.terminal[: len(P)])[:50]:
        for a in range(world.n_actions):
            expected = np.zeros(world.n_states)
            for p, nxt, _r, term in P[int(s)][a]:
                # an ending outcome into a state that continues otherwise goes to the sink
                expected[len(P) if term and not mdp.terminal[nxt] else nxt] += p
            row = int(s) * world.n_actions + a
            got = np.zeros(world.n_states)
            lo, hi = mdp.indptr[row], mdp.indptr[row + 1]
            np.add.at(got, mdp.indices[lo:hi], mdp.probs[lo:hi])
            assert np.allclose(got, expected), (s, a)
    starts = np.flatnonzero(env.unwrapped.initial_state_distrib)
    assert np.array_equal(mdp.start_states, starts)


def test_frozen_lake_by_id_and_its_optimal_policy_avoids_the_holes():
    pytest.importorskip("gymnasium")
    import pm_birl

    world = ControllerGraph.from_gymnasium(
        "FrozenLake-v1", make_kwargs={"map_name": "4x4", "is_slippery": False}, discount=0.9
    )
    w = np.zeros(world.n_features)
    w[15] = 1.0  # arriving at the goal
    pi = pm_birl.optimal_policy(world, w)
    s, path = 0, [0]
    while s != 15 and len(path) < 10:
        s = int(world.mdp.indices[world.mdp.indptr[s * 4 + pi[s]]])
        path.append(s)
    assert path[-1] == 15 and len(path) == 7  # the 6 moves of a shortest path
    assert not set(path) & {5, 7, 11, 12}
