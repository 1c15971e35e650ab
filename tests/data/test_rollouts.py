"""One rollout loop: every simulator draws the same trajectories from one seed and policy."""

import numpy as np
import pytest

import pm_birl
from pm_birl import planning
from pm_birl.data import Demonstrations, demonstrate, rollouts, sample_trajectories, validation
from pm_birl.data import preferences as preferences_module
from pm_birl.data.rollouts import greedy_policy
from pm_birl.errors import DemonstrationError, ParameterError
from pm_birl.testing import random_mdp


def _world():
    return pm_birl.GridWorld(size=5, n_features=3, slip=0.2, seed=2)


def _same(a: Demonstrations, b: Demonstrations) -> None:
    for name in ("states", "actions", "trajectory"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.mark.parametrize("beta", [None, 0.8])
def test_every_entry_point_draws_the_same_trajectories(beta):
    world = _world()
    mdp = world.mdp
    w = np.array([0.7, -1.0, 0.2])
    Q = planning.optimal_q(world, w)
    policy = greedy_policy(mdp, Q) if beta is None else planning.boltzmann_policy(
        Q, beta, mdp.action_mask
    )  # fmt: skip
    kw = dict(n_trajectories=12, horizon=15)
    via_demonstrate = demonstrate(world, w, beta=beta, rng=21, **kw)
    via_rollouts = rollouts(world, w, beta=beta, rng=np.random.default_rng(21), **kw)
    via_policy = rollouts(world, policy, rng=21, **kw)
    via_sample = sample_trajectories(world, policy, rng=21, **kw)
    for d in (via_rollouts, via_policy, via_sample):
        _same(via_demonstrate, d)
    assert via_demonstrate.n_trajectories == 12
    # and another seed draws other trajectories
    other = sample_trajectories(world, policy, rng=22, **kw)
    assert not np.array_equal(other.states, via_sample.states)


def test_the_greedy_policy_is_one_hot_on_the_first_best_available_action():
    mdp = random_mdp(20, 4, 3, n_terminal=3, drop_actions=True, rng=4)
    Q = np.round(planning.optimal_q(mdp, [1.0, -0.5, 0.2]), 1)  # rounding makes ties
    pol = greedy_policy(mdp, Q)
    live = ~mdp.terminal
    assert (pol[~live] == 0).all()
    np.testing.assert_array_equal(pol[live].sum(axis=1), 1.0)
    q = np.where(mdp.action_mask, Q, -np.inf)
    np.testing.assert_array_equal(np.argmax(pol[live], axis=1), np.argmax(q[live], axis=1))
    assert mdp.action_mask[pol > 0].all()


def test_sample_trajectories_ids_start_at_first_id():
    world = _world()
    pol = planning.uniform_policy(world)
    a = sample_trajectories(world, pol, n_trajectories=5, horizon=4, rng=3)
    b = sample_trajectories(world, pol, n_trajectories=5, horizon=4, rng=3, first_id=7)
    np.testing.assert_array_equal(b.trajectory, a.trajectory + 7)
    np.testing.assert_array_equal(b.states, a.states)


def test_simulated_trajectories_are_not_checked_again(monkeypatch):
    """Validate once: what the simulators return is valid, so the data layer and the
    trajectory model do not check it again."""
    world = _world()
    w = np.array([0.7, -1.0, 0.2])
    d = rollouts(world, w, n_trajectories=6, horizon=8, beta=[None, 0.5], rng=1)

    def refuse(*args, **kwargs):
        raise AssertionError("checked again")

    monkeypatch.setattr(preferences_module, "check_step_lists", refuse)
    prefs = preferences_module.rank_by_return(d, w, world)
    assert prefs.check(world) is prefs  # the world it was built on: no second check
    monkeypatch.setattr(pm_birl.data.demonstrations, "check_pairs", refuse)
    monkeypatch.setattr(pm_birl.data.demonstrations, "check_edges", refuse)
    assert d.check(world) is d
    assert pm_birl.data.check_trajectories(world, d) is d


def test_checked_demonstrations_are_checked_once_per_world(monkeypatch):
    world = _world()
    d = Demonstrations([0, 1, 2], [0, 1, 1], trajectory=[0, 0, 1])
    calls = []

    def counted(*args, **kwargs):
        calls.append(1)
        return validation.check_pairs(*args, **kwargs)

    monkeypatch.setattr(pm_birl.data.demonstrations, "check_pairs", counted)
    d.check(world)
    d.check(world.mdp)
    assert len(calls) == 1
    other = pm_birl.GridWorld(size=5, n_features=3, slip=0.2, seed=3)
    d.check(other)  # another compiled world is checked
    assert len(calls) == 2
    small = pm_birl.GridWorld(size=2, n_features=1)
    with pytest.raises(DemonstrationError, match=r"`states`\[2\] = 4 is out of range"):
        Demonstrations([0, 1, 4], [0, 0, 0]).check(small)


def test_the_one_policy_check_names_the_row_and_value():
    world = _world()
    pol = planning.uniform_policy(world)
    pol[3] *= 0.5
    for call in (
        lambda: sample_trajectories(world, pol, n_trajectories=1, horizon=2),
        lambda: rollouts(world, pol, n_trajectories=1, horizon=2),
    ):
        with pytest.raises(ParameterError, match=r"\[3\] sums to 0.5, expected 1"):
            call()
    with pytest.raises(pm_birl.errors.WorldError, match=r"`policy`\[3\] sums to 0.5"):
        planning.policy_evaluation(world, pol, np.zeros(3))
