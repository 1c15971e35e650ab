"""How the planner, one logp+gradient and a NUTS fit scale with the world (issue 12).

Sections (each world in a fresh process, so that its peak memory is its own):

1. **Solvers.** On grids and random controller graphs, one evaluation of the optimal policy
   by the envelope's direct solve and by Gauss-Seidel (cold from zeros, and warm from the
   solution of a nearby policy), their CPU time per predicted multiply-add (the measurement
   behind ``pm_birl.planning.evaluation.GS_COST_RATIO``), which the cost model picks and
   which was faster; and, at discount 0.999 on a 40x40 grid, the Op's cache miss against
   value iteration.
2. **logp+gradient.** The Boltzmann model's compiled logp and gradient at nearby points (a
   random walk with N(0, 0.05^2) steps) and at fresh N(0, 1) points, against the number of
   states (grids 8x8 to 64x64, random controller graphs of 10^3 to 10^5 vertices as
   ``bench_planner.py`` builds them, 8 features) and of features (2 to 32 on the 32x32
   grid), with the peak RSS of the process.
3. **NUTS fits.** ``pm_birl.fit(model, draws=500, tune=500)`` (4 chains, compile included) on
   grids of 8x8 to 32x32 with 8 features.

Wall time and CPU time (``time.thread_time`` for the calls, ``time.process_time`` for the
fits, which run threads) are both reported, with the load average: the machine is shared.
A log-log figure of the costs with their fitted exponents is written to
``benchmarks/scaling.png`` (``--png``). ``--quick`` runs fewer and smaller worlds.

    python benchmarks/bench_scaling.py [--quick] [--json out.json] [--png path]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_PNG = ROOT / "benchmarks" / "scaling.png"
W_SEED, DEMO_RNG, POINT_SEED = 0, 1, 2
WALK_SD = 0.05
CG_ACTIONS, CG_WINDOW, DISCOUNT = 10, 50, 0.95
TARGETS = {
    "logp_nearby_1e4_s": 0.020,
    "logp_fresh_1e4_s": 0.300,
    "fit_32x32_s": 60.0,
    "miss_vs_vi_0999": 2.0,
}


# --- worlds ----------------------------------------------------------------------------------


def grid(size: int, K: int, discount: float = DISCOUNT):
    import pm_birl

    return pm_birl.GridWorld(size=size, n_features=K, slip=0.1, discount=discount, seed=0)


def controller_graph(S: int, K: int, *, seed: int = 0):
    """``bench_planner.random_controller_graph`` with ``K`` features: ``S`` vertices, 10
    controllers each to a random vertex within 50 indices (wrapping), reached with
    probability ``U(0.7, 1)``, else staying put."""
    import scipy.sparse as sp

    import pm_birl

    rng = np.random.default_rng(seed)
    A = CG_ACTIONS
    window = min(CG_WINDOW, max(1, (S - 1) // 2))
    src = np.repeat(np.arange(S, dtype=np.int64), A)
    offset = rng.integers(1, window + 1, size=S * A) * rng.choice([-1, 1], size=S * A)
    target = (src + offset) % S
    p = rng.uniform(0.7, 1.0, size=S * A)
    rows = np.concatenate([np.arange(S * A), np.arange(S * A)])
    P = sp.csr_array(
        (np.concatenate([p, 1.0 - p]), (rows, np.concatenate([target, src]))), shape=(S * A, S)
    )
    return pm_birl.ControllerGraph.from_arrays(P, rng.normal(size=(S, A, K)), discount=DISCOUNT)


def make_world(kind: str, n: int, K: int, discount: float = DISCOUNT):
    return grid(n, K, discount) if kind == "grid" else controller_graph(n, K)


def label(kind: str, n: int) -> str:
    return f"grid {n}x{n}" if kind == "grid" else f"graph 10^{np.log10(n):.1f}".replace(".0", "")


# --- measurement helpers ---------------------------------------------------------------------


def peak_rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def timed(fn, *args):
    t0, c0 = time.perf_counter(), time.thread_time()
    out = fn(*args)
    return out, time.perf_counter() - t0, time.thread_time() - c0


def call_costs(fn, points, budget_s: float) -> dict:
    """Per-call wall and CPU (median) over as many ``points`` as fit in ``budget_s``."""
    from pm_birl.ops import cache_stats

    before = cache_stats()
    walls, cpus = [], []
    start = time.perf_counter()
    for x in points:
        _, wall, cpu = timed(fn, x)
        walls.append(wall)
        cpus.append(cpu)
        if time.perf_counter() - start > budget_s and len(walls) >= 5:
            break
    after = cache_stats()
    hits = after["hits"] - before["hits"]
    misses = after["misses"] - before["misses"]
    return {
        "calls": len(walls),
        "wall_s": float(np.median(walls)),
        "wall_min_s": float(np.min(walls)),
        "cpu_s": float(np.median(cpus)),
        "hit_rate": hits / max(1, hits + misses),
        "steps_per_miss": (after["policy_steps"] - before["policy_steps"]) / max(1, misses),
    }


# --- children --------------------------------------------------------------------------------


def child_solvers(kind: str, n: int, K: int, discount: float, reps: int) -> dict:
    from pm_birl import planning
    from pm_birl.planning import evaluation as ev
    from pm_birl.planning import kernels

    world = make_world(kind, n, K, discount)
    mdp = world.mdp
    m = mdp.arrays
    rng = np.random.default_rng(W_SEED)
    w = rng.normal(size=K)
    pi = planning.policy_iteration(mdp, w, dense_max_states=1, solver="direct").policy
    w2 = w + rng.normal(scale=WALK_SD, size=K)
    pi2 = planning.policy_iteration(mdp, w2, policy=pi, dense_max_states=1, solver="direct")
    X2 = kernels.state_values(m, pi2.policy, pi2.psi)
    rhs, tol = mdp.features, 1e-12
    st = kernels.SolverSettings(1, tol, 1_000_000, 10_000)
    first, top, lo_ptr, up_ptr = ev.envelope(m, pi)
    entries = int(lo_ptr[-1] + up_ptr[-1])
    direct_work = float(ev.envelope_work(first, top) + 2.0 * entries * K + mdp.n_states)
    gs_work = float(ev.gauss_seidel_work(m, pi, rhs, tol))
    out = {
        "kind": kind, "n": n, "S": mdp.n_states, "K": K, "discount": discount,
        "nnz": int(mdp.indices.size), "envelope_entries": entries,
        "direct_work": direct_work, "gs_work_predicted": gs_work,
        "choice": {0: "auto", 1: "direct", 2: "gauss_seidel", 3: "dense"}[
            int(ev.choose_solver(m, pi, rhs, st))
        ],
        "policy_changes_nearby": int((pi != pi2.policy).sum()),
    }  # fmt: skip
    ev.evaluate_envelope(m, pi, rhs)  # compile / load outside the timing
    ev.evaluate_iterative(m, pi, rhs, tol, 10, np.zeros((mdp.n_states, K)))
    runs = {"direct": [], "gs_cold": [], "gs_warm": []}
    X = None
    for _ in range(reps):
        X, _, c = timed(ev.evaluate_envelope, m, pi, rhs)
        runs["direct"].append(c)
        if entries > ev.ENVELOPE_MAX_ENTRIES:
            runs["direct"][-1] = float("nan")
        (Xg, sweeps), _, c = timed(
            ev.evaluate_iterative, m, pi, rhs, tol, 1_000_000, np.zeros((mdp.n_states, K))
        )
        runs["gs_cold"].append(c)
        (Xw, sweeps_w), _, c = timed(ev.evaluate_iterative, m, pi, rhs, tol, 1_000_000, X2)
        runs["gs_warm"].append(c)
    out.update({f"{k}_cpu_s": float(np.min(v)) for k, v in runs.items()})
    out["gs_cold_sweeps"], out["gs_warm_sweeps"] = int(sweeps), int(sweeps_w)
    out["residual_direct"] = float(ev.policy_residual(m, pi, rhs, X))
    out["residual_gs"] = float(ev.policy_residual(m, pi, rhs, Xg))
    out["max_diff_gs_direct"] = float(np.max(np.abs(Xg - X)))
    out["s_per_madd_direct"] = out["direct_cpu_s"] / direct_work
    out["s_per_madd_gs"] = out["gs_cold_cpu_s"] / gs_work
    out["faster"] = "direct" if out["direct_cpu_s"] < out["gs_cold_cpu_s"] else "gauss_seidel"
    return out


def child_miss_vs_vi(size: int, K: int, discount: float) -> dict:
    """The compiled Op's cache miss (cold cache; then warm from a far point) against VI."""
    import pytensor
    import pytensor.tensor as pt

    from pm_birl import planning
    from pm_birl.ops import clear_cache, optimal_q

    world = grid(size, K, discount)
    rng = np.random.default_rng(W_SEED)
    w = rng.normal(size=K)
    _, vi_wall, vi_cpu = timed(lambda: planning.value_iteration(world, w, tol=1e-10))
    vi = planning.value_iteration(world, w, tol=1e-10)
    wv = pt.dvector("w")
    fn = pytensor.function([wv], optimal_q(wv, world), trust_input=True)
    fn(rng.normal(size=K))
    clear_cache()
    Q, cold_wall, cold_cpu = timed(fn, w)
    fn(rng.normal(size=K))  # the cache now holds a far point's policy
    _, warm_wall, warm_cpu = timed(fn, w)
    Qm = np.where(world.mdp.action_mask, Q, -np.inf)
    return {
        "size": size, "K": K, "discount": discount,
        "vi_cpu_s": vi_cpu, "vi_wall_s": vi_wall, "vi_sweeps": vi.n_iter,
        "miss_cold_cpu_s": cold_cpu, "miss_cold_wall_s": cold_wall,
        "miss_warm_cpu_s": warm_cpu, "miss_warm_wall_s": warm_wall,
        "same_policy_as_vi": bool(np.array_equal(np.argmax(Qm, axis=1), vi.policy)),
        "max_abs_q_diff_vs_vi": float(np.max(np.abs(Q - np.where(np.isfinite(vi.Q), vi.Q, 0)))),
    }  # fmt: skip


def _model(world, K: int):
    import pm_birl

    w_true = np.random.default_rng(W_SEED).normal(size=K)
    demos = pm_birl.demonstrate(world, w_true, coverage=0.5, rng=DEMO_RNG)
    return pm_birl.boltzmann_model(world, demos, beta=5.0), len(demos)


def child_logp(kind: str, n: int, K: int, budget_s: float) -> dict:
    import pytensor

    rss0 = peak_rss_mb()
    world = make_world(kind, n, K)
    model, n_demos = _model(world, K)
    logp = model.logp()
    t0 = time.perf_counter()
    fn = pytensor.function(
        model.value_vars, [logp, *pytensor.grad(logp, model.value_vars)], trust_input=True
    )
    compile_s = time.perf_counter() - t0
    rng = np.random.default_rng(POINT_SEED)
    start = rng.normal(size=K)
    fn(start)  # first call (a cold cache) outside the measurements
    steps = rng.normal(scale=WALK_SD, size=(2000, K))
    walk = list(np.ascontiguousarray(start + np.cumsum(steps, axis=0)))
    fresh = list(np.ascontiguousarray(rng.normal(size=(2000, K))))
    return {
        "kind": kind, "n": n, "S": world.mdp.n_states, "K": K, "demos": n_demos,
        "compile_s": compile_s,
        "nearby": call_costs(fn, walk, budget_s),
        "fresh": call_costs(fn, fresh, budget_s),
        "rss_after_imports_mb": rss0, "peak_rss_mb": peak_rss_mb(), "load": load(),
    }  # fmt: skip


def child_fit(size: int, K: int) -> dict:
    import pm_birl

    world = grid(size, K)
    model, _ = _model(world, K)
    t0, c0 = time.perf_counter(), time.process_time()
    res = pm_birl.fit(model, draws=500, tune=500, random_seed=1)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    post = res.posterior if hasattr(res, "posterior") else None
    out = {"size": size, "S": size * size, "K": K, "wall_s": wall, "cpu_s": cpu}
    try:
        import arviz as az

        ess = az.ess(post if post is not None else res.idata)
        out["min_bulk_ess"] = float(min(float(v.min()) for v in ess.data_vars.values()))
    except Exception as exc:  # noqa: BLE001 - the ESS is a courtesy figure
        out["min_bulk_ess"] = None
        out["ess_error"] = type(exc).__name__
    out["peak_rss_mb"], out["load"] = peak_rss_mb(), load()
    return out


CHILDREN = {
    "solvers": child_solvers,
    "miss": child_miss_vs_vi,
    "logp": child_logp,
    "fit": child_fit,
}


def run_child(name: str, *args, timeout: float = 600) -> dict:
    cmd = [sys.executable, __file__, "--child", json.dumps([name, list(args)])]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    if proc.returncode != 0:
        tail = proc.stderr.strip().splitlines()[-5:]
        return {"error": " | ".join(tail), "args": list(args)}
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["process_s"] = time.perf_counter() - t0
    return out


# --- fitting exponents and the figure -------------------------------------------------------


def exponent(x, y) -> float | None:
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    if ok.sum() < 2:
        return None
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


def figure(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    ax = axes[0]
    styles = {"grid": "o", "graph": "s"}
    for kind in ("grid", "graph"):
        rows = [r for r in results["logp_states"] if r.get("kind") == kind and "error" not in r]
        if not rows:
            continue
        S = [r["S"] for r in rows]
        for where, ls in (("nearby", "-"), ("fresh", "--")):
            y = [r[where]["cpu_s"] for r in rows]
            b = exponent(S, y)
            ax.plot(
                S,
                y,
                ls,
                marker=styles[kind],
                label=f"{kind}, {where} point (slope {b:.2f})" if b else kind,
            )
    fits = [r for r in results.get("fits", []) if "error" not in r]
    if fits:
        S = [r["S"] for r in fits]
        y = [r["cpu_s"] for r in fits]
        b = exponent(S, y)
        ax.plot(
            S,
            y,
            ":",
            marker="^",
            color="k",
            label=f"NUTS fit 4x(500+500), CPU s (slope {b:.2f})" if b else "fit",
        )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("states S")
    ax.set_ylabel("CPU seconds per logp+gradient (per fit for ^)")
    ax.set_title("cost against the number of states (K = 8)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax = axes[1]
    rows = [r for r in results["logp_features"] if "error" not in r]
    if rows:
        Ks = [r["K"] for r in rows]
        for where, ls in (("nearby", "-"), ("fresh", "--")):
            y = [r[where]["cpu_s"] for r in rows]
            b = exponent(Ks, y)
            ax.plot(Ks, y, ls, marker="o", label=f"{where} point (slope {b:.2f})" if b else where)
        ax.set_title(f"cost against the features (grid {rows[0]['n']}x{rows[0]['n']})")
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("features K")
    ax.set_ylabel("CPU seconds per logp+gradient")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.suptitle(f"pm_birl scaling (load average {results['load_start'][0]} at start, 2 cores)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --- report ----------------------------------------------------------------------------------


def ms(x) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{1e3 * x:9.2f} ms"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer, smaller worlds (~4 min)")
    ap.add_argument("--json", type=Path, help="write every figure as JSON")
    ap.add_argument("--png", type=Path, default=DEFAULT_PNG, help="the log-log figure")
    ap.add_argument("--only", choices=["solvers", "logp", "fit"], action="append")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        name, a = json.loads(args.child)
        print(json.dumps(CHILDREN[name](*a)))
        return 0
    quick = args.quick
    parts = set(args.only or ["solvers", "logp", "fit"])
    t_start = time.perf_counter()
    res: dict = {"quick": quick, "load_start": load(), "logp_states": [], "logp_features": []}
    print(
        f"pm_birl scaling benchmark ({'quick' if quick else 'full'}), "
        f"{time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} CPUs, "
        f"load average {res['load_start']}"
    )

    if "solvers" in parts:
        print("\n[1] One evaluation of the optimal policy (K=8, tol=1e-12), CPU time (min)")
        print(
            f"  {'world':<22}{'S':>8}{'envelope':>10}{'direct':>13}{'GS cold':>13}"
            f"{'GS warm':>13}{'sweeps':>13}{'us/Mmadd d/gs':>16}"
            f"{'choice':>14}{'faster':>14}"
        )
        cases = [("grid", n, 0.95) for n in ((16, 32, 64) if quick else (16, 32, 48, 64))]
        cases += [
            ("graph", S, 0.95) for S in ((1000, 10_000) if quick else (1000, 10_000, 100_000))
        ]
        cases += [("grid", 40, 0.999)]
        res["solvers"] = []
        for kind, n, disc in cases:
            r = run_child("solvers", kind, n, 8, disc, 2 if quick else 3)
            res["solvers"].append(r)
            if "error" in r:
                print(f"  {label(kind, n):<22} error: {r['error']}")
                continue
            print(
                f"  {label(kind, n) + f' g={disc}':<22}{r['S']:>8}{r['envelope_entries']:>10}"
                f"{ms(r['direct_cpu_s']):>13}{ms(r['gs_cold_cpu_s']):>13}{ms(r['gs_warm_cpu_s']):>13}"
                f"{r['gs_cold_sweeps']:>7}/{r['gs_warm_sweeps']:<5}"
                f"{1e12 * r['s_per_madd_direct']:>8.0f}/{1e12 * r['s_per_madd_gs']:<7.0f}"
                f"{r['choice']:>14}{r['faster']:>14}"
            )
        ok = [r for r in res["solvers"] if "error" not in r and np.isfinite(r["direct_cpu_s"])]
        ratios = [r["s_per_madd_gs"] / r["s_per_madd_direct"] for r in ok]
        res["gs_cost_ratio_measured"] = float(np.median(ratios)) if ratios else None
        agree = sum(r["choice"] == r["faster"] for r in ok)
        print(
            f"  GS / direct CPU per predicted multiply-add: median "
            f"{res['gs_cost_ratio_measured']:.2f} "
            f"(range {min(ratios):.2f}-{max(ratios):.2f});"
            f" the cost model picked the faster solver in {agree} of {len(ok)}"
        )
        worst = max(max(r["residual_direct"], r["residual_gs"]) for r in ok)
        print(f"  largest residual of either evaluation: {worst:.1e}")
        r = run_child("miss", 40, 8, 0.999)
        res["miss_vs_vi"] = r
        if "error" in r:
            print(f"  40x40 at 0.999: error {r['error']}")
        else:
            print(
                f"  40x40 grid, discount 0.999, K=8: value iteration {ms(r['vi_cpu_s'])} CPU "
                f"({r['vi_sweeps']} sweeps); the Op's cache miss {ms(r['miss_cold_cpu_s'])} "
                f"(cold cache), {ms(r['miss_warm_cpu_s'])} (from a far point's policy): "
                f"{r['miss_cold_cpu_s'] / r['vi_cpu_s']:.2f}x and "
                f"{r['miss_warm_cpu_s'] / r['vi_cpu_s']:.2f}x VI; same greedy policy as VI: "
                f"{r['same_policy_as_vi']} "
                f"(max |dQ| {r['max_abs_q_diff_vs_vi']:.1e})"
            )
        print(f"  load average {load()}")

    if "logp" in parts:
        budget = 1.5 if quick else 3.0
        print("\n[2] One logp+gradient of the Boltzmann model (beta 5, coverage 0.5), per call")
        print(
            f"  {'world':<16}{'S':>8}{'K':>4}{'nearby wall':>14}{'CPU':>13}{'hits':>7}"
            f"{'fresh wall':>14}{'CPU':>13}{'steps/miss':>11}"
            f"{'peak RSS':>10}{'compile':>9}"
        )
        states = [("grid", n) for n in ((8, 16, 32) if quick else (8, 16, 32, 48, 64))]
        states += [("graph", S) for S in ((1000, 10_000) if quick else (1000, 10_000, 100_000))]
        feats = (2, 8, 32) if quick else (2, 4, 8, 16, 32)
        jobs = [("logp_states", kind, n, 8) for kind, n in states]
        jobs += [("logp_features", "grid", 32, K) for K in feats if K != 8]
        for key, kind, n, K in jobs:
            r = run_child("logp", kind, n, K, budget)
            res[key].append(r)
            if "error" in r:
                print(f"  {label(kind, n):<16} K={K}: error {r['error']}")
                continue
            a, b = r["nearby"], r["fresh"]
            print(
                f"  {label(kind, n):<16}{r['S']:>8}{K:>4}"
                f"{ms(a['wall_s']):>14}{ms(a['cpu_s']):>13}"
                f"{a['hit_rate']:>6.0%} {ms(b['wall_s']):>13}{ms(b['cpu_s']):>13}"
                f"{b['steps_per_miss']:>11.2f}{r['peak_rss_mb']:>7.0f} MB"
                f"{r['compile_s']:>8.1f}s"
            )
        k8 = [r for r in res["logp_states"] if r.get("kind") == "grid" and r.get("n") == 32]
        res["logp_features"] = sorted(res["logp_features"] + k8, key=lambda r: r.get("K", 0))
        for kind in ("grid", "graph"):
            rows = [r for r in res["logp_states"] if r.get("kind") == kind and "error" not in r]
            for where in ("nearby", "fresh"):
                b = exponent([r["S"] for r in rows], [r[where]["cpu_s"] for r in rows])
                res[f"exponent_{kind}_{where}"] = b
        rows = [r for r in res["logp_features"] if "error" not in r]
        for where in ("nearby", "fresh"):
            res[f"exponent_K_{where}"] = exponent(
                [r["K"] for r in rows], [r[where]["cpu_s"] for r in rows]
            )
        print(
            "  fitted exponents of CPU per call (cost ~ S^b, ~ K^b): "
            + ", ".join(
                f"{k.removeprefix('exponent_')} {v:.2f}"
                for k, v in res.items()
                if k.startswith("exponent_") and v is not None
            )
        )
        print(f"  load average {load()}")

    res["fits"] = []
    if "fit" in parts:
        print(
            "\n[3] NUTS fit, pm_birl.fit(model, draws=500, tune=500): 4 chains, compile included"
        )
        for size in (8, 16) if quick else (8, 16, 32):
            r = run_child("fit", size, 8, timeout=900)
            res["fits"].append(r)
            if "error" in r:
                print(f"  grid {size}x{size}: error {r['error']}")
                continue
            print(
                f"  grid {size}x{size} (S={r['S']}, K=8): wall {r['wall_s']:7.1f} s, "
                f"CPU {r['cpu_s']:7.1f} s, min bulk ESS {r['min_bulk_ess'] or float('nan'):.0f}, "
                f"peak RSS {r['peak_rss_mb']:.0f} MB, load {r['load']}"
            )
        fits = [r for r in res["fits"] if "error" not in r]
        res["exponent_fit"] = exponent([r["S"] for r in fits], [r["cpu_s"] for r in fits])
        if res["exponent_fit"] is not None:
            print(f"  fitted exponent of the fit's CPU time: S^{res['exponent_fit']:.2f}")

    print("\nTargets (reported, not asserted)")
    rows = {(r.get("kind"), r.get("n")): r for r in res["logp_states"] if "error" not in r}
    g4 = rows.get(("graph", 10_000))
    if g4:
        for where, key in (("nearby", "logp_nearby_1e4_s"), ("fresh", "logp_fresh_1e4_s")):
            v = g4[where]["wall_s"]
            print(
                f"  10^4 graph, K=8, logp+grad at a {where} point: {ms(v)} wall, "
                f"{ms(g4[where]['cpu_s'])} CPU "
                f"(target <= {ms(TARGETS[key]).strip()})"
            )
    mv = res.get("miss_vs_vi")
    if mv and "error" not in mv:
        print(
            f"  40x40 at 0.999: cache miss / VI = {mv['miss_cold_cpu_s'] / mv['vi_cpu_s']:.2f} "
            f"(target <= {TARGETS['miss_vs_vi_0999']})"
        )
    f32 = [r for r in res["fits"] if r.get("size") == 32 and "error" not in r]
    if f32:
        print(
            f"  NUTS fit 32x32, K=8: {f32[0]['wall_s']:.1f} s wall "
            f"(target <= {TARGETS['fit_32x32_s']:.0f} s)"
        )
    res["load_end"] = load()
    res["elapsed_s"] = time.perf_counter() - t_start
    print(f"\nload average {res['load_end']} at the end; benchmark took {res['elapsed_s']:.0f} s")
    if res["logp_states"]:
        figure(res, args.png)
        print(f"figure written to {args.png}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))
        print(f"figures written to {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
