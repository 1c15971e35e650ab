"""The study's directory: atomic task files, stale temporary files, other studies refused.

No fit runs here: the records are written by hand.
"""

import json
import logging
import os
import subprocess
import sys

import pytest

from pm_birl.errors import ParameterError
from pm_birl.experiments.study import Study, load_results
from pm_birl.experiments.study.store import StudyStore
from pm_birl.experiments.study.tasks import expand

STUDY = Study(
    name="store",
    axes={"method": ["map", "avril"]},
    replicates=2,
    fixed={"size": 3, "n_features": 2},
)
TASKS = expand(STUDY)


def record(task, **extra):
    return {"id": task.id, "coords": task.coords, "status": "ok", "error": ""} | extra


def dead_pid() -> int:
    """The id of a process that has exited (and been reaped)."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


@pytest.fixture
def store(tmp_path):
    return StudyStore(tmp_path / "out", STUDY, TASKS)


def test_layout(store):
    out = store.out
    assert (out / "tasks").is_dir()
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["name"] == "store" and manifest["n_tasks"] == 4
    assert manifest["axes"] == ["method", "replicate"]
    assert [t["id"] for t in manifest["tasks"]] == [t.id for t in TASKS]
    assert (out / "study.toml").read_text() == STUDY.to_toml()
    assert store.records() == {}


def test_write_and_read_back(store):
    rec = record(TASKS[0], nevd=float("nan"), w_mean=[0.5, float("inf")])
    store.write(rec)
    (path,) = store.tasks_dir.iterdir()
    assert path.name == f"{TASKS[0].id}.json"
    back = store.records()
    assert back == {TASKS[0].id: rec | {"nevd": None, "w_mean": [0.5, None]}}  # JSON: no NaN


def test_write_is_atomic(store, monkeypatch):
    """The file is written whole under a temporary name, fsynced, then renamed: a crash
    before the rename leaves no task file, only a temporary one that reads as nothing."""
    calls = []
    real_fsync = os.fsync

    def fsync(fd):
        calls.append("fsync")
        real_fsync(fd)

    def crash(src, dst):
        calls.append("replace")
        raise KeyboardInterrupt("killed before the rename")

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(KeyboardInterrupt):
        store.write(record(TASKS[0]))
    assert calls == ["fsync", "replace"]
    (tmp,) = store.tasks_dir.iterdir()
    assert tmp.name == f".{TASKS[0].id}.json.{os.getpid()}.tmp"
    assert json.loads(tmp.read_text())["id"] == TASKS[0].id  # complete, but not a task file
    assert store.records() == {}
    monkeypatch.undo()
    # the next run removes it (no write of this process is in flight) and finishes the task
    again = StudyStore(store.out, STUDY, TASKS)
    assert list(again.tasks_dir.iterdir()) == []
    again.write(record(TASKS[0]))
    assert set(again.records()) == {TASKS[0].id}


def test_partial_tmp_file_is_never_read_and_is_cleaned(store):
    """A run killed while writing leaves ``.ID.json.PID.tmp`` with part of a record."""
    pid = dead_pid()
    full = json.dumps(record(TASKS[1]))
    partial = store.tasks_dir / f".{TASKS[1].id}.json.{pid}.tmp"
    partial.write_text(full[: len(full) // 2])
    top = store.out / f".results.nc.{pid}.tmp"
    top.write_bytes(b"\x89HDF")
    store.write(record(TASKS[0]))
    assert set(store.records()) == {TASKS[0].id}
    assert load_results(store.out).records[1]["status"] == "missing"
    assert partial.exists() and top.exists()  # reading never removes anything
    StudyStore(store.out, STUDY, TASKS)
    assert not partial.exists() and not top.exists()
    assert set(store.records()) == {TASKS[0].id}


def test_tmp_file_of_a_live_writer_is_kept(store):
    """Another process (alive) writing into the directory keeps its temporary file."""
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        tmp = store.tasks_dir / f".{TASKS[0].id}.json.{proc.pid}.tmp"
        tmp.write_text("{")
        StudyStore(store.out, STUDY, TASKS)
        assert tmp.exists()
    finally:
        proc.kill()
        proc.wait()
    StudyStore(store.out, STUDY, TASKS)
    assert not tmp.exists()


def test_another_study_is_refused(store):
    other = Study(name="other", axes={"method": ["map"]})
    with pytest.raises(ParameterError, match="holds the study 'store', not 'other'"):
        StudyStore(store.out, other, expand(other))
    # the same study (or a changed one of the same name) is taken: its tasks have new ids
    changed = STUDY.replace(seed=1)
    StudyStore(store.out, changed, expand(changed))


def test_bad_directories(tmp_path):
    path = tmp_path / "file"
    path.write_text("x")
    with pytest.raises(ParameterError, match="is a file: expected a directory"):
        StudyStore(path, STUDY, TASKS)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "manifest.json").write_text("{not json")
    with pytest.raises(ParameterError, match="holds a manifest.json that cannot be read"):
        StudyStore(broken, STUDY, TASKS)
    with pytest.raises(ParameterError, match="does not exist"):
        StudyStore(tmp_path / "absent", STUDY, TASKS, writable=False)
    with pytest.raises(ParameterError, match="holds no study"):
        load_results(tmp_path)


@pytest.mark.parametrize(
    "content",
    [
        b'{"id": "x", "status": "o',  # cut short
        b"\xff\xfe\x00garbage",  # not UTF-8
        b"[1, 2, 3]",  # not an object
        b'{"id": "ANOTHER", "status": "ok"}',  # another task's id
        b'{"id": "SELF"}',  # no status
        b'{"id": "SELF", "status": "missing"}',  # not a finished status
    ],
    ids=["partial", "binary", "list", "other-id", "no-status", "bad-status"],
)
def test_unreadable_task_file_is_ignored(store, content, caplog):
    store.write(record(TASKS[0]))
    bad = store.tasks_dir / f"{TASKS[1].id}.json"
    bad.write_bytes(content.replace(b"SELF", TASKS[1].id.encode()))
    with caplog.at_level(logging.WARNING, logger="pm_birl"):
        records = store.records()
    assert set(records) == {TASKS[0].id}
    assert str(bad) in caplog.text
    result = load_results(store.out)
    assert [r["status"] for r in result.records] == ["ok", "missing", "missing", "missing"]


def test_load_results_only_reads(store):
    """load_results may look at a running study: it writes and removes nothing."""
    store.write(record(TASKS[0]))
    tmp = store.tasks_dir / f".{TASKS[1].id}.json.{dead_pid()}.tmp"
    tmp.write_text("{")
    before = {p: p.stat().st_mtime_ns for p in store.out.rglob("*")}
    result = load_results(store.out)
    assert {p: p.stat().st_mtime_ns for p in store.out.rglob("*")} == before
    assert result.study == STUDY and result.n_missing == 3
