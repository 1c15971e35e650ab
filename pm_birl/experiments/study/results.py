"""A study's results: one xarray Dataset over the axes, a tidy table, and their files.

:class:`StudyResult` holds the records of the tasks (see
:func:`~pm_birl.experiments.study.worker.run_task`) in task order; :attr:`StudyResult.dataset`
stacks them along the study's axes (``replicate`` last) with the extra dims ``feature``
(``w_true``, ``w_mean``), ``state`` (``reward_true``, ``reward_mean``) and ``iteration``
(``distance``), NaN-padded where a task has fewer; a task that did not run holds
``status = "missing"``, a failed one ``"failed"`` and its ``error``, both with NaN values.
:meth:`StudyResult.table` is the tidy pandas table, one row per task.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import xarray as xr

from pm_birl.errors import ParameterError
from pm_birl.experiments.study.card import Study, load_study
from pm_birl.experiments.study.store import StudyStore, write_atomic
from pm_birl.experiments.study.tasks import Task, expand

__all__ = ["SCALARS", "StudyResult", "load_results"]

#: The per-task numbers of the results (dims: the study's axes).
SCALARS = (
    "centred_cosine", "nevd", "policy_accuracy", "r_hat_max", "ess_bulk_min", "ess_tail_min",
    "divergences", "compile_seconds", "fit_seconds", "seconds", "n_iterations",
    "n_demonstrations", "coverage_achieved",
)  # fmt: skip
#: Per-task vectors and their extra dim.
VECTORS = {
    "w_true": "feature",
    "w_mean": "feature",
    "reward_true": "state",
    "reward_mean": "state",
    "distance": "iteration",
}


def _coord(values: tuple) -> np.ndarray:
    if all(isinstance(v, tuple) for v in values):  # e.g. rollout_betas: labels
        return np.array([", ".join(map(str, v)) for v in values])
    return np.array(values)


@dataclasses.dataclass
class StudyResult:
    """The results of :func:`~pm_birl.experiments.study.run_study`.

    Attributes
    ----------
    study : Study
    records : list of dict
        One per task, in task order (``status`` ``"ok"``, ``"failed"`` or ``"missing"``).
    seconds : float
        Wall seconds of the run (NaN when loaded from files).
    workers : int
        Workers of the run (0 when loaded from files).
    out : Path or None
        The study's directory.
    """

    study: Study
    records: list[dict[str, Any]]
    seconds: float = float("nan")
    workers: int = 0
    out: Path | None = None

    @property
    def tasks(self) -> list[Task]:
        return expand(self.study)

    @property
    def compilations(self) -> int:
        """Models compiled (or built) by the tasks of these records (those of earlier runs
        of a resumed study included)."""
        return int(sum(bool(r.get("compiled")) for r in self.records))

    @property
    def n_failed(self) -> int:
        return sum(r["status"] == "failed" for r in self.records)

    @property
    def n_missing(self) -> int:
        return sum(r["status"] == "missing" for r in self.records)

    @property
    def dataset(self) -> xr.Dataset:
        """The results as one Dataset (see the module notes)."""
        study = self.study
        dims = study.axis_names
        coords = {n: _coord(v) for n, v in study.coords.items()}
        shape = tuple(len(v) for v in coords.values())
        tasks = self.tasks
        lengths = {
            extra: max(
                [
                    len(r.get(var) or ())
                    for r in self.records
                    for var in VECTORS
                    if VECTORS[var] == extra
                ]
                + [1]
            )
            for extra in set(VECTORS.values())
        }
        data: dict[str, np.ndarray] = {
            "status": np.full(shape, "missing", dtype=object),
            "error": np.full(shape, "", dtype=object),
            "compiled": np.zeros(shape, dtype=bool),
        }
        for name in SCALARS:
            data[name] = np.full(shape, np.nan)
        for name, extra in VECTORS.items():
            data[name] = np.full(shape + (lengths[extra],), np.nan)
        for task, record in zip(tasks, self.records, strict=True):
            i = task.index
            data["status"][i] = record["status"]
            data["error"][i] = record.get("error", "")
            data["compiled"][i] = bool(record.get("compiled", False))
            if record["status"] != "ok":
                continue
            for name in SCALARS:
                value = record.get(name)
                data[name][i] = np.nan if value is None else float(value)
            for name in VECTORS:
                values = np.array(
                    [np.nan if v is None else v for v in record.get(name) or ()], dtype=float
                )
                data[name][i][: values.shape[0]] = values
        variables = {
            name: (dims + ((VECTORS[name],) if name in VECTORS else ()), arr.astype(str)
                   if arr.dtype == object else arr)
            for name, arr in data.items()
        }  # fmt: skip
        extra_coords = {extra: np.arange(n) for extra, n in lengths.items()}
        ds = xr.Dataset(variables, coords=coords | extra_coords)
        fixed = dict(study.fixed)
        ds.attrs.update(
            name=study.name,
            seed=study.seed,
            compilations=self.compilations,
            seconds=float(self.seconds),
            workers=int(self.workers),
            n_tasks=len(tasks),
            card=study.to_toml(),
        )
        if "size" not in dims:
            ds.attrs["size"] = int(fixed.get("size", 8))
        return ds

    def table(self) -> pd.DataFrame:
        """One row per task: the axis values, ``status``, ``error``, ``compiled`` and the
        numbers of :data:`SCALARS`, plus ``final_distance``."""
        rows = []
        for task, record in zip(self.tasks, self.records, strict=True):
            row = dict(task.coords)
            row.update(status=record["status"], error=record.get("error", ""))
            row["compiled"] = bool(record.get("compiled", False))
            for name in SCALARS:
                value = record.get(name) if record["status"] == "ok" else None
                row[name] = np.nan if value is None else float(value)
            trace = record.get("distance") or []
            row["final_distance"] = float(trace[-1]) if trace and trace[-1] is not None else np.nan
            rows.append(row)
        return pd.DataFrame(rows)

    def save(self, out: str | os.PathLike[str] | None = None) -> Path:
        """Write ``results.nc`` (the Dataset, netCDF by h5netcdf) and ``results.csv`` (the
        table) into ``out`` (default: the study's directory); returns the directory."""
        target = Path(os.fspath(out)) if out is not None else self.out
        if target is None:
            raise ParameterError("`out` is needed: this result has no study directory")
        target.mkdir(parents=True, exist_ok=True)
        tmp = target / f".results.nc.{os.getpid()}.tmp"
        self.dataset.to_netcdf(tmp, engine="h5netcdf")
        os.replace(tmp, target / "results.nc")
        write_atomic(target / "results.csv", self.table().to_csv(index=False))
        return target

    def __repr__(self) -> str:
        ok = len(self.records) - self.n_failed - self.n_missing
        return (
            f"StudyResult({self.study.name!r}: {ok} ok, {self.n_failed} failed, "
            f"{self.n_missing} missing of {len(self.records)} tasks; "
            f"{self.compilations} compilations, {self.seconds:.1f} s on {self.workers} workers)"
        )


def collect(study: Study, tasks: list[Task], done: dict[str, dict]) -> list[dict[str, Any]]:
    """The records of ``tasks`` in order: a finished one's, or a ``"missing"`` placeholder."""
    return [done.get(t.id, {"id": t.id, "coords": t.coords, "status": "missing"}) for t in tasks]


def load_results(out: str | os.PathLike[str]) -> StudyResult:
    """The results of the study in directory ``out`` (its card and its finished tasks),
    whether or not the run finished; it only reads ``out``, so it may look at a run in
    progress.

    Raises
    ------
    ParameterError
        If ``out`` holds no study (no ``study.toml``).
    """
    out = Path(os.fspath(out))
    card = out / "study.toml"
    if not card.exists():
        raise ParameterError(f"`out` = {str(out)!r} holds no study (no study.toml)")
    study = load_study(card)
    tasks = expand(study)
    store = StudyStore(out, study, tasks, writable=False)  # a run may be writing there
    meta = {}
    if (out / "run.json").exists():
        meta = json.loads((out / "run.json").read_text())
    return StudyResult(
        study,
        collect(study, tasks, store.records()),
        seconds=float(meta.get("seconds", np.nan)),
        workers=int(meta.get("workers", 0)),
        out=out,
    )
