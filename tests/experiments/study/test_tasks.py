"""A study's tasks: their order, ids and seeds, and the data each method sees.

No fit runs here: :func:`make_data` only builds worlds, rewards and data.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from pm_birl.data import Demonstrations
from pm_birl.data.preferences import Preferences
from pm_birl.experiments.study import Study
from pm_birl.experiments.study.tasks import expand, make_data

WORLD = {"size": 4, "n_features": 3, "horizon": 5}
BOLTZMANN = ("birl", "map", "avril", "policy_walk")
ALL = (*BOLTZMANN, "trajectory", "brex", "brex_map")


def make_study(axes=None, **fixed):
    axes = axes or {"method": list(ALL)}
    return Study(name="tasks", axes=axes, replicates=2, seed=5, fixed=WORLD | fixed)


def by(tasks, **coords):
    (task,) = [t for t in tasks if all(t.coords[k] == v for k, v in coords.items())]
    return task


def same_demonstrations(a: Demonstrations, b: Demonstrations) -> bool:
    return (
        np.array_equal(a.states, b.states)
        and np.array_equal(a.actions, b.actions)
        and np.array_equal(a.trajectory, b.trajectory)
    )


def same_preferences(a: Preferences, b: Preferences) -> bool:
    return (
        np.array_equal(a.pairs, b.pairs)
        and np.array_equal(a.feature_counts, b.feature_counts)
        and len(a.trajectories) == len(b.trajectories)
        and all(np.array_equal(x, y) for x, y in zip(a.trajectories, b.trajectories, strict=True))
    )


# --- order ----------------------------------------------------------------------------
def test_tasks_in_card_order_replicate_fastest():
    s = make_study({"coverage": [1.0, 0.5], "method": ["map", "birl"]})
    tasks = expand(s)
    assert [(t.coords["coverage"], t.label, t.replicate) for t in tasks] == [
        (1.0, "map", 0), (1.0, "map", 1), (1.0, "birl", 0), (1.0, "birl", 1),
        (0.5, "map", 0), (0.5, "map", 1), (0.5, "birl", 0), (0.5, "birl", 1),
    ]  # fmt: skip
    for t in tasks:
        assert t.index == (
            s.coords["coverage"].index(t.coords["coverage"]),
            s.coords["method"].index(t.label),
            t.replicate,
        )
        assert t.settings.coverage == t.coords["coverage"]


# --- seeds: what each method sees -----------------------------------------------------
@pytest.mark.parametrize("design", ["trajectories", "pairs"])
def test_every_method_sees_the_same_world_and_reward(design):
    tasks = expand(make_study(design=design))
    for r in range(2):
        data = {t.label: make_data(t) for t in tasks if t.replicate == r}
        first = data["birl"]
        for label, d in data.items():
            assert np.array_equal(d.world.mdp.features, first.world.mdp.features), label
            assert np.array_equal(d.world.mdp.terminal, first.world.mdp.terminal), label
            assert np.array_equal(d.w_true, first.w_true), label
        # Boltzmann methods and the trajectory fit: the same demonstrations
        for label in (*BOLTZMANN, "trajectory"):
            assert isinstance(data[label].data, Demonstrations)
            assert same_demonstrations(data[label].data, first.data), label
        # the preference methods: the same preferences
        assert isinstance(data["brex"].data, Preferences)
        assert same_preferences(data["brex"].data, data["brex_map"].data)


def test_other_axes_keep_the_world():
    """Coverage, beta and the MCMC settings change the data or the fit, not the world."""
    s = make_study(
        {"method": ["birl", "brex"], "coverage": [0.25, 1.0], "beta": [1.0, 5.0]},
        design="trajectories",
    )
    tasks = expand(s)
    for r in range(2):
        data = [make_data(t) for t in tasks if t.replicate == r]
        for d in data[1:]:
            assert np.array_equal(d.world.mdp.features, data[0].world.mdp.features)
            assert np.array_equal(d.w_true, data[0].w_true)
    # beta is a fit setting: the data are the same at either beta
    a = make_data(by(tasks, method="birl", coverage=0.25, beta=1.0, replicate=0))
    b = make_data(by(tasks, method="birl", coverage=0.25, beta=5.0, replicate=0))
    assert same_demonstrations(a.data, b.data)
    # coverage is a data setting: more coverage, more data
    c = make_data(by(tasks, method="birl", coverage=1.0, beta=1.0, replicate=0))
    assert len(c.data) > len(a.data)


def test_replicates_differ():
    tasks = expand(make_study())
    for label in ("birl", "brex"):
        a = make_data(by(tasks, method=label, replicate=0))
        b = make_data(by(tasks, method=label, replicate=1))
        assert not np.array_equal(a.w_true, b.w_true)
        assert not np.array_equal(a.world.mdp.features, b.world.mdp.features)
    a = make_data(by(tasks, method="birl", replicate=0))
    b = make_data(by(tasks, method="birl", replicate=1))
    assert not same_demonstrations(a.data, b.data)
    assert len({by(tasks, method="birl", replicate=r).fit_seed for r in range(2)}) == 2


def test_fit_seeds_differ_by_method():
    tasks = [t for t in expand(make_study()) if t.replicate == 0]
    assert len({t.fit_seed for t in tasks}) == len(tasks)


def test_ranked_and_random_preferences_differ():
    tasks = expand(make_study({"method": ["brex"], "preferences": ["ranked", "random"]}))
    ranked = make_data(by(tasks, preferences="ranked", replicate=0))
    rand = make_data(by(tasks, preferences="random", replicate=0))
    assert np.array_equal(ranked.w_true, rand.w_true)  # one world
    assert not same_preferences(ranked.data, rand.data)

    # the ranked rollouts of the mixed rationalities (up to beta 50) return more, on average,
    # than the uniform random policy's
    def mean_return(d):
        return float((d.data.feature_counts @ d.w_true).mean())

    assert mean_return(ranked) > mean_return(rand)


# --- coverage -------------------------------------------------------------------------
@pytest.mark.parametrize("coverage", [0.25, 0.5, 1.0])
@pytest.mark.parametrize("method", ["birl", "brex"])
def test_coverage_by_trajectories_reaches_the_target(coverage, method):
    s = make_study({"method": [method], "coverage": [coverage]}, design="trajectories", horizon=4)
    for task in expand(s):
        d = make_data(task)
        live = ~d.world.mdp.terminal
        if method == "birl":
            states = d.data.states
            # whole trajectories: their ids are consecutive from 0
            assert np.array_equal(np.unique(d.data.trajectory), np.arange(d.data.n_trajectories))
        else:
            states = np.concatenate([steps[:, 0] for steps in d.data.trajectories])
        seen = np.zeros(d.world.mdp.n_states, dtype=bool)
        seen[states] = True
        reached = np.count_nonzero(seen & live) / np.count_nonzero(live)
        assert reached == pytest.approx(d.coverage_achieved)
        assert d.coverage_achieved >= coverage - 1e-12


def test_coverage_by_pairs():
    s = make_study({"method": ["birl"], "coverage": [0.5, 1.0]}, design="pairs")
    for task in expand(s):
        d = make_data(task)
        live = int(np.count_nonzero(~d.world.mdp.terminal))
        assert np.unique(d.data.states).size == len(d.data)  # isolated pairs, one per state
        assert len(d.data) == pytest.approx(task.settings.coverage * live, abs=1)


def test_n_trajectories_counts_trajectories():
    s = make_study({"method": ["birl", "brex"], "n_trajectories": [3, 6]})
    tasks = expand(s)
    for n in (3, 6):
        d = make_data(by(tasks, method="birl", n_trajectories=n, replicate=0))
        assert d.data.n_trajectories == n
        p = make_data(by(tasks, method="brex", n_trajectories=n, replicate=0))
        assert p.data.n_trajectories == n


# --- ids ------------------------------------------------------------------------------
ID_SCRIPT = """
import json
from pm_birl.experiments.study import Study
from pm_birl.experiments.study.tasks import expand
s = Study(**json.loads({kw!r}))
print(json.dumps([[t.coords, t.id, t.fit_seed] for t in expand(s)]))
"""


def test_ids_stable_across_processes_and_orders():
    kw = {
        "name": "ids",
        "axes": {"method": ["birl", "brex"], "coverage": [0.5, 1.0]},
        "replicates": 2,
        "fixed": WORLD,
    }
    here = {json.dumps(t.coords, sort_keys=True): (t.id, t.fit_seed) for t in expand(Study(**kw))}
    assert len({v[0] for v in here.values()}) == len(here)  # one id per task
    # another process, another hash seed, the axes and their values in another order
    other = kw | {"axes": {"coverage": [1.0, 0.5], "method": ["brex", "birl"]}}
    env = os.environ | {"PYTHONHASHSEED": "12345"}
    out = subprocess.run(
        [sys.executable, "-c", ID_SCRIPT.format(kw=json.dumps(other))],
        capture_output=True, text=True, check=True, env=env, timeout=120,
    )  # fmt: skip
    there = {json.dumps(c, sort_keys=True): (i, seed) for c, i, seed in json.loads(out.stdout)}
    assert there == here
    # a study of more replicates or another name holds the same tasks
    more = {t.id for t in expand(Study(**(kw | {"replicates": 3, "name": "more"})))}
    assert {v[0] for v in here.values()} < more


@pytest.mark.parametrize(
    "change",
    [
        {"seed": 6},
        {"fixed": WORLD | {"draws": 999}},
        {"fixed": WORLD | {"slip": 0.2}},
        {"methods": {"birl": {"prior_scale": 2.0}}},
    ],
    ids=["seed", "draws", "slip", "method"],
)
def test_ids_change_with_a_setting(change):
    kw = {"name": "ids", "axes": {"method": ["birl"]}, "replicates": 2, "fixed": WORLD}
    before = [t.id for t in expand(Study(**kw))]
    after = [t.id for t in expand(Study(**(kw | change)))]
    assert len(set(before)) == 2
    assert set(before).isdisjoint(after)
