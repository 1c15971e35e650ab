"""Run a study on dask.distributed: tasks spread over workers, each written as it finishes.

:func:`run_study` expands a study into its tasks, skips those already finished in ``out``
(a rerun resumes), and submits the rest to a dask ``Client``: the caller's (an existing
cluster, e.g. ``Client("tcp://scheduler:8786")``), or a ``LocalCluster`` of ``workers``
single-threaded worker processes that it starts and closes. Each worker runs
:func:`~pm_birl.experiments.study.worker.run_task`, which compiles a model once per shape
and swaps the data of every further task into it. The driver writes each result the moment
it arrives (:class:`~pm_birl.experiments.study.store.StudyStore`), so killing the run
loses only the tasks in flight.

Tasks of one shape go to the same worker where possible (:func:`placement`: dask's
``workers=`` hint, balanced over the workers, with work stealing off on the local cluster
and ``allow_other_workers=True`` so that a lost worker's tasks still run elsewhere): a study
of three shapes on two workers compiles four times rather than six.

A task whose fit raises is recorded by the worker as failed, with its error; a task that
raises where it runs (a worker killed under it: dask's ``KilledWorker``) is recorded so by
the driver; either way the other tasks go on, and a rerun counts it as done unless
``retry_failed``. A run's records are kept as their files hold them (NaN as None), so a
result is the same whether its tasks ran now or were read back.

A task's result depends only on its settings and seeds, never on the worker, the order or
the other tasks (see :mod:`~pm_birl.experiments.study.tasks` and
:mod:`~pm_birl.experiments.study.worker`): the same card gives the same results on 1 or 2
workers.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

from pm_birl._progress import progress_bar, resolve, silenced
from pm_birl._validation import check_int
from pm_birl.errors import ParameterError
from pm_birl.experiments.study.card import Study, load_study
from pm_birl.experiments.study.results import StudyResult, collect
from pm_birl.experiments.study.store import StudyStore, as_stored, write_atomic
from pm_birl.experiments.study.tasks import Task, expand

__all__ = ["default_workers", "run_study"]

logger = logging.getLogger(__name__)


def default_workers() -> int:
    """Workers of a local cluster: one per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


@contextlib.contextmanager
def quiet_fits():
    """PyMC's and PyTensor's loggers at WARNING for the block: their per-fit messages would
    flood a worker's log (the study's and calibration's runners run under it); and no
    pm_birl progress bar (:func:`pm_birl._progress.silenced`): a worker inherits the
    terminal of the process that started it."""
    names = ("pymc", "pymc.sampling", "pymc.stats.convergence", "pytensor")
    levels = {name: logging.getLogger(name).level for name in names}
    for name in names:
        logging.getLogger(name).setLevel(logging.WARNING)
    try:
        with silenced():
            yield
    finally:
        for name, level in levels.items():
            logging.getLogger(name).setLevel(level)


def _task_runner(task: Task) -> dict[str, Any]:
    """What a worker runs."""
    from pm_birl.experiments.study.worker import run_task

    with quiet_fits():
        return run_task(task)


def _shape_group(task: Task) -> tuple:
    """Tasks likely to share one compiled model (the worker's exact key adds the world's
    array sizes, which follow from these)."""
    s = task.settings
    return (task.spec.likelihood, task.spec.method, s.size, s.n_features, s.beta, s.prior,
            s.prior_scale)  # fmt: skip


@contextlib.contextmanager
def _client(client, workers: int):
    if client is not None:
        yield client
        return
    import dask
    from distributed import Client, LocalCluster

    # dashboard_address=":0": the scheduler's HTTP server (always started) takes a free
    # port, rather than warning that 8787 is taken when another cluster runs. No work
    # stealing: a stolen task compiles its shape again on the thief (a compile costs 10 to
    # 40 fits), and the placement of _submit already balances the workers.
    with dask.config.set({"distributed.scheduler.work-stealing": False}):
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            silence_logs=logging.ERROR,
        )
    try:
        with Client(cluster) as own:
            logger.info("local cluster of %d workers, dashboard %s", workers, own.dashboard_link)
            yield own
    finally:
        cluster.close()


def run_study(
    study: Study | str | os.PathLike[str],
    client=None,
    *,
    out: str | os.PathLike[str] | None = None,
    workers: int | None = None,
    progressbar: bool | None = None,
    retry_failed: bool = False,
) -> StudyResult:
    """Run every task of ``study`` not yet finished in ``out``; return all the results.

    Parameters
    ----------
    study : Study or path
        A :class:`~pm_birl.experiments.study.card.Study`, or the path of a study card.
    client : distributed.Client, optional
        Run on this client's cluster; None starts a ``LocalCluster`` of ``workers``
        single-threaded processes for this call.
    out : path, optional
        The study's directory (see :mod:`~pm_birl.experiments.study.store`): finished
        tasks there are skipped, new ones written as they finish, and ``results.nc`` and
        ``results.csv`` written at the end. None keeps the results in memory only.
    workers : int, optional
        Workers of the local cluster (default :func:`default_workers`); not allowed with
        ``client``.
    progressbar : bool or None, default None
        A progress bar over the tasks (:mod:`pm_birl._progress`): None shows it in a
        terminal or a notebook only, True wherever the output goes (text lines where it is
        not a terminal), False never.
    retry_failed : bool, default False
        Run again the tasks recorded as failed in ``out`` (by default they count as done).

    Returns
    -------
    StudyResult
        Every task's record, in task order; ``.dataset``, ``.table()``,
        ``.compilations``.

    Raises
    ------
    ParameterError
        For a bad ``workers`` (or one given with ``client``), ``out`` holding another
        study, or a bad ``progressbar`` / ``retry_failed``.
    CardError
        For a bad study card.
    """
    if not isinstance(study, Study):
        study = load_study(study)
    progressbar = resolve(progressbar)
    if not isinstance(retry_failed, bool):
        raise ParameterError(f"`retry_failed` must be True or False, got {retry_failed!r}")
    if workers is not None:
        if client is not None:
            raise ParameterError(
                f"`workers` = {workers!r} sizes a local cluster: leave it None with `client`"
            )
        workers = check_int("workers", workers, lower=1)
    tasks = expand(study)
    store = StudyStore(out, study, tasks) if out is not None else None
    done, seconds, n_workers = run_tasks(
        tasks,
        _task_runner,
        client=client,
        workers=workers,
        store=store,
        progressbar=progressbar,
        retry_failed=retry_failed,
        group=_shape_group,
        name=study.name,
    )
    result = StudyResult(
        study, collect(study, tasks, done), seconds, n_workers, store and store.out
    )
    if store is not None:
        result.save()
    logger.info("%r", result)
    return result


def run_tasks(
    tasks: list,
    runner,
    *,
    client=None,
    workers: int | None = None,
    store: StudyStore | None = None,
    progressbar: bool | None = None,
    retry_failed: bool = False,
    group=None,
    name: str = "study",
) -> tuple[dict[str, dict[str, Any]], float, int]:
    """Run ``runner(task)`` on dask for every task not finished in ``store``.

    The engine under :func:`run_study` (and calibration): any task with a content-hash
    ``id`` and its ``coords``, and a module-level ``runner`` that returns the task's
    JSON-ready record (with ``id``, ``coords`` and ``status``) and records its own
    failures. Each record is written to ``store`` the moment it arrives; a task that
    raised on its worker (e.g. dask's ``KilledWorker``) is recorded as failed.

    Parameters
    ----------
    tasks : list
        The tasks, in order.
    runner : callable
        ``runner(task) -> dict``, importable by the workers.
    client, workers, progressbar, retry_failed
        As in :func:`run_study` (arguments already checked).
    store : StudyStore, optional
        Where finished tasks are read from and written to; None keeps them in memory.
    group : callable, optional
        ``group(task) -> hashable``: tasks of one group go to one worker where possible
        (the tasks that can share a compiled model).
    name : str
        For the log.

    Returns
    -------
    done : dict
        Every finished task's record by id (those found in ``store`` included).
    seconds : float
        Wall seconds of this call.
    workers : int
        Workers that ran tasks (0 when nothing was left to run).
    """
    done = store.records() if store is not None else {}
    if retry_failed:
        done = {k: r for k, r in done.items() if r.get("status") == "ok"}
    todo = [t for t in tasks if t.id not in done]
    logger.info("%r: %d tasks, %d finished, %d to run", name, len(tasks),
                len(tasks) - len(todo), len(todo))  # fmt: skip
    start = time.perf_counter()
    n_workers = 0
    if todo:
        with _client(client, workers or default_workers()) as cl:
            addresses = sorted(cl.scheduler_info()["workers"])
            n_workers = len(addresses)
            futures = _submit(cl, runner, todo, addresses, group or (lambda t: None))
            keys = {_key(t): t for t in todo}
            _gather(futures, keys, done, store, len(tasks), progressbar, name)
            del futures
    seconds = time.perf_counter() - start
    if store is not None:
        run = {"seconds": seconds, "workers": n_workers, "ran": len(todo)}
        write_atomic(Path(store.out) / "run.json", json.dumps(run))
    return done, seconds, n_workers


def _key(task: Task) -> str:
    """The dask key of a task (its content hash: the same task is the same key)."""
    return f"pm-birl-task-{task.id}"


def placement(sizes: list[int], n_workers: int) -> list[list[tuple[int, int]]]:
    """Which worker runs how many tasks of each group: balanced, splitting few groups.

    ``sizes[g]`` tasks of group ``g``; returns for each group a list of ``(worker, count)``.
    Groups go largest first to the least loaded worker, each taking at most what brings
    that worker to the even share ``ceil(total / n_workers)``, so a group is split only
    where the share demands it (each split costs one more compilation of its shape).
    """
    share = -(-sum(sizes) // max(1, n_workers))
    load = [0] * max(1, n_workers)
    out: list[list[tuple[int, int]]] = [[] for _ in sizes]
    for g in sorted(range(len(sizes)), key=lambda i: -sizes[i]):
        left = sizes[g]
        while left:
            w = min(range(len(load)), key=lambda i: (load[i], i))
            take = left if load[w] + left <= share else max(1, share - load[w])
            out[g].append((w, take))
            load[w] += take
            left -= take
    return out


def _submit(client, runner, todo: list, addresses: list[str], group) -> list:
    groups: dict[Any, list] = defaultdict(list)
    for task in todo:
        groups[group(task)].append(task)
    members = list(groups.values())
    futures = []
    for tasks, plan in zip(members, placement([len(m) for m in members], len(addresses)),
                           strict=True):  # fmt: skip
        i = 0
        for w, count in plan:
            for task in tasks[i : i + count]:
                futures.append(
                    client.submit(
                        runner,
                        task,
                        key=_key(task),
                        pure=False,
                        workers=[addresses[w]] if addresses else None,
                        allow_other_workers=True,
                    )
                )
            i += count
    return futures


def _gather(
    futures: list,
    tasks: dict,
    done: dict,
    store: StudyStore | None,
    total: int,
    progressbar: bool | None,
    name: str,
) -> None:
    """Write each result as it arrives; ``tasks`` maps each future's key to its task.

    A task that raised where it ran (outside :func:`run_task`'s own recording, e.g. a
    worker killed while running it: dask's ``KilledWorker``) is recorded as failed with
    the error; a cancelled future or a lost connection to the cluster stops the run
    (the finished tasks are written, the rest run on the next call).
    """
    from concurrent.futures import CancelledError

    from distributed import as_completed

    failed = 0
    with progress_bar(
        f"{name}: tasks", total=total, completed=len(done), progressbar=progressbar
    ) as bar:
        for future in as_completed(futures):
            try:
                record = future.result()
            except (CancelledError, OSError):
                raise
            except Exception as exc:  # recorded: the other tasks go on
                task = tasks[future.key]
                logger.warning("task %s %s failed on its worker: %s: %s", task.id,
                               task.coords, type(exc).__name__, exc)  # fmt: skip
                record = {
                    "id": task.id,
                    "coords": task.coords,
                    "worker": "",
                    "status": "failed",
                    "error": f"{type(exc).__name__}: {exc}",
                    "compiled": False,  # unknown: the worker is gone
                }
            record = as_stored(record)  # as a rerun reads it back from the file
            done[record["id"]] = record
            if store is not None:
                store.write(record)
            failed += record.get("status") != "ok"
            bar.advance(info=f"{failed} failed" if failed else "")
            future.release()
