"""A study's directory: one file per finished task plus a manifest, so nothing is lost.

Layout of ``OUT``::

    OUT/study.toml        the study card (what the tasks are)
    OUT/manifest.json     the study's name, seed and its tasks (id and axis values)
    OUT/tasks/ID.json     one finished task each (status "ok" or "failed")
    OUT/results.nc        the results Dataset (written at the end; netCDF via h5netcdf)
    OUT/results.csv       the tidy table, one row per task

Why one file per task rather than one zarr store: a task's result is written by one
atomic rename (write ``tasks/.ID.PID.tmp``, flush, fsync, ``os.replace``), so a run killed
at any moment -- SIGKILL included -- leaves each task either finished and complete or
absent, never a partial file that reads as finished; no two writers ever touch one file,
so the driver needs no lock and no pre-allocated arrays, and a rerun resumes by listing
``tasks/`` (and removes the temporary files of writers that are no longer alive). A task
file is named by the task's content hash (:attr:`~pm_birl.experiments.study.tasks.Task.id`):
a rerun of a changed study reuses the results of exactly the tasks that did not change.
"""

from __future__ import annotations

import json
import logging
import math
import os
from pathlib import Path
from typing import Any

from pm_birl.errors import ParameterError
from pm_birl.experiments.study.card import Study
from pm_birl.experiments.study.tasks import Task

__all__ = ["StudyStore", "as_stored", "write_atomic"]

logger = logging.getLogger(__name__)


def _jsonable(value):
    """NaN and infinities as None (JSON has none), tuples as lists."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


class StudyStore:
    """The directory ``out`` of ``study`` (see the module notes).

    Parameters
    ----------
    out : path
        Created if missing. A directory that holds a manifest of another study (another
        name) is refused.
    study : Study
    tasks : list of Task
        The study's tasks (:func:`~pm_birl.experiments.study.tasks.expand`).
    writable : bool, default True
        Open the directory to run the study: create it, write the card and the manifest,
        and remove the temporary files that a killed run left (those of processes that
        are no longer alive). False only reads (:func:`~pm_birl.experiments.study.
        load_results`, which may look at a directory while a run is writing to it).

    Raises
    ------
    ParameterError
        If ``out`` is a file, holds another study or an unreadable manifest, or (with
        ``writable=False``) does not exist.
    """

    def __init__(
        self,
        out: str | os.PathLike[str],
        study: Study,
        tasks: list[Task],
        *,
        writable: bool = True,
    ) -> None:
        self.out = Path(os.fspath(out))
        if self.out.exists() and not self.out.is_dir():
            raise ParameterError(f"`out` = {str(self.out)!r} is a file: expected a directory")
        if not writable and not self.out.is_dir():
            raise ParameterError(f"`out` = {str(self.out)!r} does not exist")
        manifest = self.out / "manifest.json"
        if manifest.exists():
            try:
                name = json.loads(manifest.read_text())["name"]
            except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError) as exc:
                raise ParameterError(
                    f"`out` = {str(self.out)!r} holds a manifest.json that cannot be read "
                    f"({type(exc).__name__}: {exc}): give another directory (or remove it)"
                ) from None
            if name != study.name:
                raise ParameterError(
                    f"`out` = {str(self.out)!r} holds the study {name!r}, not {study.name!r}: "
                    "give another directory (or remove it)"
                )
        if not writable:
            return
        self.tasks_dir.mkdir(parents=True, exist_ok=True)
        for folder in (self.out, self.tasks_dir):  # left by a run that was killed
            for stale in folder.glob(".*.tmp"):
                if not _writer_alive(stale):
                    stale.unlink(missing_ok=True)
        self._write(self.out / "study.toml", study.to_toml())
        body = {
            "name": study.name,
            "seed": study.seed,
            "n_tasks": len(tasks),
            "axes": study.axis_names,
            "tasks": [{"id": t.id, "coords": t.coords} for t in tasks],
        }
        self._write(manifest, json.dumps(_jsonable(body), indent=1))

    @property
    def tasks_dir(self) -> Path:
        return self.out / "tasks"

    def _write(self, path: Path, text: str) -> None:
        write_atomic(path, text)

    def write(self, record: dict[str, Any]) -> None:
        """Write one finished task's record, atomically (as :func:`as_stored` gives it)."""
        self._write(self.tasks_dir / f"{record['id']}.json", json.dumps(_jsonable(record)))

    def records(self) -> dict[str, dict[str, Any]]:
        """The finished tasks' records by id.

        A file that does not parse, or that is not a task record (a JSON object with the
        file's ``id`` and a ``status`` of ``"ok"`` or ``"failed"``), is ignored with a
        warning: its task counts as not run.
        """
        out = {}
        for path in sorted(self.tasks_dir.glob("*.json")):
            try:
                record = json.loads(path.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError, OSError) as exc:
                logger.warning("ignoring unreadable task file %s (%s)", path, exc)
                continue
            if not (
                isinstance(record, dict)
                and record.get("id") == path.stem
                and record.get("status") in ("ok", "failed")
            ):
                logger.warning(
                    "ignoring %s: not a task record (a JSON object with id %r and a status "
                    "'ok' or 'failed')",
                    path,
                    path.stem,
                )
                continue
            out[path.stem] = record
        return out


def as_stored(record: dict[str, Any]) -> dict[str, Any]:
    """A task record as its file holds it and :meth:`StudyStore.records` reads it back.

    A run keeps its new records so, so that its results are the same whether the tasks
    ran now or were read from ``tasks/``.

    Parameters
    ----------
    record : dict
        A JSON-ready record (:func:`~pm_birl.experiments.study.worker.run_task`).

    Returns
    -------
    dict
        A copy with NaN and infinities as None and tuples as lists.
    """
    return json.loads(json.dumps(_jsonable(record)))


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` so that ``path`` is only ever its old self or complete.

    The text goes to a temporary file ``.NAME.PID.tmp`` beside ``path``, is flushed and
    fsynced, and the file is renamed over ``path`` (:func:`os.replace`, atomic on POSIX).

    Parameters
    ----------
    path : Path
        The file to write; its directory must exist.
    text : str
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with tmp.open("w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _writer_alive(tmp: Path) -> bool:
    """Whether the process that named the temporary file ``tmp`` (``.NAME.PID.tmp``) is
    alive and not this one (a file of this process's id is a leftover: no write of this
    process is in flight while a store is opened)."""
    try:
        pid = int(tmp.name.rsplit(".", 2)[1])
    except (IndexError, ValueError):
        return False
    if pid == os.getpid() or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True
