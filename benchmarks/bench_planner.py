"""Benchmarks of the pm_birl planner, the OptimalQ Op, the model's logp+gradient and a full fit.

Run from the repository root::

    python benchmarks/bench_planner.py            # full run (a few minutes on 2 cores)
    python benchmarks/bench_planner.py --quick    # smaller repeats and sizes (about a minute)
    python benchmarks/bench_planner.py --json results.json

The standard task is the 8x8 grid world of the issue: ``GridWorld(size=8, n_features=4,
slip=0.1, discount=0.95, seed=0)``, ``w_true ~ N(0, 1)`` (seed 0), ``demonstrate(world,
w_true, coverage=0.5, rng=1)`` and ``boltzmann_model(world, demos, beta=5.0)``.

Figures (see benchmarks/README.md for what each one means):

1. one Q* solve (``pm_birl.optimal_q``) and the plain NumPy dense solve
   (``pm_birl.testing.dense_optimal_q``);
2. one evaluation of a compiled ``optimal_q`` Op at a fixed ``w``, with and without the
   policy cache;
3. one logp+gradient evaluation of the model at a fixed point, along a random walk of
   small steps and at fresh independent points, with and without the cache;
4. a full fit: ``nutpie.compile_pymc_model`` and ``nutpie.sample`` apart, cached and
   uncached, and ``pm.sample`` end to end in a fresh process;
5. value and policy iteration on random sparse controller graphs of 10^3 .. 10^5 vertices,
   in fresh processes, with the Bellman residual and the peak memory.

Times are given as the minimum and median over repeated blocks of calls (the machine may
be shared, so the minimum is the best estimate of the cost) and as CPU time
(``time.thread_time`` for calls made in this thread, ``time.process_time`` for the
multi-threaded sampler).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

# Targets of the issue, for these 2-core machines.
TARGET_LOGP_GRAD_US = 100.0
TARGET_SAMPLING_S = 2.5
TARGET_PM_SAMPLE_S = 10.0
TARGET_OP_VS_DENSE = 5.0

GRID = dict(size=8, n_features=4, slip=0.1, discount=0.95, seed=0)
W_SEED = 0
DEMO_RNG = 1
POINT_SEED = 2
SAMPLE_SEED = 1
WALK_SD = 0.05
DRAWS = 1000
TUNE = 1000
CHAINS = 4
CORES = 2

CG_ACTIONS = 10
CG_FEATURES = 4
CG_WINDOW = 50
CG_DISCOUNT = 0.95
CG_TOL = 1e-10


# --- helpers --------------------------------------------------------------------------------


def fmt_time(seconds: float | None) -> str:
    """A time with a unit that keeps 3-4 significant digits."""
    if seconds is None or not np.isfinite(seconds):
        return "-"
    if seconds < 1e-3:
        return f"{seconds * 1e6:.1f} us"
    if seconds < 1.0:
        return f"{seconds * 1e3:.2f} ms"
    return f"{seconds:.2f} s"


def fmt_ratio(x: float | None) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:.1f}x"


def verdict(ok: bool | None) -> str:
    return "n/a" if ok is None else ("PASS" if ok else "MISS")


def time_calls(fn, points: list, *, repeats: int) -> dict:
    """Per-call wall and CPU (thread) time of ``fn(p)`` over ``points``, in ``repeats`` blocks.

    ``points`` holds ``repeats * n`` arguments; block ``r`` calls ``fn`` on the ``r``-th
    slice of ``n`` of them. Returns min and median over the blocks of the per-call mean.
    """
    n = len(points) // repeats
    walls, cpus = [], []
    for r in range(repeats):
        block = points[r * n : (r + 1) * n]
        c0 = time.thread_time()
        t0 = time.perf_counter()
        for p in block:
            fn(p)
        t1 = time.perf_counter()
        c1 = time.thread_time()
        walls.append((t1 - t0) / n)
        cpus.append((c1 - c0) / n)
    return {
        "wall_min_s": min(walls),
        "wall_median_s": statistics.median(walls),
        "cpu_min_s": min(cpus),
        "cpu_median_s": statistics.median(cpus),
        "calls_per_block": n,
        "blocks": repeats,
    }


def versions() -> dict:
    import arviz
    import numba
    import nutpie
    import pymc
    import pytensor
    import scipy

    import pm_birl

    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            cwd=Path(__file__).resolve().parent,
            check=False,
        ).stdout.strip()
    except OSError:
        commit = ""
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:
        affinity = os.cpu_count()
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "cpus_usable": affinity,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "pymc": pymc.__version__,
        "pytensor": pytensor.__version__,
        "nutpie": nutpie.__version__,
        "numba": numba.__version__,
        "arviz": arviz.__version__,
        "pm_birl": pm_birl.__version__,
        "git_commit": commit,
    }


def standard_task(*, cache: bool = True):
    import pm_birl

    world = pm_birl.GridWorld(**GRID)
    w_true = np.random.default_rng(W_SEED).normal(size=GRID["n_features"])
    demos = pm_birl.demonstrate(world, w_true, coverage=0.5, rng=DEMO_RNG)
    model = pm_birl.boltzmann_model(world, demos, beta=5.0, cache=cache)
    return world, w_true, demos, model


def n_leapfrog(trace) -> dict:
    """Total leapfrog steps in the draws and the warm-up of a nutpie/PyMC trace."""
    out = {}
    for group, key in (("sample_stats", "draws"), ("warmup_sample_stats", "tune")):
        try:
            stats = trace[group]
        except KeyError:
            continue
        for name in ("n_steps", "tree_size"):
            try:
                out[key] = int(np.asarray(stats[name]).sum())
                break
            except KeyError:
                continue
    out["total"] = sum(out.values())
    return out


def divergences(trace) -> int | None:
    try:
        return int(np.asarray(trace["sample_stats"]["diverging"]).sum())
    except KeyError:
        return None


class OtherLoad:
    """CPU time that other processes took while a section ran, from ``/proc/stat``.

    ``busy`` jiffies of the whole machine minus this process's (and its finished
    children's) user+system time, divided by the wall time: the number of cores that
    other processes kept busy on average.
    """

    def __init__(self) -> None:
        self.t0, self.busy0, self.own0 = self._snapshot()

    @staticmethod
    def _snapshot() -> tuple[float, float, float]:
        try:
            with open("/proc/stat") as fh:
                fields = [int(x) for x in fh.readline().split()[1:]]
            idle = fields[3] + (fields[4] if len(fields) > 4 else 0)
            busy = (sum(fields[:8]) - idle) / os.sysconf("SC_CLK_TCK")
        except (OSError, ValueError, IndexError):
            busy = float("nan")
        own = 0.0
        for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
            ru = resource.getrusage(who)
            own += ru.ru_utime + ru.ru_stime
        return time.perf_counter(), busy, own

    def cores(self) -> float:
        """Average number of cores that other processes used since construction."""
        t1, busy1, own1 = self._snapshot()
        if t1 - self.t0 <= 0:
            return float("nan")
        return max(0.0, ((busy1 - self.busy0) - (own1 - self.own0)) / (t1 - self.t0))


def load_note(load: OtherLoad, section: dict) -> None:
    section["other_processes_cores"] = c = load.cores()
    print(f"  (other processes kept {c:.2f} of {os.cpu_count()} cores busy meanwhile)")


# --- 1-3: solves, Op and logp+gradient ------------------------------------------------------


def bench_solves(world, quick: bool) -> dict:
    import pm_birl
    from pm_birl.testing import dense_optimal_q

    rng = np.random.default_rng(POINT_SEED)
    w = rng.normal(size=world.n_features)
    pm_birl.optimal_q(world, w)  # compile / load the kernels
    dense_optimal_q(world.mdp, w)
    reps = 5 if quick else 9
    fast = time_calls(
        lambda p: pm_birl.optimal_q(world, p), [w] * (reps * (50 if quick else 200)), repeats=reps
    )
    dense = time_calls(
        lambda p: dense_optimal_q(world.mdp, p), [w] * (reps * (5 if quick else 20)), repeats=reps
    )
    agree = float(np.max(np.abs(pm_birl.optimal_q(world, w) - dense_optimal_q(world.mdp, w))))
    return {
        "w": w.tolist(),
        "optimal_q": fast,
        "dense_optimal_q": dense,
        "ratio_dense_over_optimal_q": dense["wall_min_s"] / fast["wall_min_s"],
        "max_abs_difference": agree,
    }


def bench_op(world, quick: bool) -> dict:
    import pytensor
    import pytensor.tensor as pt

    from pm_birl.ops import optimal_q
    from pm_birl.ops.policy_cache import cache_stats, clear_cache

    w_var = pt.dvector("w")
    x = np.random.default_rng(POINT_SEED).normal(size=world.n_features)
    reps = 5 if quick else 9
    n = 500 if quick else 3000
    out = {}
    for cache in (True, False):
        f = pytensor.function([w_var], optimal_q(w_var, world, cache=cache), trust_input=True)
        for _ in range(50):
            f(x)
        clear_cache()
        res = time_calls(f, [x] * (reps * n), repeats=reps)
        st = cache_stats()
        if cache:
            res["cache"] = st
            res["hit_rate"] = st["hits"] / max(1, st["hits"] + st["misses"])
        out["cached" if cache else "uncached"] = res
    out["ratio_uncached_over_cached"] = out["uncached"]["wall_min_s"] / out["cached"]["wall_min_s"]
    return out


def bench_logp_grad(world, demos, quick: bool) -> dict:
    import pytensor

    import pm_birl
    from pm_birl.ops.policy_cache import cache_stats, clear_cache

    reps = 5 if quick else 9
    n = 500 if quick else 2000
    K = world.n_features
    rng = np.random.default_rng(POINT_SEED + 1)
    start = rng.normal(size=K)
    same = [start] * (reps * n)
    steps = rng.normal(scale=WALK_SD, size=(reps * n, K))
    walk = list(np.ascontiguousarray(start + np.cumsum(steps, axis=0)))
    fresh = list(np.ascontiguousarray(rng.normal(size=(reps * n, K))))
    out = {}
    for cache in (True, False):
        model = pm_birl.boltzmann_model(world, demos, beta=5.0, cache=cache)
        logp = model.logp()
        grads = pytensor.grad(logp, model.value_vars)
        t0 = time.perf_counter()
        f = pytensor.function(model.value_vars, [logp, *grads], trust_input=True)
        compile_s = time.perf_counter() - t0
        for p in walk[:50]:
            f(p)
        res = {"compile_s": compile_s}
        for name, points in (("same_point", same), ("random_walk", walk), ("fresh_points", fresh)):
            clear_cache()
            r = time_calls(f, points, repeats=reps)
            if cache:
                st = cache_stats()
                r["cache"] = st
                r["hit_rate"] = st["hits"] / max(1, st["hits"] + st["misses"])
                r["policy_steps_per_miss"] = st["policy_steps"] / max(1, st["misses"])
            res[name] = r
        out["cached" if cache else "uncached"] = res
    return out


# --- 4: full fit ----------------------------------------------------------------------------


def bench_nutpie(model, *, repeats: int) -> dict:
    import nutpie

    t0 = time.perf_counter()
    c0 = time.process_time()
    compiled = nutpie.compile_pymc_model(model)
    res = {"compile_wall_s": time.perf_counter() - t0, "compile_cpu_s": time.process_time() - c0}
    runs = []
    for r in range(repeats):
        t0 = time.perf_counter()
        c0 = time.process_time()
        trace = nutpie.sample(
            compiled,
            draws=DRAWS,
            tune=TUNE,
            chains=CHAINS,
            cores=CORES,
            seed=SAMPLE_SEED + r,
            progress_bar=False,
        )
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0
        steps = n_leapfrog(trace)
        runs.append(
            {
                "wall_s": wall,
                "cpu_s": cpu,
                "leapfrog": steps,
                "cpu_per_leapfrog_s": cpu / max(1, steps["total"]),
                "divergences": divergences(trace),
            }
        )
    walls = [r["wall_s"] for r in runs]
    res.update(
        {
            "runs": runs,
            "sample_wall_min_s": min(walls),
            "sample_wall_median_s": statistics.median(walls),
            "sample_cpu_min_s": min(r["cpu_s"] for r in runs),
            "leapfrog_total_first_run": runs[0]["leapfrog"]["total"],
            "cpu_per_leapfrog_min_s": min(r["cpu_per_leapfrog_s"] for r in runs),
        }
    )
    return res


def child_pm_sample() -> dict:
    """``pm.sample`` end to end on the standard task (run in a fresh process)."""
    import pymc as pm

    _, _, _, model = standard_task(cache=True)
    t0 = time.perf_counter()
    c0 = time.process_time()
    with model:
        idata = pm.sample(
            draws=DRAWS,
            tune=TUNE,
            chains=CHAINS,
            cores=CORES,
            random_seed=SAMPLE_SEED,
            progressbar=False,
        )
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    attrs = idata["posterior"].attrs
    sampler = idata["sample_stats"].attrs.get("inference_library", "?")
    return {
        "wall_s": wall,
        "cpu_s": cpu,
        "sampling_time_s": float(attrs.get("sampling_time", float("nan"))),
        "sampler": str(sampler),
        "leapfrog_draws": n_leapfrog(idata).get("draws"),
        "divergences": divergences(idata),
    }


# --- 5: large controller graphs -------------------------------------------------------------


def random_controller_graph(S: int, *, seed: int = 0):
    """``S`` vertices, ``A`` controllers each, to a random vertex within ``CG_WINDOW`` indices.

    A controller reaches its target with probability ``p ~ U(0.7, 1.0)`` and otherwise stays
    put: two transition entries per edge, ``S * A`` edges, ``K`` random features per edge.
    """
    import scipy.sparse as sp

    import pm_birl

    rng = np.random.default_rng(seed)
    A, K = CG_ACTIONS, CG_FEATURES
    window = min(CG_WINDOW, max(1, (S - 1) // 2))
    src = np.repeat(np.arange(S, dtype=np.int64), A)
    offset = rng.integers(1, window + 1, size=S * A) * rng.choice([-1, 1], size=S * A)
    target = (src + offset) % S
    p = rng.uniform(0.7, 1.0, size=S * A)
    rows = np.concatenate([np.arange(S * A), np.arange(S * A)])
    cols = np.concatenate([target, src])
    vals = np.concatenate([p, 1.0 - p])
    P = sp.csr_array((vals, (rows, cols)), shape=(S * A, S))
    features = rng.normal(size=(S, A, K))
    return pm_birl.ControllerGraph.from_arrays(P, features, discount=CG_DISCOUNT)


def bellman_residual(mdp, w, Q) -> float:
    """``max |Q - (R + gamma P max Q)|`` over available pairs of non-terminal states."""
    import scipy.sparse as sp

    S, A = mdp.n_states, mdp.n_actions
    P = sp.csr_array((mdp.probs, mdp.indices, mdp.indptr), shape=(S * A, S))
    V = np.where(mdp.terminal, 0.0, np.max(np.where(mdp.action_mask, Q, -np.inf), axis=1))
    TQ = mdp.features @ w + mdp.discount * (P @ V).reshape(S, A)
    live = mdp.action_mask & ~mdp.terminal[:, None]
    return float(np.max(np.abs(Q[live] - TQ[live])))


def rss_bytes() -> int:
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):
        return 0


def peak_rss_bytes() -> int:
    """Peak resident set size of this process: ``VmHWM``, or ``ru_maxrss`` without /proc."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError):
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak if sys.platform == "darwin" else peak * 1024


def reset_peak_rss() -> bool:
    """Reset ``VmHWM`` to the current RSS (Linux ``clear_refs`` 5); False where unsupported."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def child_planner(sizes: list[int], repeats: list[int]) -> dict:
    """Value and policy iteration on random controller graphs (run in a fresh process)."""
    from pm_birl.planning import policy_iteration, value_iteration

    w = np.random.default_rng(W_SEED + 5).normal(size=CG_FEATURES)
    small = random_controller_graph(300, seed=99)  # > 256 states: the Gauss-Seidel path too
    value_iteration(small, w, tol=CG_TOL)
    policy_iteration(small, w, tol=CG_TOL)
    out = {"rss_after_imports_bytes": rss_bytes(), "sizes": {}}
    for S, reps in zip(sizes, repeats, strict=True):
        t0 = time.perf_counter()
        world = random_controller_graph(S, seed=0)
        build_s = time.perf_counter() - t0
        mdp = world.mdp
        world_bytes = sum(
            a.nbytes
            for a in (
                mdp.indptr,
                mdp.indices,
                mdp.probs,
                mdp.features,
                mdp.action_mask,
                mdp.terminal,
            )
        )
        res = {
            "n_states": S,
            "n_actions": mdp.n_actions,
            "n_edges": int(mdp.action_mask.sum()),
            "nnz": int(mdp.indices.size),
            "build_s": build_s,
            "world_bytes": world_bytes,
            "dense_SxS_bytes": S * S * 8,
            "rss_before_bytes": rss_bytes(),
            "peak_rss_before_bytes": peak_rss_bytes(),
        }
        for name, fn in (
            ("value_iteration", value_iteration),
            ("policy_iteration", policy_iteration),
        ):
            walls, cpus = [], []
            rss0 = rss_bytes()
            peak_reset = reset_peak_rss()
            for _ in range(reps):
                c0 = time.thread_time()
                t0 = time.perf_counter()
                r = fn(world, w, tol=CG_TOL)
                walls.append(time.perf_counter() - t0)
                cpus.append(time.thread_time() - c0)
            res[name] = {
                "wall_min_s": min(walls),
                "wall_median_s": statistics.median(walls),
                "cpu_min_s": min(cpus),
                "n_iter": r.n_iter,
                "repeats": reps,
                "rss_before_bytes": rss0,
                "peak_rss_bytes": peak_rss_bytes(),
                "peak_is_of_this_call": peak_reset,
                "bellman_residual": bellman_residual(mdp, w, r.Q),
            }
        res["same_policy"] = bool(
            np.array_equal(value_iteration(world, w, tol=CG_TOL).policy, r.policy)
        )
        out["sizes"][str(S)] = res
        del world, mdp
    # VmHWM was reset before each planner call: the process peak is the largest one seen.
    out["peak_rss_bytes"] = max(
        [peak_rss_bytes()]
        + [r["peak_rss_before_bytes"] for r in out["sizes"].values()]
        + [
            r[name]["peak_rss_bytes"]
            for r in out["sizes"].values()
            for name in ("value_iteration", "policy_iteration")
        ]
    )
    return out


def run_child(args: list[str], timeout: float = 900) -> dict:
    proc = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        return {"error": f"child {args} exited {proc.returncode}: {proc.stderr[-2000:]}"}
    return json.loads(lines[-1])


# --- report ---------------------------------------------------------------------------------


def print_row(label: str, *cols: str, width: int = 58) -> None:
    print((f"  {label:<{width}}" + "".join(f"{c:>13}" for c in cols)).rstrip())


def header(title: str, *cols: str) -> None:
    print()
    print(title)
    print_row("", *cols)


def report_time_row(label: str, r: dict, extra: str = "") -> None:
    times = (fmt_time(r[k]) for k in ("wall_min_s", "wall_median_s", "cpu_median_s"))
    print_row(label, *times, extra)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats and smaller sizes")
    parser.add_argument("--json", metavar="PATH", help="write all figures to PATH as JSON")
    parser.add_argument("--child", choices=("planner", "pm_sample"), help=argparse.SUPPRESS)
    parser.add_argument("--sizes", default="", help=argparse.SUPPRESS)
    parser.add_argument("--repeats", default="", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args.child == "planner":
        sizes = [int(s) for s in args.sizes.split(",")]
        reps = [int(s) for s in args.repeats.split(",")]
        print(json.dumps(child_planner(sizes, reps)))
        return 0
    if args.child == "pm_sample":
        print(json.dumps(child_pm_sample()))
        return 0

    t_start = time.perf_counter()
    quick = args.quick
    results: dict = {"mode": "quick" if quick else "full", "date": time.strftime("%Y-%m-%d")}
    results["machine"] = versions()
    results["loadavg_start"] = list(os.getloadavg())

    m = results["machine"]
    print(f"pm_birl planner benchmark ({results['mode']}), {time.strftime('%Y-%m-%d %H:%M')}")
    print(f"  platform  {m['platform']} ({m['processor']})")
    print(f"  CPUs      {m['cpu_count']} ({m['cpus_usable']} usable)")
    print(
        f"  versions  python {m['python']}, numpy {m['numpy']}, scipy {m['scipy']}, "
        f"pymc {m['pymc']}, pytensor {m['pytensor']}, nutpie {m['nutpie']}, "
        f"numba {m['numba']}, arviz {m['arviz']}, pm_birl {m['pm_birl']} ({m['git_commit']})"
    )
    la = results["loadavg_start"]
    print(f"  load avg  {la[0]:.2f} {la[1]:.2f} {la[2]:.2f} at start (1/5/15 min)")
    print(
        "  times: min and median over blocks of calls of the per-call wall time, and the "
        "median per-call CPU time"
    )

    world, w_true, demos, model = standard_task(cache=True)
    results["task"] = {
        "grid": GRID,
        "w_true": w_true.tolist(),
        "n_demos": len(demos),
        "S": world.n_states,
        "A": world.n_actions,
        "K": world.n_features,
    }
    cols = ("wall min", "wall median", "CPU median", "")

    # 1 ----------------------------------------------------------------------------------
    load = OtherLoad()
    solves = bench_solves(world, quick)
    results["1_solve"] = solves
    header(
        f"[1] One Q* solve of the 8x8 world (S={world.n_states}, A={world.n_actions}, "
        f"K={world.n_features})",
        *cols,
    )
    report_time_row("pm_birl.optimal_q(world, w)", solves["optimal_q"])
    report_time_row("pm_birl.testing.dense_optimal_q(world.mdp, w)", solves["dense_optimal_q"])
    print_row(
        "ratio dense / optimal_q (wall min)", fmt_ratio(solves["ratio_dense_over_optimal_q"])
    )
    print_row("max |difference| of the two Q*", f"{solves['max_abs_difference']:.1e}")
    dense_s = solves["dense_optimal_q"]["wall_min_s"]
    load_note(load, solves)

    # 2 ----------------------------------------------------------------------------------
    load = OtherLoad()
    op = bench_op(world, quick)
    results["2_op"] = op
    header("[2] One compiled OptimalQ Op evaluation, same w every call", *cols)
    report_time_row(
        "optimal_q(w, world), cache=True", op["cached"], f"hits {op['cached']['hit_rate']:.0%}"
    )
    report_time_row("optimal_q(w, world), cache=False", op["uncached"])
    print_row(
        "ratio cache=False / cache=True (wall min)", fmt_ratio(op["ratio_uncached_over_cached"])
    )
    op["ratio_dense_over_cached"] = dense_s / op["cached"]["wall_min_s"]
    print_row("ratio plain dense solve [1] / cached Op", fmt_ratio(op["ratio_dense_over_cached"]))
    load_note(load, op)

    # 3 ----------------------------------------------------------------------------------
    load = OtherLoad()
    lg = bench_logp_grad(world, demos, quick)
    results["3_logp_grad"] = lg
    header(
        "[3] One logp+gradient evaluation of the 8x8 model (pytensor.function, trust_input)",
        *cols[:3],
        "cache hits",
    )
    labels = {
        "same_point": "same point every call",
        "random_walk": f"random walk, steps N(0, {WALK_SD}^2)",
        "fresh_points": "fresh N(0, 1) points",
    }
    for cache in ("cached", "uncached"):
        for key, text in labels.items():
            r = lg[cache][key]
            hits = f"{r['hit_rate']:.1%}" if "hit_rate" in r else "-"
            report_time_row(f"{text}, cache={cache == 'cached'}", r, hits)
    for key in labels:
        lg[f"ratio_dense_over_cached_{key}"] = dense_s / lg["cached"][key]["wall_min_s"]
        lg[f"ratio_uncached_over_cached_{key}"] = (
            lg["uncached"][key]["wall_min_s"] / lg["cached"][key]["wall_min_s"]
        )
    print_row("ratios (wall min), cache=True vs", "same point", "random walk", "fresh points")
    print_row(
        "   cached Op vs plain dense solve: dense [1] / logp+grad",
        *(fmt_ratio(lg[f"ratio_dense_over_cached_{k}"]) for k in labels),
    )
    print_row(
        "   cache=False / cache=True",
        *(fmt_ratio(lg[f"ratio_uncached_over_cached_{k}"]) for k in labels),
    )
    print_row(
        "   policy-iteration steps per cache miss",
        *(
            "-" if lg["cached"][k]["cache"]["misses"] == 0
            else f"{lg['cached'][k]['policy_steps_per_miss']:.2f}"
            for k in labels
        ),
    )  # fmt: skip
    load_note(load, lg)

    # 4 ----------------------------------------------------------------------------------
    load = OtherLoad()
    fit_reps = 1 if quick else 3
    fit = {"cached": bench_nutpie(model, repeats=fit_reps)}
    if not quick:
        _, _, _, model_nc = standard_task(cache=False)
        fit["uncached"] = bench_nutpie(model_nc, repeats=2)
        fit["pm_sample"] = run_child(["--child", "pm_sample"])
    results["4_fit"] = fit
    header(
        f"[4] Full fit, {CHAINS} chains x ({TUNE} tune + {DRAWS} draws), cores={CORES}",
        "compile",
        "sample min",
        "sample CPU",
        "leapfrog",
    )
    for key in ("cached", "uncached"):
        if key not in fit:
            continue
        r = fit[key]
        runs = f"{len(r['runs'])} run" + "s" * (len(r["runs"]) > 1)
        print_row(
            f"nutpie, cache={key == 'cached'} (sampling: min of {runs})",
            fmt_time(r["compile_wall_s"]),
            fmt_time(r["sample_wall_min_s"]),
            fmt_time(r["sample_cpu_min_s"]),
            f"{r['leapfrog_total_first_run']:,}",
        )
        print_row(
            "   CPU per leapfrog step (one logp+grad); divergences",
            "",
            "",
            fmt_time(r["cpu_per_leapfrog_min_s"]),
            str(r["runs"][0]["divergences"]),
        )
    if "uncached" in fit:
        # Compare runs of the same seeds: they take the same trajectories (same n_steps).
        n = min(len(fit["cached"]["runs"]), len(fit["uncached"]["runs"]))
        c_runs, u_runs = fit["cached"]["runs"][:n], fit["uncached"]["runs"][:n]
        fit["ratio_seeds"] = [SAMPLE_SEED + i for i in range(n)]
        fit["same_leapfrog_steps"] = all(
            a["leapfrog"]["total"] == b["leapfrog"]["total"]
            for a, b in zip(c_runs, u_runs, strict=True)
        )
        fit["ratio_sampling_uncached_over_cached"] = min(r["wall_s"] for r in u_runs) / min(
            r["wall_s"] for r in c_runs
        )
        fit["ratio_sampling_cpu_uncached_over_cached"] = min(r["cpu_s"] for r in u_runs) / min(
            r["cpu_s"] for r in c_runs
        )
        seeds = f"seeds {fit['ratio_seeds'][0]}-{fit['ratio_seeds'][-1]}"
        print_row(
            f"ratio cache=False / cache=True, {seeds} (wall, CPU)",
            "",
            fmt_ratio(fit["ratio_sampling_uncached_over_cached"]),
            fmt_ratio(fit["ratio_sampling_cpu_uncached_over_cached"]),
        )
        print_row(f"   same n_steps with and without the cache: {fit['same_leapfrog_steps']}")
    pm_s = fit.get("pm_sample")
    if pm_s and "error" not in pm_s:
        print_row(
            f"pm.sample, cache=True, fresh process ({pm_s['sampler']})",
            fmt_time(pm_s["wall_s"] - pm_s["sampling_time_s"]),
            fmt_time(pm_s["sampling_time_s"]),
            fmt_time(pm_s["cpu_s"]),
            f"{pm_s['leapfrog_draws']:,}",
        )
        print_row(
            f"   end to end {fmt_time(pm_s['wall_s'])} (compile = total - sampling_time; "
            "CPU and leapfrog: whole call, draws only)",
            width=0,
        )
    elif pm_s:
        print(f"  pm.sample failed: {pm_s['error']}")
    load_note(load, fit)

    # 5 ----------------------------------------------------------------------------------
    groups = [([1_000, 10_000], [5, 3] if not quick else [3, 1])]
    if not quick:
        groups.append(([100_000], [2]))
    load = OtherLoad()
    planner: dict = {"sizes": {}, "children": []}
    for sizes, reps in groups:
        child = run_child(
            [
                "--child",
                "planner",
                "--sizes",
                ",".join(map(str, sizes)),
                "--repeats",
                ",".join(map(str, reps)),
            ]
        )
        planner["children"].append(child)
        if "error" in child:
            print(f"  planner child failed: {child['error']}")
            continue
        for S, r in child["sizes"].items():
            r["process_peak_rss_bytes"] = child["peak_rss_bytes"]
            r["process_rss_after_imports_bytes"] = child["rss_after_imports_bytes"]
            planner["sizes"][S] = r
    results["5_planner"] = planner
    header(
        f"[5] Planner on random sparse controller graphs (A={CG_ACTIONS}, K={CG_FEATURES}, "
        f"gamma={CG_DISCOUNT}, tol={CG_TOL:g}), fresh process per group",
        "wall min",
        "CPU min",
        "iterations",
        "residual",
    )
    for S, r in planner["sizes"].items():
        print(
            f"  S = {int(S):,} vertices, {r['n_edges']:,} edges, {r['nnz']:,} transition entries; "
            f"from_arrays {fmt_time(r['build_s'])}"
        )
        for name, unit in (("value_iteration", "sweeps"), ("policy_iteration", "steps")):
            v = r[name]
            print_row(
                f"   {name}(world, w, tol={CG_TOL:g})",
                fmt_time(v["wall_min_s"]),
                fmt_time(v["cpu_min_s"]),
                f"{v['n_iter']} {unit}",
                f"{v['bellman_residual']:.1e}",
            )
        print_row(f"   same greedy policy from both: {r['same_policy']}")
    big = planner["sizes"].get("100000")
    if big:
        mb = 2.0**20
        peak_all = big["process_peak_rss_bytes"]
        print_row(
            f"   10^5 memory: world arrays {big['world_bytes'] / mb:,.0f} MB; process RSS "
            f"{big['process_rss_after_imports_bytes'] / mb:,.0f} MB after imports, "
            f"peak {big['process_peak_rss_bytes'] / mb:,.0f} MB"
            + (" (while building the world)" * (big["peak_rss_before_bytes"] >= peak_all)),
            width=0,
        )
        for name in ("value_iteration", "policy_iteration"):
            v = big[name]
            what = "peak RSS during" if v["peak_is_of_this_call"] else "process peak RSS after"
            print_row(
                f"   {what} {name}: {v['peak_rss_bytes'] / mb:,.0f} MB "
                f"(+{(v['peak_rss_bytes'] - v['rss_before_bytes']) / mb:,.0f} MB over the "
                f"{v['rss_before_bytes'] / mb:,.0f} MB before the call)",
                width=0,
            )
        print_row(
            f"   a dense S x S float64 matrix would be {big['dense_SxS_bytes'] / 1e9:,.0f} GB",
            width=0,
        )
    load_note(load, planner)

    # targets ----------------------------------------------------------------------------
    walk = lg["cached"]["random_walk"]["wall_min_s"]
    ratio = lg["ratio_dense_over_cached_random_walk"]
    samp = fit["cached"]["sample_wall_min_s"]
    if pm_s and "error" not in pm_s:
        pm_total, pm_note = pm_s["wall_s"], "pm.sample, fresh process"
    else:
        pm_total = fit["cached"]["compile_wall_s"] + samp
        pm_note = "quick: nutpie compile + sample"
    residuals = [
        r[name]["bellman_residual"]
        for r in planner["sizes"].values()
        for name in ("value_iteration", "policy_iteration")
    ]
    targets = [
        (
            "one logp+gradient evaluation (random walk, cached)",
            f"<= {TARGET_LOGP_GRAD_US:.0f} us",
            fmt_time(walk),
            walk * 1e6 <= TARGET_LOGP_GRAD_US,
        ),
        (
            f"sampling {CHAINS} x {TUNE + DRAWS} iterations (nutpie, wall min)",
            f"<= {TARGET_SAMPLING_S} s",
            fmt_time(samp),
            samp <= TARGET_SAMPLING_S,
        ),
        (
            f"incl. compilation ({pm_note})",
            f"<= {TARGET_PM_SAMPLE_S:.0f} s",
            fmt_time(pm_total),
            pm_total <= TARGET_PM_SAMPLE_S,
        ),
        (
            "cached Op vs plain dense solve (random walk)",
            f">= {TARGET_OP_VS_DENSE:.0f}x",
            fmt_ratio(ratio),
            ratio >= TARGET_OP_VS_DENSE,
        ),
        (
            "Bellman residual of VI and PI, every size",
            f"<= {CG_TOL:g}",
            f"{max(residuals, default=float('nan')):.1e}",
            max(residuals) <= CG_TOL if residuals else None,
        ),
    ]
    if big:
        peak = big["process_peak_rss_bytes"]
        targets.append(
            (
                "10^5 vertices: process peak RSS vs a dense S x S (80 GB)",
                f"< 1% = {big['dense_SxS_bytes'] / 1e9 / 100:.1f} GB",
                f"{peak / 2**20:,.0f} MB",
                peak < big["dense_SxS_bytes"] / 100,
            )
        )
    results["targets"] = [
        {"figure": f, "target": t, "value": v, "verdict": verdict(ok)} for f, t, v, ok in targets
    ]
    header("Targets (2-core machines)", "target", "value", "verdict")
    for f, t, v, ok in targets:
        print_row(f, t, v, verdict(ok))

    results["loadavg_end"] = list(os.getloadavg())
    results["elapsed_s"] = time.perf_counter() - t_start
    la = results["loadavg_end"]
    print()
    print(
        f"load avg {la[0]:.2f} {la[1]:.2f} {la[2]:.2f} at the end; "
        f"benchmark took {results['elapsed_s']:.0f} s"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2, default=float) + "\n")
        print(f"figures written to {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
