"""Wall time of the survey study on dask.distributed: the BIRL part and the whole grid.

Run from the repository root::

    python benchmarks/bench_study.py                    # BIRL part on 1 and 2 workers
    python benchmarks/bench_study.py --part all         # the whole survey grid, 2 workers
    python benchmarks/bench_study.py --workers 2 --replicates 3 --json out.json

Parts (``models/survey.toml``: an 8x8 grid, 2/4/8 features, 25/50/75/100% coverage by
expert trajectories of 20 steps, beta 5, NUTS with 4 chains x (1000 + 1000)):

* ``birl``: the BIRL (Boltzmann likelihood, NUTS) part, 12 configurations x 10 replicates
  = 120 fits; target <= 120 s wall including every compilation (the survey: 5.5 min per
  configuration, 66 min);
* ``all``: the whole grid with BIRL, PolicyWalk, B-REX, AVRIL and the trajectory-sample fit
  (600 fits); target <= 10 minutes wall.

Each run starts from an empty study directory, on a fresh ``LocalCluster`` (its start-up,
the workers' imports and every compilation are inside the wall time), and prints the wall
time, the compilations, the sum of the tasks' compile and fit seconds, each method's task
seconds (sum, median, slowest configuration), the speed-up of 2 workers over 1, and the
load: the load average before and after, and the cores that other processes kept busy
during the run (from ``/proc/stat``). Nothing is asserted: targets are reported as met or
not.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from pm_birl.experiments.study import load_study, run_study

ROOT = Path(__file__).resolve().parent.parent
TARGETS = {"birl": 120.0, "all": 600.0}


def _cpu_ticks() -> tuple[int, int]:
    """(busy, total) jiffies of all cores, from /proc/stat."""
    with open("/proc/stat") as fh:
        parts = [int(x) for x in fh.readline().split()[1:]]
    idle = parts[3] + parts[4]
    return sum(parts) - idle, sum(parts)


def _own_ticks() -> int:
    """CPU jiffies of this process and its waited-for children (the dask workers are
    children of the nanny processes, which report theirs at exit)."""
    t = os.times()
    return int(
        (t.user + t.system + t.children_user + t.children_system) * os.sysconf("SC_CLK_TCK")
    )


def run(study, workers: int) -> dict:
    load_before = os.getloadavg()[0]
    busy0, total0 = _cpu_ticks()
    own0 = _own_ticks()
    with tempfile.TemporaryDirectory(prefix="bench-study-") as out:
        start = time.perf_counter()
        result = run_study(study, out=out, workers=workers, progressbar=False)
        wall = time.perf_counter() - start
    busy1, total1 = _cpu_ticks()
    own1 = _own_ticks()
    ncpu = os.cpu_count() or 1
    others = max(0.0, (busy1 - busy0) - (own1 - own0)) / max(1, total1 - total0) * ncpu
    table = result.table()
    ok = table[table["status"] == "ok"]
    mcmc = ok[ok["r_hat_max"].notna()]
    return {
        "workers": workers,
        "tasks": len(table),
        "failed": int((table["status"] == "failed").sum()),
        "wall_s": wall,
        "compilations": result.compilations,
        "compile_s": float(ok["compile_seconds"].sum()),
        "fit_s": float(ok["fit_seconds"].sum()),
        "task_s": float(ok["seconds"].sum()),
        "rhat_ge_1.01": float((mcmc["r_hat_max"] >= 1.01).mean()) if len(mcmc) else float("nan"),
        "median_nevd": {m: float(np.median(g["nevd"])) for m, g in ok.groupby("method")},
        "seconds_by_method": {
            m: {
                "sum": float(g["seconds"].sum()),
                "median": float(g["seconds"].median()),
                "max": float(g["seconds"].max()),
                "slowest": {
                    str(k): float(v)
                    for k, v in g.loc[g["seconds"].idxmax(), ["n_features", "coverage"]].items()
                },
            }
            for m, g in ok.groupby("method")
        },
        "load_before": load_before,
        "load_after": os.getloadavg()[0],
        "other_cores_busy": others,
        "errors": sorted(set(table.loc[table["status"] == "failed", "error"]))[:5],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", choices=("birl", "all"), default="birl")
    parser.add_argument("--workers", type=int, nargs="+", default=None)
    parser.add_argument("--replicates", type=int, default=None, help="fewer replicates")
    parser.add_argument("--json", type=Path, help="write the figures as JSON")
    args = parser.parse_args()
    study = load_study(ROOT / "models" / "survey.toml")
    axes = dict(study.axes)
    if args.part == "birl":
        axes["method"] = ("birl",)
    changes = {"axes": {k: list(v) for k, v in axes.items()}}
    if args.replicates:
        changes["replicates"] = args.replicates
    study = type(study)(**(study.settings() | changes | {"name": f"bench-{args.part}"}))
    workers = args.workers or ([1, 2] if args.part == "birl" else [2])
    print(f"{study.name}: {study.n_tasks} tasks on {os.cpu_count()} cores, workers {workers}")
    rows = [run(study, n) for n in workers]
    target = TARGETS[args.part] * study.n_tasks / (120 if args.part == "birl" else 600)
    for r in rows:
        verdict = "met" if r["wall_s"] <= target else "NOT met"
        print(
            f"  workers={r['workers']}: {r['wall_s']:.1f} s wall for {r['tasks']} tasks "
            f"({r['failed']} failed), target <= {target:.0f} s: {verdict}; "
            f"{r['compilations']} compilations ({r['compile_s']:.1f} s), fits {r['fit_s']:.1f} s, "
            f"tasks {r['task_s']:.1f} s; R-hat >= 1.01 in {r['rhat_ge_1.01']:.1%} of MCMC runs"
        )
        print(f"    median nEVD by method: {r['median_nevd']}")
        for m, t in r["seconds_by_method"].items():
            slow = ", ".join(f"{k} {v}" for k, v in t["slowest"].items())
            print(
                f"    {m}: tasks {t['sum']:.1f} s in all, median {t['median']:.2f} s, "
                f"slowest {t['max']:.1f} s ({slow})"
            )
        print(
            f"    load average {r['load_before']:.2f} -> {r['load_after']:.2f}; other "
            f"processes kept {r['other_cores_busy']:.2f} cores busy"
        )
        for e in r["errors"]:
            print(f"    failed: {e[:200]}")
    if len(rows) == 2:
        print(f"  speed-up of {rows[1]['workers']} workers over {rows[0]['workers']}: "
              f"{rows[0]['wall_s'] / rows[1]['wall_s']:.2f}x")  # fmt: skip
    if args.json is not None:
        args.json.write_text(json.dumps({"study": study.name, "target_s": target, "runs": rows},
                                        indent=1))  # fmt: skip


if __name__ == "__main__":
    main()
