"""One study task on a worker: compiled once per shape, data swapped in, the same result as
a fresh compile, failures recorded, a distance trace per iteration for every method."""

from __future__ import annotations

import numpy as np
import pytest

from pm_birl.experiments.study.card import Study
from pm_birl.experiments.study.tasks import expand, make_data
from pm_birl.experiments.study.worker import (
    CompileCache,
    _running_mean,
    distance,
    run_task,
    shape_key,
    thread_cache,
)

TINY = {"size": 3, "n_features": 2, "draws": 40, "tune": 40, "chains": 2, "horizon": 5}


def tiny(labels, **changes) -> Study:
    fixed = TINY | changes.pop("fixed", {})
    return Study(
        name="tiny",
        axes={"method": labels, "coverage": [0.5, 1.0]} | changes.pop("axes", {}),
        replicates=changes.pop("replicates", 2),
        fixed=fixed,
        methods=changes.pop("methods", {}),
    )


def test_distance_compares_the_directions_of_the_centred_weights():
    w = np.array([1.0, -1.0, 0.5])
    # a constant and a positive scale change no policy: no distance
    assert distance(w, 3.0 * w + 7.0) == pytest.approx(0.0, abs=1e-12)
    c = w - w.mean()
    orthogonal = np.cross(c, np.ones(3))  # centred and orthogonal to c
    est = np.array([-w, orthogonal, np.zeros(3)])
    np.testing.assert_allclose(distance(w, est), [2.0, np.sqrt(2.0), np.sqrt(2.0)])


def test_running_mean_pools_the_chains_draw_by_draw():
    draws = np.arange(2 * 3 * 1, dtype=float).reshape(2, 3, 1)  # chains (0,1,2) and (3,4,5)
    np.testing.assert_allclose(_running_mean(draws)[:, 0], [1.5, 2.0, 2.5])


@pytest.fixture(scope="module")
def records():
    """Every method of a tiny study, run in this thread with a fresh compile cache."""
    study = tiny(["birl", "map", "advi", "avril", "trajectory", "brex"],
                 methods={"advi": {"options": {"n": 300}}, "avril": {"options": {"n_steps": 50}},
                          "trajectory": {"iterations": 3}},
                 fixed={"design": "trajectories"})  # fmt: skip
    cache = thread_cache()
    cache.models.clear()
    before = cache.compilations
    tasks = expand(study)
    return study, tasks, [run_task(t) for t in tasks], cache.compilations - before


def test_every_method_runs_and_reports(records):
    study, tasks, recs, _ = records
    assert [r["status"] for r in recs] == ["ok"] * len(tasks), [r["error"] for r in recs]
    for task, r in zip(tasks, recs, strict=True):
        assert len(r["w_mean"]) == len(r["w_true"]) == 2
        assert len(r["reward_true"]) == len(r["reward_mean"]) == 9
        assert r["n_iterations"] == len(r["distance"]) >= 1
        assert np.all(np.isfinite(r["distance"]))
        expected = {"birl": 40, "brex": 40, "avril": 50, "trajectory": 3}.get(task.label)
        if expected is not None:
            assert r["n_iterations"] == expected, task.label
        if task.label == "advi":
            assert r["n_iterations"] == 300 // (300 // 200) + (300 % (300 // 200) != 0)
        if task.label in ("birl", "brex"):  # MCMC: diagnostics
            assert np.isfinite(r["r_hat_max"]) and r["divergences"] >= 0
        else:
            assert np.isnan(r["r_hat_max"])
        # the final iterate of an optimiser is its estimate
        if task.label == "map":
            assert r["distance"][-1] == pytest.approx(
                distance(np.array(r["w_true"]), np.array(r["w_mean"])), abs=1e-9
            )


def test_one_compile_per_shape_then_swaps(records):
    study, tasks, recs, compilations = records
    keys = {}
    for task, r in zip(tasks, recs, strict=True):
        key = shape_key(task, make_data(task))
        keys.setdefault(key, []).append(r["compiled"])
    for key, flags in keys.items():
        if key[0] == "trajectory":  # the trajectory fit builds its model in each call
            assert all(flags)
        else:
            assert flags[0] and not any(flags[1:]), key
    assert compilations == sum(sum(f) for f in keys.values())


def test_a_swapped_model_gives_the_fresh_compile_result(records):
    """Task results do not depend on which tasks ran before on the worker."""
    study, tasks, recs, _ = records
    for label in ("birl", "map", "brex"):
        i = max(i for i, t in enumerate(tasks) if t.label == label)  # a task that swapped
        assert not recs[i]["compiled"]
        thread_cache().models.clear()
        fresh = run_task(tasks[i])
        assert fresh["compiled"]
        np.testing.assert_array_equal(fresh["w_mean"], recs[i]["w_mean"])
        np.testing.assert_array_equal(fresh["distance"], recs[i]["distance"])


def test_a_failing_task_is_recorded_not_raised():
    study = tiny(["bad"], methods={"bad": {"likelihood": "boltzmann", "method": "map",
                                           "options": {"bogus": 1}}}, replicates=1)  # fmt: skip
    rec = run_task(expand(study)[0])
    assert rec["status"] == "failed"
    assert "bogus" in rec["error"] and rec["seconds"] > 0


def test_compile_cache_counts_builds():
    cache = CompileCache()
    built = []
    for _ in range(3):
        model, seconds, fresh = cache.get(("k",), lambda: built.append(1) or "model")
    assert built == [1] and model == "model" and cache.compilations == 1 and not fresh
