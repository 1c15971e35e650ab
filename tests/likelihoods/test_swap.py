"""``pm_birl.swap_data`` and the checks that travel with the data (issue 9).

The reproducers of the issue run in subprocesses: before the checks, they crashed the
interpreter (SIGSEGV, SIGABRT) or returned a NaN / -inf logp.
"""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import pm_birl
from pm_birl.errors import DemonstrationError, ParameterError, WorldError

W = np.array([0.3, -0.2])


@pytest.fixture(scope="module")
def worlds():
    a = pm_birl.GridWorld(size=4, n_features=2, seed=0)
    b = pm_birl.GridWorld(size=5, n_features=2, seed=1)
    return (
        a,
        pm_birl.demonstrate(a, [1.0, -1.0], rng=0),
        b,
        pm_birl.demonstrate(b, [1.0, -1.0], rng=1),
    )


def test_round_trip_equals_a_fresh_model(worlds):
    a, da, b, db = worlds
    model = pm_birl.boltzmann_model(a, da)
    assert pm_birl.swap_data(model, world=b, demonstrations=db) is model
    fresh = pm_birl.boltzmann_model(b, db)
    assert len(db) != len(da) and b.mdp.n_states != a.mdp.n_states  # shapes really change
    assert model.compile_logp()({"w": W}) == pytest.approx(
        fresh.compile_logp()({"w": W}), abs=1e-12
    )
    assert len(model.coords["demo"]) == len(db)
    assert len(model.coords["state"]) == b.mdp.n_states


def test_demonstrations_only_round_trip(worlds):
    a, da, _, _ = worlds
    db = pm_birl.demonstrate(a, [-1.0, 1.0], rng=5)
    model = pm_birl.boltzmann_model(a, da)
    pm_birl.swap_data(model, demonstrations=db)
    fresh = pm_birl.boltzmann_model(a, db)
    assert model.compile_logp()({"w": W}) == pytest.approx(
        fresh.compile_logp()({"w": W}), abs=1e-12
    )


def _unchanged(model, before):
    return all(np.array_equal(v.get_value(), before[v.name]) for v in model.data_vars)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        (dict(world="not a world"), WorldError, "must be a pm_birl world"),
        (dict(world=pm_birl.GridWorld(size=4, n_features=3, seed=0)), WorldError, "3 features"),
        (dict(world=pm_birl.GridWorld(size=4, n_features=2, seed=0, discount=0.5)), WorldError,
         "discount"),
        (dict(demonstrations=(1, 2)), DemonstrationError, "must be pm_birl.Demonstrations"),
        (dict(demonstrations=pm_birl.Demonstrations([99], [0])), DemonstrationError, "99"),
        (dict(), ParameterError, "got none"),
    ],
)  # fmt: skip
def test_each_bad_input_is_named_and_nothing_changes(worlds, kwargs, error, match):
    a, da, _, _ = worlds
    model = pm_birl.boltzmann_model(a, da)
    before = {v.name: v.get_value().copy() for v in model.data_vars}
    with pytest.raises(error, match=match):
        pm_birl.swap_data(model, **kwargs)
    assert _unchanged(model, before)


def test_world_that_the_current_demonstrations_do_not_fit(worlds):
    _, _, b, db = worlds
    small = pm_birl.GridWorld(size=3, n_features=2, seed=0)
    model = pm_birl.boltzmann_model(b, db)
    with pytest.raises(DemonstrationError, match="current demonstrations"):
        pm_birl.swap_data(model, world=small)


def test_not_a_model():
    with pytest.raises(ParameterError, match="model_or_compiled"):
        pm_birl.swap_data(object(), demonstrations=None, world=1)


def test_compiled_model_swap_and_shape_it_cannot_take(worlds):
    nutpie = pytest.importorskip("nutpie")
    a, da, b, _ = worlds
    compiled = nutpie.compile_pymc_model(pm_birl.boltzmann_model(a, da))
    other = pm_birl.GridWorld(size=4, n_features=2, seed=3)
    swapped = pm_birl.swap_data(
        compiled, world=other, demonstrations=pm_birl.demonstrate(other, [1.0, -1.0], rng=3)
    )
    assert swapped is not compiled
    trace = nutpie.sample(swapped, draws=30, tune=30, chains=1, progress_bar=False, seed=1)
    assert np.isfinite(trace.posterior["w"].values).all()
    with pytest.raises(WorldError, match=r"only worlds of its own \(16, 4\)"):
        pm_birl.swap_data(compiled, world=b)


# --- preferences ---------------------------------------------------------------------------


def _preferences(world, seed, n_trajectories, pairs=None):
    w = np.linspace(1.0, -1.0, world.n_features)
    trajs = pm_birl.rollouts(
        world, w, n_trajectories=n_trajectories, horizon=6, beta=[None, 0.5], rng=seed
    )
    if pairs is not None:
        return pm_birl.Preferences(world, trajs, pairs)
    return pm_birl.rank_by_return(trajs, w, world)


@pytest.fixture(scope="module")
def preference_worlds():
    a = pm_birl.GridWorld(size=4, n_features=2, seed=0)
    b = pm_birl.GridWorld(size=5, n_features=2, seed=1)
    return a, _preferences(a, 0, 6), b, _preferences(b, 1, 8)


def test_preferences_round_trip_equals_a_fresh_model(preference_worlds):
    a, pa, b, pb = preference_worlds
    model = pm_birl.preference_model(a, pa)
    assert pm_birl.swap_data(model, preferences=pb) is model
    assert pa.n_pairs != pb.n_pairs  # the number of pairs really changes
    fresh = pm_birl.preference_model(b, pb)
    assert model.compile_logp()({"w": W}) == pytest.approx(
        fresh.compile_logp()({"w": W}), abs=1e-12
    )
    assert len(model.coords["pair"]) == pb.n_pairs
    assert model["preferred"].get_value().tolist() == [1] * pb.n_pairs


def test_preferences_into_a_compiled_model(preference_worlds):
    nutpie = pytest.importorskip("nutpie")
    a, pa, b, pb = preference_worlds
    compiled = nutpie.compile_pymc_model(pm_birl.preference_model(a, pa))
    same_shape = _preferences(a, 7, 6, pairs=pa.pairs)  # other trajectories, same shapes
    assert not np.array_equal(same_shape.phi_better, pa.phi_better)
    swapped = pm_birl.swap_data(compiled, preferences=same_shape)
    assert swapped is not compiled
    trace = nutpie.sample(swapped, draws=30, tune=30, chains=1, progress_bar=False, seed=1)
    assert np.isfinite(trace.posterior["w"].values).all()
    # another number of pairs (phi_worse, phi_better and the observed `preferred` swapped
    # together): the same draws as a fresh compile of a model built on them
    assert pb.n_pairs != pa.n_pairs
    other = pm_birl.swap_data(compiled, preferences=pb)
    fresh = nutpie.compile_pymc_model(pm_birl.preference_model(b, pb))
    runs = [
        nutpie.sample(c, draws=30, tune=30, chains=1, progress_bar=False, seed=2)
        for c in (other, fresh)
    ]
    np.testing.assert_array_equal(runs[0].posterior["w"].values, runs[1].posterior["w"].values)


@pytest.mark.parametrize(
    ("build", "preferences", "match"),
    [
        ("preference", (1, 2), "must be pm_birl.Preferences"),
        ("preference", "three_features", "have 3 features; the model's weights `w` have 2"),
        ("boltzmann", "same", "this model has no preference data"),
    ],
)
def test_bad_preferences_are_named_and_nothing_changes(preference_worlds, build, preferences,
                                                       match):  # fmt: skip
    a, pa, _, _ = preference_worlds
    if build == "preference":
        model = pm_birl.preference_model(a, pa)
    else:
        model = pm_birl.boltzmann_model(a, pm_birl.demonstrate(a, [1.0, -1.0], rng=0))
    if preferences == "three_features":
        preferences = _preferences(pm_birl.GridWorld(size=4, n_features=3, seed=0), 0, 6)
    elif preferences == "same":
        preferences = pa
    before = {v.name: v.get_value().copy() for v in model.data_vars}
    with pytest.raises(DemonstrationError, match=match):
        pm_birl.swap_data(model, preferences=preferences)
    assert _unchanged(model, before)


def test_world_into_a_preference_model_is_refused(preference_worlds):
    a, pa, b, _ = preference_worlds
    with pytest.raises(WorldError, match="has no world data"):
        pm_birl.swap_data(pm_birl.preference_model(a, pa), world=b)


# --- the reproducers, each in a fresh interpreter ----------------------------------

_SETUP = """
import sys, numpy as np, pymc as pm, pm_birl
world = pm_birl.GridWorld(size=4, n_features=2, seed=0)
demos = pm_birl.demonstrate(world, [1.0, -1.0], rng=0)
model = pm_birl.boltzmann_model(world, demos, beta=5.0)
mdp = world.mdp
def logp_after(name, value):
    with model:
        pm.set_data({name: value})
    return model.compile_logp()(model.initial_point())
try:
{body}
    print("NO ERROR", flush=True); sys.exit(2)
except pm_birl.PMBirlError as exc:
    print(type(exc).__name__, exc, flush=True); sys.exit(0)
"""

_REPRODUCERS = {
    "indices": ("bad = mdp.indices.copy(); bad[3] = 10**6\n"
                "print(logp_after('transition_indices', bad))",
                r"transition_indices\[3\] is outside"),
    "indptr": ("bad = mdp.indptr.copy(); bad[5] = bad[4] - 1\n"
               "print(logp_after('transition_indptr', bad))", "transition_indptr"),
    "row_sum": ("print(logp_after('transition_probs', mdp.probs * 1.5))", "does not sum to 1"),
    "negative": ("bad = mdp.probs.copy(); bad[0] = -0.5\n"
                 "print(logp_after('transition_probs', bad))", r"transition_probs\[0\]"),
    "inf_feature": ("bad = mdp.features.copy(); bad[1, 0, 0] = np.inf\n"
                    "print(logp_after('features', bad))", r"features\[1, 0, 0\]"),
    "nan_feature": ("bad = mdp.features.copy(); bad[1, 0, 0] = np.nan\n"
                    "print(logp_after('features', bad))", r"features\[1, 0, 0\] is NaN"),
    "nan_prob": ("bad = mdp.probs.copy(); bad[2] = np.nan\n"
                 "print(logp_after('transition_probs', bad))", r"transition_probs\[2\] is NaN"),
    "demo_state": ("bad = demos.states.copy(); bad[0] = 19\n"
                   "print(logp_after('demo_state', bad))", "demo_state"),
    "demo_action": ("bad = demos.actions.copy(); bad[0] = 7\n"
                    "print(logp_after('demo_action', bad))", "demo_action"),
    "swap_nan_probs": ("bad = mdp.probs.copy(); bad[2] = np.nan\n"
                       "pm_birl.swap_data(model, world=pm_birl.CompiledMDP(features=mdp.features,"
                       " indptr=mdp.indptr, indices=mdp.indices, probs=bad,"
                       " action_mask=mdp.action_mask, terminal=mdp.terminal,"
                       " discount=mdp.discount))",
                       "probs"),
    "with_data_indices": ("import nutpie\n"
                          "c = nutpie.compile_pymc_model(model)\n"
                          "bad = mdp.indices.copy(); bad[3] = 10**6\n"
                          "pm_birl.swap_data(c, world=pm_birl.CompiledMDP(features=mdp.features,"
                          " indptr=mdp.indptr, indices=bad, probs=mdp.probs,"
                          " action_mask=mdp.action_mask, terminal=mdp.terminal,"
                          " discount=mdp.discount))",
                          "indices"),
}  # fmt: skip


def _run(body: str) -> subprocess.CompletedProcess:
    code = _SETUP.replace("{body}", textwrap.indent(body, "    "))
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=600
    )


@pytest.mark.parametrize("case", sorted(_REPRODUCERS))
def test_reproducer_ends_in_a_named_error(case):
    body, match = _REPRODUCERS[case]
    proc = _run(body)
    assert proc.returncode == 0, (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
    assert re.search(match, proc.stdout), proc.stdout


def test_raw_with_data_out_of_range_does_not_crash():
    """Raw ``with_data`` of a bad ``demo_state``: nutpie stops with an error, no heap damage.

    nutpie's compiled logp catches the graph's exception and returns only an error code, so
    the sampler reports failed initialisation, and neither its message nor its chain names
    the array; ``swap_data`` is the way that names it. docs/conventions.md and the
    ``swap_data`` docstring say so: if nutpie ever passes the message on (the check on
    ``hidden`` below fails), update them.
    """
    body = (
        "import nutpie\n"
        "c = nutpie.compile_pymc_model(model)\n"
        "bad = demos.states.copy(); bad[0] = 10**6\n"
        "try:\n"
        "    nutpie.sample(c.with_data(demo_state=bad), draws=20, tune=20, chains=1,"
        " progress_bar=False, seed=1)\n"
        "except RuntimeError as exc:\n"
        "    text = str(exc) + repr(exc.__cause__) + repr(exc.__context__)\n"
        "    hidden = 'demo_state' not in text and exc.__cause__ is None\n"
        "    print('hidden' if hidden else 'named', flush=True)\n"
        "    raise pm_birl.DemonstrationError(f'sampler error: {exc}') from None\n"
    )
    proc = _run(body)
    assert proc.returncode == 0, (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
    assert "sampler error: All initialization points failed" in proc.stdout
    assert "Logp function returned error" in proc.stdout
    assert "hidden" in proc.stdout.split()
