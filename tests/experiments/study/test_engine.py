"""The study engine on dask.distributed: 1 vs 2 workers, compile once, resume, failures,
SIGKILL, and the results (Dataset, netCDF, table).

One tiny study (a 3x3 grid, 2 features, 30 + 30 draws of 2 chains; BIRL, MAP, AVRIL and a
method whose option AVRIL rejects) runs on a fresh one-worker cluster; the cluster then
grows to two workers (the first one warm, the second fresh) and the study runs again into
another directory. Every other test reads these two runs or reuses the two-worker cluster,
whose workers have compiled every shape by then.
"""

import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest
import xarray as xr

import pm_birl.experiments.study.engine as engine
from pm_birl.errors import ParameterError
from pm_birl.experiments.study import Study, load_results, run_study
from pm_birl.experiments.study.tasks import expand, make_data
from pm_birl.experiments.study.worker import shape_key

distributed = pytest.importorskip("distributed")

#: The tiny study's settings; `bad` is AVRIL with an option that it rejects (at once).
KW = {
    "name": "tiny",
    "axes": {"coverage": [1.0, 0.5], "method": ["birl", "map", "avril", "bad"]},
    "replicates": 2,
    "fixed": {"size": 3, "n_features": 2, "draws": 30, "tune": 30, "chains": 2},
    "methods": {"bad": {"likelihood": "boltzmann", "method": "avril", "options": {"bogus": 1}}},
}
TINY = Study(**KW)
TASKS = expand(TINY)
N_TASKS = 16
#: What changes from run to run (timings, where and whether it compiled).
RUN_FIELDS = {"worker", "seconds", "compile_seconds", "fit_seconds", "compiled"}
OK_FIELDS = {
    "id", "coords", "status", "error", "worker", "w_true", "w_mean", "reward_true",
    "reward_mean", "distance", "centred_cosine", "nevd", "policy_accuracy", "r_hat_max",
    "ess_bulk_min", "ess_tail_min", "divergences", "compiled", "compile_seconds",
    "fit_seconds", "seconds", "n_iterations", "n_demonstrations", "coverage_achieved",
}  # fmt: skip
FAILED_FIELDS = {"id", "coords", "status", "error", "worker", "seconds", "compiled"}


def outcome(record: dict) -> dict:
    """A record without what changes from run to run."""
    assert not any(isinstance(v, float) and np.isnan(v) for v in record.values()), record
    return {k: v for k, v in record.items() if k not in RUN_FIELDS}


def records_on_disk(out) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in (out / "tasks").glob("*.json")}


@pytest.fixture(scope="module")
def cluster():
    """A local cluster of one single-threaded worker process (grown to two by ``two``)."""
    cl = distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",
        silence_logs=logging.ERROR,
    )
    client = distributed.Client(cl)
    yield cl, client
    client.close()
    cl.close()


@pytest.fixture(scope="module")
def one(cluster, tmp_path_factory):
    """TINY on one fresh worker."""
    cl, client = cluster
    assert len(client.scheduler_info()["workers"]) == 1
    return run_study(TINY, client, out=tmp_path_factory.mktemp("one") / "out", progressbar=False)


@pytest.fixture(scope="module")
def two(cluster, one, tmp_path_factory):
    """TINY again on two workers: the first warm from ``one``, the second fresh."""
    cl, client = cluster
    cl.scale(2)
    client.wait_for_workers(2, timeout=120)
    return run_study(TINY, client, out=tmp_path_factory.mktemp("two") / "out", progressbar=False)


@pytest.fixture(scope="module")
def shapes():
    """Each task's compile key."""
    return {t.id: shape_key(t, make_data(t)) for t in TASKS}


# --- 1 vs 2 workers -------------------------------------------------------------------
def test_one_and_two_workers_give_identical_results(one, two):
    assert (one.workers, two.workers) == (1, 2)
    assert len({r["worker"] for r in one.records}) == 1
    assert len({r["worker"] for r in two.records}) == 2  # both workers ran tasks
    assert (
        [r["id"] for r in one.records] == [t.id for t in TASKS] == [r["id"] for r in two.records]
    )
    for a, b in zip(one.records, two.records, strict=True):
        assert outcome(a) == outcome(b), a["coords"]
    ok = [r for r in one.records if r["status"] == "ok"]
    assert len(ok) == 12
    assert all(len(r["distance"]) == r["n_iterations"] for r in ok)
    assert {r["n_iterations"] for r in ok if r["coords"]["method"] == "birl"} == {30}


def test_records_are_complete(one):
    for r in one.records:
        assert set(r) == (OK_FIELDS if r["status"] == "ok" else FAILED_FIELDS), r["coords"]
        if r["status"] == "ok":
            assert len(r["w_mean"]) == len(r["w_true"]) == 2
            assert len(r["reward_mean"]) == len(r["reward_true"]) == 9
            assert np.isfinite(r["distance"]).all() and np.isfinite(r["w_mean"]).all()


# --- compile once per shape -----------------------------------------------------------
@pytest.mark.parametrize("run", ["one", "two"])
def test_compiles_once_per_shape_and_worker(run, request, shapes):
    result = request.getfixturevalue(run)
    groups: dict[tuple, list[dict]] = {}
    for r in result.records:  # failed tasks too: a model built before a fit failed counts
        groups.setdefault((r["worker"], shapes[r["id"]]), []).append(r)
    for (worker, key), members in groups.items():
        compiled = [r for r in members if r["compiled"]]
        # once on a fresh worker; in `two` the first worker is warm from `one`
        assert len(compiled) == 1 if run == "one" else len(compiled) <= 1, (worker, key)
        for r in members:
            if not r["compiled"] and r["status"] == "ok":
                assert r["compile_seconds"] == 0.0
    n_keys = len({shapes[r["id"]] for r in result.records})
    assert result.compilations <= len(groups)
    assert result.dataset.attrs["compilations"] == result.compilations
    if run == "one":  # a fresh worker: every shape compiled once, on it (AVRIL's model
        # is built by whichever of `avril` and `bad`, which share its shape, runs first)
        assert result.compilations == n_keys


def test_placement_balances_the_workers_and_splits_few_groups():
    from pm_birl.experiments.study.engine import placement

    # three shapes of 40 tasks on 2 workers: 60 tasks each, one shape split (4 compiles)
    plan = placement([40, 40, 40], 2)
    per_worker = [sum(c for p in plan for w, c in p if w == k) for k in range(2)]
    assert per_worker == [60, 60] and sum(len(p) for p in plan) == 4
    assert [sum(c for _, c in p) for p in plan] == [40, 40, 40]
    assert placement([3], 1) == [[(0, 3)]]
    assert placement([2, 2], 3) == [[(0, 2)], [(1, 2)]]  # a worker may idle, no split


# --- failures -------------------------------------------------------------------------
def test_a_failing_fit_is_recorded_and_the_others_finish(one):
    failed = [r for r in one.records if r["status"] == "failed"]
    assert {r["coords"]["method"] for r in failed} == {"bad"} and len(failed) == 4
    for r in failed:
        assert "bogus" in r["error"], r["error"]
    assert one.n_failed == 4 and one.n_missing == 0
    on_disk = records_on_disk(one.out)
    assert len(on_disk) == N_TASKS
    assert {k for k, r in on_disk.items() if r["status"] == "failed"} == {r["id"] for r in failed}


def test_an_error_outside_the_fit_is_recorded(tmp_path, monkeypatch):
    """A task that raises where it runs (not inside run_task's own recording: e.g. a worker
    killed while running it) is recorded as failed; the other tasks go on. In-process
    workers, so that the patched run_task is the one that runs; nothing is fitted."""
    import pm_birl.experiments.study.worker as worker

    victim = TASKS[2].id
    failing = {victim}

    def fake(task):
        if task.id in failing:
            raise RuntimeError("the worker went away")
        return {"id": task.id, "coords": task.coords, "worker": "here", "status": "ok",
                "error": "", "compiled": False}  # fmt: skip

    monkeypatch.setattr(worker, "run_task", fake)
    with distributed.Client(
        processes=False, n_workers=1, threads_per_worker=1, dashboard_address=":0"
    ) as client:
        result = run_study(TINY, client, out=tmp_path / "out", progressbar=False)
    statuses = {r["id"]: r["status"] for r in result.records}
    assert statuses.pop(victim) == "failed"
    assert set(statuses.values()) == {"ok"} and len(statuses) == N_TASKS - 1
    (bad,) = [r for r in result.records if r["id"] == victim]
    assert bad["error"] == "RuntimeError: the worker went away"
    assert records_on_disk(tmp_path / "out")[victim]["status"] == "failed"
    # a rerun counts the failed task as done; with retry_failed it runs it (alone) again
    ok_before = {k: r for k, r in records_on_disk(tmp_path / "out").items() if k != victim}
    failing.clear()  # the cause is gone
    with distributed.Client(
        processes=False, n_workers=1, threads_per_worker=1, dashboard_address=":0"
    ) as client:
        again = run_study(TINY, client, out=tmp_path / "out", progressbar=False)
        assert json.loads((tmp_path / "out" / "run.json").read_text())["ran"] == 0
        assert again.n_failed == 1
        again = run_study(TINY, client, out=tmp_path / "out", progressbar=False, retry_failed=True)
    assert json.loads((tmp_path / "out" / "run.json").read_text())["ran"] == 1
    assert again.n_failed == 0
    after = records_on_disk(tmp_path / "out")
    assert {k: r for k, r in after.items() if k in ok_before} == ok_before


def test_without_out_the_results_stay_in_memory(tmp_path, monkeypatch, capsys):
    import pm_birl.experiments.study.worker as worker

    def fake(task):
        return {"id": task.id, "coords": task.coords, "worker": "here", "status": "ok",
                "error": "", "compiled": False, "nevd": float("nan")}  # fmt: skip

    monkeypatch.setattr(worker, "run_task", fake)
    monkeypatch.chdir(tmp_path)
    with distributed.Client(
        processes=False, n_workers=1, threads_per_worker=1, dashboard_address=":0"
    ) as client:
        result = run_study(TINY, client, progressbar=True)
    assert result.out is None and list(tmp_path.iterdir()) == []
    # asked for, the bar is shown where stderr is not a terminal: as text lines, the last
    # one at the end of the tasks
    err = capsys.readouterr().err
    assert f"{TINY.name}: tasks" in err and f"{len(TASKS)}/{len(TASKS)}" in err
    assert [r["id"] for r in result.records] == [t.id for t in TASKS]
    assert all(r["nevd"] is None for r in result.records)  # as a file would hold it
    assert np.isnan(result.dataset["nevd"]).all()
    with pytest.raises(ParameterError, match="`out` is needed"):
        result.save()


# --- resume ---------------------------------------------------------------------------
def no_cluster(*args, **kwargs):
    raise AssertionError("a cluster was asked for: every task had finished")


def test_rerun_skips_finished_tasks_without_a_cluster(one, tmp_path, monkeypatch):
    out = tmp_path / "out"
    shutil.copytree(one.out, out)
    before = {p.name: p.read_bytes() for p in (out / "tasks").iterdir()}
    monkeypatch.setattr(engine, "_client", no_cluster)
    monkeypatch.setattr(distributed, "LocalCluster", no_cluster)
    again = run_study(TINY, out=out, workers=1, progressbar=False)
    assert json.loads((out / "run.json").read_text())["ran"] == 0
    assert again.records == one.records
    assert {p.name: p.read_bytes() for p in (out / "tasks").iterdir()} == before
    again = run_study(str(out / "study.toml"), out=out, progressbar=False)  # the card itself
    assert again.records == one.records


def test_argument_errors():
    with pytest.raises(ParameterError, match="`workers` = 2 sizes a local cluster"):
        run_study(TINY, object(), workers=2)  # refused before the client is used
    with pytest.raises(ParameterError, match="workers"):
        run_study(TINY, workers=0)
    with pytest.raises(ParameterError, match="`progressbar` must be True, False or None"):
        run_study(TINY, progressbar="yes")
    with pytest.raises(ParameterError, match="`retry_failed` must be True or False"):
        run_study(TINY, retry_failed=1)


# --- SIGKILL --------------------------------------------------------------------------
def test_sigkill_loses_no_finished_task(one, two, cluster, tmp_path):
    """``pm-birl study`` killed (SIGKILL) after its first task file: every task file is a
    complete record; the rerun runs only the missing tasks and ends as an uninterrupted
    run."""
    cl, client = cluster
    # TINY's BIRL and AVRIL tasks (ids are content hashes): the fast BIRL fits finish
    # first, the AVRIL fits (about a second each) are still to run when the kill comes
    sub = Study(**(KW | {"axes": {"coverage": [1.0, 0.5], "method": ["birl", "avril"]}}))
    expected = {r["id"]: outcome(r) for r in one.records}
    n_tasks = sub.n_tasks
    assert n_tasks == 8 and {t.id for t in expand(sub)} <= set(expected)
    card = tmp_path / "tiny.toml"
    card.write_text(sub.to_toml())
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "pm_birl.cli", "study", str(card), "--out", str(out),
            "--scheduler", cl.scheduler_address, "--no-progress"]  # fmt: skip
    log = tmp_path / "stderr.txt"
    with log.open("w") as err:
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=err)
    deadline = time.monotonic() + 300
    try:
        while not list(out.glob("tasks/*.json")):
            assert proc.poll() is None, log.read_text()
            assert time.monotonic() < deadline, "no task finished in 300 s"
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    survivors = records_on_disk(out)  # every file parses
    assert 1 <= len(survivors) < n_tasks
    for r in survivors.values():
        assert set(r) == (OK_FIELDS if r["status"] == "ok" else FAILED_FIELDS)
        assert outcome(r) == expected[r["id"]]
    partial = load_results(out)
    assert partial.n_missing == n_tasks - len(survivors)
    before = {k: (out / "tasks" / f"{k}.json").read_bytes() for k in survivors}
    # the rerun (the same cluster: its workers may still finish the killed run's tasks)
    again = run_study(sub, client, out=out, progressbar=False)
    assert json.loads((out / "run.json").read_text())["ran"] == n_tasks - len(survivors)
    assert {k: (out / "tasks" / f"{k}.json").read_bytes() for k in survivors} == before
    assert not list(out.glob("tasks/.*.tmp"))
    assert [outcome(r) for r in again.records] == [expected[r["id"]] for r in again.records]
    assert again.n_missing == 0


# --- results --------------------------------------------------------------------------
def test_dataset(one):
    ds = one.dataset
    axes = ("coverage", "method", "replicate")
    assert tuple(ds["status"].dims) == axes
    assert tuple(ds["distance"].dims) == (*axes, "iteration")
    assert tuple(ds["w_mean"].dims) == (*axes, "feature")
    assert tuple(ds["reward_mean"].dims) == (*axes, "state")
    assert list(ds["coverage"].values) == [1.0, 0.5]  # card order, not sorted
    assert list(ds["method"].values) == ["birl", "map", "avril", "bad"]
    assert list(ds["replicate"].values) == [0, 1]
    n_iter = max(r.get("n_iterations", 0) for r in one.records)
    assert ds.sizes["iteration"] == n_iter and ds.sizes["feature"] == 2
    for task, record in zip(TASKS, one.records, strict=True):
        at = dict(zip(axes, task.index, strict=True))
        cell = ds.isel(at)
        assert str(cell["status"].values) == record["status"]
        if record["status"] == "ok":
            n = record["n_iterations"]
            assert np.array_equal(cell["distance"].values[:n], record["distance"])
            assert np.isnan(cell["distance"].values[n:]).all()  # NaN-padded
            assert np.array_equal(cell["w_mean"].values, record["w_mean"])
            assert float(cell["nevd"]) == record["nevd"]
        else:
            assert "bogus" in str(cell["error"].values)
            assert np.isnan(cell["distance"].values).all() and np.isnan(float(cell["nevd"]))
    # MCMC diagnostics only for BIRL
    birl = ds.sel({"method": "birl"})
    assert np.isfinite(birl["r_hat_max"]).all() and np.isfinite(birl["ess_bulk_min"]).all()
    assert np.isnan(ds.sel({"method": ["map", "avril"]})["r_hat_max"]).all()
    assert ds.attrs["n_tasks"] == N_TASKS and ds.attrs["name"] == "tiny"


def test_results_nc_and_csv(one):
    path = one.out / "results.nc"
    with xr.open_dataset(path, engine="h5netcdf") as saved:
        saved = saved.load()
    ds = one.dataset
    assert set(saved.data_vars) == set(ds.data_vars)
    for name in ds.data_vars:
        a, b = saved[name], ds[name]
        assert a.dims == b.dims, name
        if a.dtype.kind in "fc":
            np.testing.assert_array_equal(a.values, b.values, err_msg=name)
        else:
            assert (a.values.astype(str) == b.values.astype(str)).all(), name
    for name in ("coverage", "method", "replicate"):
        assert list(saved[name].values) == list(ds[name].values)
    assert saved.attrs["card"] == TINY.to_toml()  # the card travels in the file
    table = pd.read_csv(one.out / "results.csv")
    table["error"] = table["error"].fillna("")
    assert len(table) == N_TASKS
    pd.testing.assert_frame_equal(table, one.table(), check_dtype=False)


def test_table(one):
    table = one.table()
    assert len(table) == N_TASKS
    assert list(table.columns[:3]) == ["coverage", "method", "replicate"]
    assert (table["status"] == "failed").sum() == 4
    for row, record in zip(table.itertuples(), one.records, strict=True):
        assert (row.coverage, row.method, row.replicate) == tuple(record["coords"].values())
        if record["status"] == "ok":
            assert row.final_distance == record["distance"][-1]
            assert row.nevd == record["nevd"]
        else:
            assert np.isnan(row.final_distance) and np.isnan(row.nevd)


def test_partial_directory_reads_as_missing(one, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(one.out, out)
    gone = [TASKS[0].id, TASKS[5].id]
    for task_id in gone:
        (out / "tasks" / f"{task_id}.json").unlink()
    partial = load_results(out)
    assert partial.n_missing == 2 and partial.n_failed == 4
    ds = partial.dataset
    for task in (TASKS[0], TASKS[5]):
        cell = ds.isel(dict(zip(("coverage", "method", "replicate"), task.index, strict=True)))
        assert str(cell["status"].values) == "missing"
        assert np.isnan(cell["w_mean"].values).all() and np.isnan(float(cell["seconds"]))
    table = partial.table()
    assert (table["status"] == "missing").sum() == 2
    # the rest as in the full run
    kept = [i for i, t in enumerate(TASKS) if t.id not in gone]
    assert [partial.records[i] for i in kept] == [one.records[i] for i in kept]
