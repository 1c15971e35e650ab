"""A fit in a fresh process: compile included, what a user's first cell or a study worker pays.

Run from the repository root::

    python benchmarks/bench_fresh.py              # 3 repeats of each case
    python benchmarks/bench_fresh.py --repeats 5 --json out.json
    python benchmarks/bench_fresh.py --cases demo --tree /tmp/clone   # a clone's pm_birl

``--tree PATH`` runs every case with ``PYTHONPATH=PATH`` (e.g. ``git clone -q . /tmp/clone``
of the commit to measure): in a working tree that others edit, an edit to any numba module
moves pm_birl's kernels to a new cache folder, and the next run is a cold one.

Each case runs in its own fresh interpreter (numba's and PyTensor's disk caches warm, as on
any second run: one untimed warm-up run of each case fills them) and times, inside it, the
call a user makes after building the model, ``4 chains x (1000 + 1000)`` draws:

* ``normal``: ``pm.sample`` of a 4-parameter normal model (the baseline: nutpie's own
  compile of a trivial graph);
* ``pm.sample``: ``pm.sample(..., nuts={"adaptation": "low_rank"})`` of the standard task
  (an 8x8 grid, 4 features, 50% coverage, beta 5), nutpie's own compile;
* ``compile_nutpie``: ``nutpie.sample(pm_birl.compile_nutpie(model), ...)``, the same model
  with the C wrappers loaded from the disk cache;
* ``pm_birl.fit``: ``pm_birl.fit(model)`` with its defaults (the same sampler settings, plus
  the log-likelihood group and the diagnosis);
* ``demo``: ``pm-birl demo`` end to end (interpreter start and imports included), with
  its CPU seconds (user + system, the figure less disturbed by a busy machine).

It prints, per case, the median and the range of the wall seconds, the bulk ESS of ``w``
per wall second (compile included), and the load: the load average and the cores that other
processes kept busy (``/proc/stat``). Targets (issue 12): the standard fit <= 4 s and no
slower than ``normal`` in the same run, ``pm-birl demo`` <= 8 s, ESS per second >= 250.
Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

_PRELUDE = """
import json, time, warnings
import numpy as np, pymc as pm, arviz as az, nutpie, pm_birl
warnings.simplefilter("ignore")
def standard():
    world = pm_birl.GridWorld(size=8, n_features=4, slip=0.1, discount=0.95, seed=0)
    w = np.random.default_rng(0).normal(size=4)
    demos = pm_birl.demonstrate(world, w, coverage=0.5, rng=1)
    return pm_birl.boltzmann_model(world, demos, beta=5.0)
KW = dict(draws=1000, tune=1000, chains=4)
"""

CASES = {
    "normal": """
with pm.Model() as model:
    pm.Normal("w", shape=4)
start = time.perf_counter()
idata = pm.sample(**KW, model=model, random_seed=1, progressbar=False,
                  compute_convergence_checks=False)
""",
    "pm.sample": """
model = standard()
start = time.perf_counter()
idata = pm.sample(**KW, model=model, random_seed=1, progressbar=False,
                  compute_convergence_checks=False, nuts={"adaptation": "low_rank"})
""",
    "compile_nutpie": """
model = standard()
start = time.perf_counter()
idata = nutpie.sample(pm_birl.compile_nutpie(model), **KW, seed=1, progress_bar=False,
                      adaptation="low_rank")
""",
    "pm_birl.fit": """
model = standard()
start = time.perf_counter()
idata = pm_birl.fit(model, random_seed=1).idata
""",
}

_EPILOGUE = """
seconds = time.perf_counter() - start
ess = float(az.ess(idata, var_names=["w"])["w"].min())
print(json.dumps({"seconds": seconds, "ess": ess}))
"""


def _cpu_ticks() -> tuple[int, int]:
    with open("/proc/stat") as fh:
        parts = [int(x) for x in fh.readline().split()[1:]]
    idle = parts[3] + parts[4]
    return sum(parts) - idle, sum(parts)


def _child_ticks() -> int:
    t = os.times()
    return int((t.children_user + t.children_system) * os.sysconf("SC_CLK_TCK"))


def _env(tree: Path | None) -> dict | None:
    """The environment of a case: ``PYTHONPATH`` at ``tree`` if given."""
    if tree is None:
        return None
    return dict(os.environ) | {"PYTHONPATH": str(tree)}


def _run_case(name: str, tree: Path | None = None) -> dict:
    code = _PRELUDE + CASES[name] + _EPILOGUE
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        cwd=tree or ROOT,
        env=_env(tree),
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def _run_demo(tree: Path | None = None) -> dict:
    exe = shutil.which("pm-birl", path=str(Path(sys.executable).parent)) or "pm-birl"
    with tempfile.TemporaryDirectory() as tmp:
        cpu = os.times()
        start = time.perf_counter()
        subprocess.run(
            [exe, "demo", "--json", str(Path(tmp) / "demo.json")],
            capture_output=True,
            text=True,
            check=True,
            cwd=tmp,
            env=_env(tree),
        )
        seconds = time.perf_counter() - start
        after = os.times()
    used = after.children_user + after.children_system - cpu.children_user - cpu.children_system
    return {"seconds": seconds, "ess": float("nan"), "cpu_seconds": used}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--cases", nargs="+", default=[*CASES, "demo"])
    parser.add_argument("--json", type=Path)
    parser.add_argument("--tree", type=Path, help="run the pm_birl of this tree (PYTHONPATH)")
    args = parser.parse_args()
    tree = None if args.tree is None else args.tree.resolve()
    where = "" if tree is None else f", the pm_birl of {tree}"
    print(f"fresh-process fits, {args.repeats} repeats, {os.cpu_count()} cores{where}")
    rows = {}
    for name in args.cases:
        run = (lambda: _run_demo(tree)) if name == "demo" else (lambda n=name: _run_case(n, tree))
        run()  # warm-up: fills the disk caches, untimed
        load0 = os.getloadavg()[0]
        busy0, total0 = _cpu_ticks()
        own0 = _child_ticks()
        runs = [run() for _ in range(args.repeats)]
        busy1, total1 = _cpu_ticks()
        others = max(0.0, (busy1 - busy0) - (_child_ticks() - own0))
        others = others / max(1, total1 - total0) * (os.cpu_count() or 1)
        seconds = np.array([r["seconds"] for r in runs])
        ess = np.array([r["ess"] for r in runs])
        rows[name] = {
            "seconds": seconds.tolist(),
            "ess_per_s": (ess / seconds).tolist(),
            "load_average": [load0, os.getloadavg()[0]],
            "other_cores_busy": others,
        }
        eps = "" if np.isnan(ess).all() else f", bulk ESS/s {np.median(ess / seconds):.0f}"
        if "cpu_seconds" in runs[0]:
            cpu = [r["cpu_seconds"] for r in runs]
            rows[name]["cpu_seconds"] = cpu
            eps += f", CPU {np.median(cpu):.2f} s"
        print(
            f"  {name:15s} {np.median(seconds):6.2f} s (range {seconds.min():.2f}-"
            f"{seconds.max():.2f}){eps}; load {load0:.2f}, others kept {others:.2f} cores busy"
        )
    if "normal" in rows:
        base = np.median(rows["normal"]["seconds"])
        for name in ("pm.sample", "compile_nutpie", "pm_birl.fit"):
            if name in rows:
                print(f"  {name} / normal: {np.median(rows[name]['seconds']) / base:.2f}x")
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
