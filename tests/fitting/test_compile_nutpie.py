"""compile_nutpie: nutpie's compiled model with its C entry points cached on disk."""

import json
import subprocess
import sys
import textwrap

import numpy as np
import nutpie
import pytest

import pm_birl
from pm_birl.fitting import compile_nutpie as cn
from pm_birl.fitting.compile_nutpie import compile_nutpie

SAMPLE = {"draws": 60, "tune": 60, "chains": 2, "cores": 1, "progress_bar": False}


@pytest.fixture(scope="module")
def task():
    world = pm_birl.GridWorld(size=3, n_features=2, slip=0.1, discount=0.9, seed=0)
    w = np.array([1.0, -0.5])
    demos = pm_birl.demonstrate(world, w, coverage=1.0, rng=0)
    return world, w, demos


def _draws(compiled, seed=5):
    return nutpie.sample(compiled, seed=seed, **SAMPLE).posterior["w"].values


@pytest.mark.slow  # tests/fitting/test_fit.py compares fit(method="nuts") with pm.sample
def test_same_draws_as_nutpies_own_compile(task):
    world, _, demos = task
    model = pm_birl.boltzmann_model(world, demos, beta=2.0)
    ours = compile_nutpie(model)
    theirs = nutpie.compile_pymc_model(model)
    assert ours.n_dim == theirs.n_dim == 2
    assert ours.shapes == theirs.shapes
    np.testing.assert_array_equal(_draws(ours), _draws(theirs))


def test_logp_matches_the_model(task):
    world, _, demos = task
    model = pm_birl.boltzmann_model(world, demos, beta=2.0)
    compiled = compile_nutpie(model)
    point = np.array([0.3, -0.7])
    logp, grad = compiled.logp_func(point)
    expected = model.compile_logp()({"w": point})
    assert float(logp) == pytest.approx(float(expected), rel=1e-12)
    assert np.all(np.isfinite(grad)) and grad.shape == (2,)


def test_with_data_equals_a_fresh_compile(task):
    """Swapping demonstrations of another length into the cached model draws what a fresh
    compile of the new data draws."""
    world, w, demos = task
    other = pm_birl.demonstrate(world, -w, coverage=0.5, rng=3)
    assert len(other.states) != len(demos.states)
    compiled = compile_nutpie(pm_birl.boltzmann_model(world, demos, beta=2.0))
    swapped = pm_birl.swap_data(compiled, world=world, demonstrations=other)
    fresh = compile_nutpie(pm_birl.boltzmann_model(world, other, beta=2.0))
    np.testing.assert_array_equal(_draws(swapped), _draws(fresh))
    # and the swap does not change the model it came from
    np.testing.assert_array_equal(
        _draws(compiled), _draws(compile_nutpie(pm_birl.boltzmann_model(world, demos, beta=2.0)))
    )


def test_bad_data_in_the_graph_fails_sampling_not_the_process(task):
    """A check inside the graph makes the wrapper return nutpie's error code, as nutpie's
    own wrapper does: sampling fails with an exception and the process lives on."""
    world, _, demos = task
    compiled = compile_nutpie(pm_birl.boltzmann_model(world, demos, beta=2.0))
    bad = compiled.with_data(demo_action=np.full(len(demos.states), 99, dtype=np.int64))
    with pytest.raises(Exception, match="initialization|failed|logp"):
        _draws(bad)


def test_uncacheable_graph_falls_back_to_nutpie(task, monkeypatch, caplog):
    world, _, demos = task
    model = pm_birl.boltzmann_model(world, demos, beta=2.0)
    monkeypatch.setattr(cn, "_graph_key", lambda fn: None)
    calls = []
    monkeypatch.setattr(nutpie, "compile_pymc_model", lambda *a, **k: calls.append((a, k)) or k)
    with caplog.at_level("INFO", logger=cn.__name__):
        compiled = compile_nutpie(model, var_names=["w"])
    assert calls == [((model,), {"var_names": ["w"], "initial_points": None})]
    assert compiled == {"var_names": ["w"], "initial_points": None}
    assert "not disk-cacheable" in caplog.text


_CHILD = textwrap.dedent(
    """
    import json, numpy as np, pm_birl
    from pm_birl.fitting.compile_nutpie import compile_nutpie
    world = pm_birl.GridWorld(size=3, n_features=2, slip=0.1, discount=0.9, seed=0)
    demos = pm_birl.demonstrate(world, np.array([1.0, -0.5]), coverage=1.0, rng=0)
    c = compile_nutpie(pm_birl.boltzmann_model(world, demos, beta=2.0))
    print(json.dumps([c.compiled_logp_func.cache_hits, c.compiled_expand_func.cache_hits]))
    """
)


def test_a_second_process_loads_the_wrappers_from_disk():
    """The point of the module: a fresh process finds both C wrappers in the disk cache."""
    for _ in range(2):  # a first run on a cold cache is the one that fills it
        out = subprocess.run(
            [sys.executable, "-c", _CHILD], capture_output=True, text=True, check=True
        )
        hits = json.loads(out.stdout.strip().splitlines()[-1])
        if hits == [1, 1]:
            break
    assert hits == [1, 1]
