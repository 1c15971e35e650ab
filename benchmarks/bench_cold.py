"""The first run after a fresh install: ``pm-birl demo`` cold, then warm (issue 12).

Run from the repository root::

    python benchmarks/bench_cold.py                # clone, cold demo, warm demo
    python benchmarks/bench_cold.py --venv         # also time a fresh venv + pip install -e
    python benchmarks/bench_cold.py --json out.json --keep

What a user pays the first time: the committed tree is cloned into a temporary directory
(``git clone -q``: uncommitted edits are not measured), and ``pm-birl demo`` runs there
twice, with ``PYTHONPATH`` at the clone and every cache empty at the start:

* ``PM_BIRL_NUMBA_CACHE`` and ``NUMBA_CACHE_DIR``: empty folders (pm_birl's kernels,
  :mod:`pm_birl._numba_cache`, and any other numba cache);
* ``PYTENSOR_FLAGS=base_compiledir=<empty folder>``: PyTensor's compile directory, where
  its numba backend caches the compiled graphs and :func:`pm_birl.compile_nutpie` its C
  wrappers;
* ``MPLCONFIGDIR``: an empty matplotlib folder (its font cache is rebuilt once);
* the clone's ``__pycache__`` folders do not exist yet (the venv's site-packages keep
  theirs: see ``--venv`` for a fresh environment).

The first run is the cold one, the second the warm one (its caches are those the first
run filled). Each runs in a fresh interpreter, ``python -c`` calling
``pm_birl.cli.main(["demo", ...])``, the function behind the ``pm-birl`` script, with
numba's compile events recorded: every dispatcher compile (``numba:compile``, a cache
miss; a cache hit is not an event) and every uncached ``cfunc`` compile. It prints the
wall and CPU seconds of each run, the load (load average and the cores that other
processes kept busy, from ``/proc/stat``), and for each run what numba compiled: the count
and seconds of pm_birl's kernels, of PyTensor's graph functions and of the C wrappers, and
the slowest ones. It also checks that the two runs printed the same figures (the seconds
aside): a cold compile must not change a draw.

``--venv`` first creates a virtual environment in the temporary directory and runs ``pip
install -e`` of the clone into it (timed), then runs the two demos with that venv's
interpreter (its site-packages have no ``__pycache__`` either: the first import of each
library compiles its bytecode). If ``pip`` cannot reach a package index, it says so and
skips the venv. Target (issue 12): the cold ``pm-birl demo`` <= 60 s on a quiet 2-core
machine. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TARGET_S = 60.0

#: Run in the child: the ``pm-birl demo`` of the clone, with numba's compiles recorded.
_DRIVER = r"""
import json, sys, time
import numba
from numba.core import ccallback, event

records, stack = [], []

def _push():
    stack.append([time.perf_counter(), 0.0])

def _pop(name, module, kind):
    start, inner = stack.pop()
    seconds = time.perf_counter() - start
    if stack:
        stack[-1][1] += seconds
    records.append({"name": name, "module": module, "kind": kind, "seconds": seconds,
                    "self": seconds - inner, "depth": len(stack)})

class _Listener(event.Listener):
    def on_start(self, ev):
        _push()
    def on_end(self, ev):
        f = ev.data["dispatcher"].py_func
        _pop(f.__qualname__, f.__module__ or "", "jit")
        records[-1]["args"] = str(ev.data["args"])

event.register("numba:compile", _Listener())
_uncached = ccallback.CFunc._compile_uncached

def _compile_uncached(self):
    _push()
    try:
        return _uncached(self)
    finally:
        f = self._pyfunc
        _pop(f.__qualname__, getattr(f, "__module__", "") or "", "cfunc")

ccallback.CFunc._compile_uncached = _compile_uncached
t0 = time.perf_counter()
from pm_birl.cli import main
import pm_birl
status = main(["demo", "--json", sys.argv[1], "--no-progress"])
json.dump({"status": status, "seconds_in_process": time.perf_counter() - t0,
           "pm_birl": pm_birl.__file__, "compiles": records}, open(sys.argv[2], "w"))
sys.exit(status)
"""


def _cpu_ticks() -> tuple[int, int]:
    """Busy and total jiffies of all cores so far (``/proc/stat``)."""
    with open("/proc/stat") as fh:
        parts = [int(x) for x in fh.readline().split()[1:]]
    idle = parts[3] + parts[4]
    return sum(parts) - idle, sum(parts)


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _kind(record: dict) -> str:
    """What a compile was: a pm_birl kernel, a C wrapper, a PyTensor graph, or other."""
    if record["kind"] == "cfunc":
        return "C wrappers (cfunc)"
    module = record["module"]
    if module.startswith("pm_birl"):
        return "pm_birl kernels"
    if module.startswith("pytensor") or not module or "numba_funcified" in module:
        return "PyTensor graph functions"
    return f"other ({module.split('.')[0]})"


def _summarise(compiles: list[dict]) -> dict:
    """Count and seconds per kind (outermost compiles' wall; nested ones' own time), and
    pm_birl's kernels compiled for more than one signature (each is a full compile)."""
    out: dict[str, dict] = {}
    signatures: dict[str, int] = {}
    for r in compiles:
        row = out.setdefault(_kind(r), {"count": 0, "self_seconds": 0.0})
        row["count"] += 1
        row["self_seconds"] += r["self"]
        if _kind(r) == "pm_birl kernels":
            key = f"{r['module']}.{r['name']}"
            signatures[key] = signatures.get(key, 0) + 1
    total = sum(r["seconds"] for r in compiles if r["depth"] == 0)
    repeated = {k: n for k, n in signatures.items() if n > 1}
    return {"by_kind": out, "total_seconds": total, "count": len(compiles), "repeated": repeated}


def _run_demo(python: str, env: dict, workdir: Path, label: str) -> dict:
    workdir.mkdir()
    figures, compiles = workdir / "demo.json", workdir / "compiles.json"
    load0 = os.getloadavg()[0]
    busy0, total0 = _cpu_ticks()
    cpu0 = _children_cpu()
    start = time.perf_counter()
    proc = subprocess.run(
        [python, "-c", _DRIVER, str(figures), str(compiles)],
        capture_output=True,
        text=True,
        env=env,
        cwd=workdir,
    )
    wall = time.perf_counter() - start
    cpu = _children_cpu() - cpu0
    busy1, total1 = _cpu_ticks()
    if proc.returncode != 0:
        sys.exit(f"{label} demo failed (exit {proc.returncode}):\n{proc.stderr[-4000:]}")
    ticks = os.sysconf("SC_CLK_TCK")
    others = max(0.0, (busy1 - busy0) - cpu * ticks) / max(1, total1 - total0)
    info = json.loads(compiles.read_text())
    return {
        "label": label,
        "wall_seconds": wall,
        "cpu_seconds": cpu,
        "load_average": [load0, os.getloadavg()[0]],
        "other_cores_busy": others * (os.cpu_count() or 1),
        "pm_birl": info["pm_birl"],
        "stdout": proc.stdout,
        "figures": json.loads(figures.read_text()),
        "compiles": info["compiles"],
        "summary": _summarise(info["compiles"]),
    }


def _make_venv(tmp: Path, clone: Path) -> tuple[str | None, dict]:
    """A fresh venv with the clone installed editable; (python, timings) or (None, why)."""
    venv = tmp / "venv"
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    made = time.perf_counter() - start
    python = str(venv / "bin" / "python")
    start = time.perf_counter()
    proc = subprocess.run(
        [python, "-m", "pip", "install", "--quiet", "-e", str(clone)],
        capture_output=True,
        text=True,
    )
    installed = time.perf_counter() - start
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
        return None, {"skipped": "pip install failed (no reachable index?): " + " | ".join(tail)}
    return python, {"venv_seconds": made, "pip_install_seconds": installed}


def _report(run: dict) -> None:
    s = run["summary"]
    la = run["load_average"]
    print(
        f"  {run['label']:5s} demo: {run['wall_seconds']:6.1f} s wall, "
        f"{run['cpu_seconds']:6.1f} s CPU; load average {la[0]:.2f} -> {la[1]:.2f}, others kept "
        f"{run['other_cores_busy']:.2f} cores busy"
    )
    print(f"        numba compiled {s['count']} functions in {s['total_seconds']:.1f} s:")
    for kind, row in sorted(s["by_kind"].items()):
        print(f"          {kind:26s} {row['count']:4d}  {row['self_seconds']:6.1f} s")
    if s["repeated"]:
        n = sum(s["repeated"].values()) - len(s["repeated"])
        print(f"        pm_birl kernels of 2+ signatures: {len(s['repeated'])} ({n} extra)")
    slow = sorted(run["compiles"], key=lambda r: -r["self"])[:8]
    for r in slow:
        print(f"          {r['self']:6.2f} s  {r['module']}.{r['name']} ({r['kind']})")


def _same_figures(a: dict, b: dict) -> bool:
    """The two runs' JSON figures agree except for the timings."""
    drop = ("seconds", "sample_seconds")
    return {k: v for k, v in a.items() if k not in drop} == {
        k: v for k, v in b.items() if k not in drop
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--venv", action="store_true", help="also time a fresh venv install")
    parser.add_argument("--keep", action="store_true", help="keep the temporary directory")
    parser.add_argument("--json", type=Path, help="write the figures as JSON")
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="pm_birl_cold_"))
    try:
        clone = tmp / "clone"
        subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
        head = subprocess.run(
            ["git", "-C", str(clone), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        for name in ("numba", "numba-own", "pytensor", "matplotlib"):
            (tmp / name).mkdir()
        env = dict(os.environ)
        flags = [f for f in env.get("PYTENSOR_FLAGS", "").split(",") if f]
        flags = [f for f in flags if not f.startswith("base_compiledir=")]
        env |= {
            "PYTHONPATH": str(clone),
            "PM_BIRL_NUMBA_CACHE": str(tmp / "numba"),
            "NUMBA_CACHE_DIR": str(tmp / "numba-own"),
            "PYTENSOR_FLAGS": ",".join([*flags, f"base_compiledir={tmp / 'pytensor'}"]),
            "MPLCONFIGDIR": str(tmp / "matplotlib"),
        }
        out: dict = {"commit": head, "cores": os.cpu_count()}
        python = sys.executable
        print(f"pm-birl demo after a fresh install, commit {head}, {os.cpu_count()} cores")
        if args.venv:
            venv_python, info = _make_venv(tmp, clone)
            out["venv"] = info
            if venv_python is None:
                print(f"  venv: skipped ({info['skipped']})")
            else:
                python = venv_python
                env.pop("PYTHONPATH")  # the venv's editable install points at the clone
                print(
                    f"  venv: python -m venv {info['venv_seconds']:.1f} s, pip install -e "
                    f"{info['pip_install_seconds']:.1f} s"
                )
        runs = [_run_demo(python, env, tmp / f"run-{label}", label) for label in ("cold", "warm")]
        if not runs[0]["pm_birl"].startswith(str(clone)):
            sys.exit(f"the demo imported {runs[0]['pm_birl']}, not the clone's pm_birl")
        for run in runs:
            _report(run)
        same = _same_figures(runs[0]["figures"], runs[1]["figures"])
        cold = runs[0]["wall_seconds"]
        verdict = "met" if cold <= TARGET_S else "missed"
        print(
            f"  cold / warm: {cold / runs[1]['wall_seconds']:.1f}x; target <= {TARGET_S:.0f} s "
            f"cold: {verdict}"
        )
        print(f"  the two runs printed the same figures (timings aside): {same}")
        out |= {"runs": [{k: v for k, v in r.items() if k != "stdout"} for r in runs]}
        out |= {"same_figures": same, "target_seconds": TARGET_S}
        if args.json is not None:
            args.json.write_text(json.dumps(out, indent=1))
    finally:
        if args.keep:
            print(f"  kept {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
