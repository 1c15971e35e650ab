"""The planner on time-expanded (timed) controller graphs: the pass over the strongly
connected components (pm_birl.planning.components) against whole-world policy iteration.

Run from the repository root (the same script measures main's code: put that tree first
on ``PYTHONPATH``; what it imported is printed)::

    python benchmarks/bench_timed_planner.py                 # every figure (minutes)
    python benchmarks/bench_timed_planner.py --only logp     # the airport model's logp+grad
    python benchmarks/bench_timed_planner.py --only miss     # the Op's cache miss, 150 vertices
    python benchmarks/bench_timed_planner.py --only crossover  # COMPONENT_MAX_FRACTION

Figures (benchmarks/README.md, "Timed planner"):

1. ``logp``: one logp+gradient of the airport trajectory model as the polite card builds it
   (``models/airport-polite.toml``: the busy airport, its navigation graph of
   ``max_vertices`` vertices, the timed graph, the expert's closed-loop demonstrations and
   ``fit_trajectory_birl``'s MAP iterations; the model of the final generated set) at a
   nearby point (a random walk of N(0, 0.05) steps in the unconstrained space, as
   successive leapfrog steps are) and at fresh N(0, 1) points, with the cache's hit rate;
2. ``miss``: the Op's planner on the timed graph of a 150-vertex airport graph (about 42
   slices): a solve from scratch (the cache off) and a cache miss (the cached policy of a
   fresh ``w``), per call;
3. ``crossover``: layered random controller graphs of 2000 states with one cyclic block of
   a growing share of the states, the component pass against whole-world policy iteration
   (the kernels, both exact): where the gain falls to 1 sets
   :data:`~pm_birl.planning.components.COMPONENT_MAX_FRACTION` (this tree only).

Each figure is the minimum and median over blocks of calls, with ``uptime``'s load
before and after (the machine is shared).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import numpy as np

WALK_SD = 0.05
CARD = Path(__file__).resolve().parents[1] / "models" / "airport-polite.toml"


def load() -> str:
    return "load " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


def fmt(seconds: float) -> str:
    if seconds < 1e-3:
        return f"{seconds * 1e6:.1f} us"
    if seconds < 1.0:
        return f"{seconds * 1e3:.2f} ms"
    return f"{seconds:.2f} s"


def time_calls(fn, points, *, repeats: int) -> dict:
    """Per-call wall time of ``fn(p)`` over ``repeats`` blocks of ``points``: min, median."""
    n = len(points) // repeats
    walls = []
    for r in range(repeats):
        block = points[r * n : (r + 1) * n]
        t0 = time.perf_counter()
        for p in block:
            fn(p)
        walls.append((time.perf_counter() - t0) / n)
    return {"min_s": min(walls), "median_s": statistics.median(walls), "calls": n * repeats}


def _has_components() -> bool:
    try:
        import pm_birl.planning.components  # noqa: F401
    except ImportError:
        return False
    return True


# --- 1: the airport model's logp + gradient --------------------------------------------------
def airport_model(card: Path, *, max_vertices: int | None = None):
    """The timed graph and the trajectory model of the card's first behaviour, as
    ``run_airport_experiment`` builds them (up to the posterior draws)."""
    from pm_birl.experiments.airport import AIRPORT_BEHAVIOURS, _prior
    from pm_birl.experiments.behaviours import airport_scene, airport_weights
    from pm_birl.experiments.cards import load_card
    from pm_birl.experiments.closed_loop import closed_loop_demonstrations
    from pm_birl.fitting.trajectory import fit_trajectory_birl
    from pm_birl.worlds.navigation.builder import build_navigation_graph
    from pm_birl.worlds.navigation.timed import build_timed_graph

    exp = load_card(card)
    if max_vertices is not None:
        exp = exp.model_copy(update={"max_vertices": max_vertices})
    s_scene, s_graph, _, *s_behaviours = np.random.SeedSequence(exp.seed).spawn(
        3 + len(AIRPORT_BEHAVIOURS)
    )
    scene = airport_scene(rng=np.random.default_rng(s_scene), **exp.scene_kwargs())
    nav = build_navigation_graph(
        scene, rng=np.random.default_rng(s_graph), progressbar=False, **exp.graph_kwargs()
    )
    timed = build_timed_graph(nav, slice=exp.slice, n_slices=exp.n_slices)
    b = exp.behaviours[0]
    names = tuple(timed.world.feature_names)
    w_true = airport_weights(b, names, time_cost=exp.time_cost)
    s_demo, s_fit, _, _ = s_behaviours[AIRPORT_BEHAVIOURS.index(b)].spawn(4)
    demos = closed_loop_demonstrations(
        timed, w_true, exp.n_demonstrations, rng=np.random.default_rng(s_demo),
        rationality=exp.expert_beta, max_time=exp.max_time,
    )  # fmt: skip
    fit = fit_trajectory_birl(
        timed.world, demos, prior=_prior(exp, len(names)),
        random_seed=np.random.default_rng(s_fit), progressbar=False, **exp.fit_kwargs(),
    )  # fmt: skip
    return exp, timed, fit


def bench_logp(card: Path, *, quick: bool) -> dict:
    import pytensor

    from pm_birl.ops.policy_cache import cache_stats, clear_cache

    t0 = time.perf_counter()
    exp, timed, fit = airport_model(card)
    build_s = time.perf_counter() - t0
    model = fit.model
    logp = model.logp()
    grads = pytensor.grad(logp, model.value_vars)
    f = pytensor.function(model.value_vars, [logp, *grads], trust_input=True)
    K = timed.world.n_features
    reps, n = (3, 100) if quick else (5, 300)
    rng = np.random.default_rng(3)
    value = model.rvs_to_values[model["w"]]
    start = np.asarray(model.initial_point()[value.name], dtype=np.float64)
    walk = list(start + np.cumsum(rng.normal(scale=WALK_SD, size=(reps * n, K)), axis=0))
    fresh = list(rng.normal(size=(max(reps, 3) * max(n // 10, 10), K)))
    for p in walk[:20]:
        f(p)
    out = {
        "behaviour": exp.behaviours[0],
        "timed_states": int(timed.world.n_states),
        "vertices": int(timed.n_vertices),
        "slices": int(timed.n_slices),
        "actions": int(timed.world.n_actions),
        "features": int(K),
        "build_s": build_s,
    }
    for name, points in (("nearby", walk), ("fresh", fresh)):
        clear_cache()
        r = time_calls(f, points, repeats=reps)
        st = cache_stats()
        r["hit_rate"] = st["hits"] / max(1, st["hits"] + st["misses"])
        out[name] = r
    return out


# --- 2: the Op's cache miss on a 150-vertex timed graph ------------------------------------
def bench_miss(card: Path, *, quick: bool) -> dict:
    from pm_birl.experiments.airport import AIRPORT_BEHAVIOURS  # noqa: F401  (card's module)
    from pm_birl.experiments.behaviours import airport_scene
    from pm_birl.experiments.cards import load_card
    from pm_birl.ops import policy_cache
    from pm_birl.worlds.navigation.builder import build_navigation_graph
    from pm_birl.worlds.navigation.timed import build_timed_graph

    exp = load_card(card).model_copy(update={"max_vertices": 150})
    s_scene, s_graph, *_ = np.random.SeedSequence(exp.seed).spawn(3)
    scene = airport_scene(rng=np.random.default_rng(s_scene), **exp.scene_kwargs())
    kw = exp.graph_kwargs()
    kw["n_initial"] = max(kw["n_initial"], 150)
    nav = build_navigation_graph(
        scene, rng=np.random.default_rng(s_graph), progressbar=False, **kw
    )
    timed = build_timed_graph(nav, slice=exp.slice, n_slices=exp.n_slices)
    m = timed.mdp.arrays
    K = timed.world.n_features
    rng = np.random.default_rng(4)
    W = list(-np.abs(rng.normal(size=(60 if quick else 200, K))))
    key = policy_cache.key()
    uncached = lambda w: policy_cache.solve(key, False, m, w, 256, 1e-12)  # noqa: E731
    cached = lambda w: policy_cache.solve(key, True, m, w, 256, 1e-12)  # noqa: E731
    for w in W[:3]:
        uncached(w)
        cached(w)
    out = {
        "timed_states": int(timed.world.n_states),
        "vertices": int(timed.n_vertices),
        "slices": int(timed.n_slices),
        "actions": int(timed.world.n_actions),
        "features": int(K),
        "nnz": int(m.indices.shape[0]),
    }
    reps = 3
    out["solve_uncached"] = time_calls(uncached, W, repeats=reps)
    policy_cache.clear_cache()
    out["cache_miss"] = time_calls(cached, W, repeats=reps)
    st = policy_cache.cache_stats()
    out["cache_miss"]["hit_rate"] = st["hits"] / max(1, st["hits"] + st["misses"])
    out["cache_hit"] = time_calls(cached, [W[-1]] * (3 * len(W)), repeats=reps)
    if _has_components():
        from pm_birl.planning import components

        out["condensation"] = time_calls(lambda _: components.condensation(m), W, repeats=reps)
    return out


# --- 3: the crossover of the cost rule -------------------------------------------------------
def block_world(S: int, fraction: float, *, rng, A: int = 6, K: int = 4, discount: float = 0.95):
    """``S`` states: the last ``round(fraction * S)`` a strongly connected block (random
    successors within it), the others a layered DAG of width 40 into later states."""
    from pm_birl.mdp import CompiledMDP

    rng = np.random.default_rng(rng)
    nb = max(2, int(round(fraction * S)))
    first = S - nb
    W = 40
    terminal = np.zeros(S, dtype=bool)
    terminal[S - 1] = True
    mask = np.zeros((S, A), dtype=bool)
    indptr, indices, probs = [0], [], []
    for s in range(S):
        keep = rng.random(A) < 0.7
        keep[rng.integers(A)] = True
        mask[s] = keep & ~terminal[s]
        for a in range(A):
            if mask[s, a]:
                if s >= first:  # the block: a ring (strongly connected) plus random chords
                    ring = first + (s - first + 1) % nb
                    other = int(rng.integers(first, S))
                    nxt = np.unique([ring, other])
                else:
                    lo = (s // W + 1) * W
                    nxt = np.unique(rng.integers(min(lo, S - 1), min(S, lo + 3 * W), size=2))
                indices.extend(nxt.tolist())
                probs.extend(rng.dirichlet(np.ones(len(nxt))).tolist())
            indptr.append(len(indices))
    features = np.where(mask[..., None], rng.normal(size=(S, A, K)), 0.0)
    return CompiledMDP(
        indptr=np.array(indptr, dtype=np.int64), indices=np.array(indices, dtype=np.int64),
        probs=np.array(probs), features=features, discount=discount, action_mask=mask,
        terminal=terminal,
    )  # fmt: skip


def bench_crossover(*, quick: bool) -> list[dict]:
    from pm_birl.planning import components, kernels

    st = kernels.SolverSettings(256, 1e-12, 1_000_000, 100_000)
    rows = []
    for fraction in (0.02, 0.1, 0.25, 0.4, 0.5, 0.6, 0.75, 0.9, 0.99):
        mdp = block_world(2000, fraction, rng=5)
        m = mdp.arrays
        cond = components.condensation(m)
        W = list(np.random.default_rng(6).normal(size=(6 if quick else 12, mdp.n_features)))

        def whole(w, m=m):  # from the myopic policy, as the Op's solve of a new world
            return kernels.policy_iteration(m, w, kernels.greedy(m, m.features @ w), st)

        def scc(w, m=m):  # the condensation included: what a solve of a new world costs
            return components.solve_components(m, w, components.condensation(m), st)

        whole(W[0])
        scc(W[0])
        tw = time_calls(whole, W, repeats=3)
        ts = time_calls(scc, W, repeats=3)
        largest = int(np.diff(cond[2]).max())
        rows.append(
            {
                "fraction": fraction,
                "largest_share": largest / mdp.n_states,
                "whole_s": tw["min_s"],
                "components_s": ts["min_s"],
                "gain": tw["min_s"] / ts["min_s"],
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--only", choices=("logp", "miss", "crossover"), action="append")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--card", type=Path, default=CARD)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    only = set(args.only or ("logp", "miss", "crossover"))
    import pm_birl

    tree = str(Path(pm_birl.__file__).resolve().parents[1])
    print(f"pm_birl from {tree}; component pass: {'yes' if _has_components() else 'no'}")
    res: dict = {"tree": tree, "components": _has_components()}
    if "logp" in only:
        before = load()
        r = bench_logp(args.card, quick=args.quick)
        r["load"] = [before, load()]
        res["logp"] = r
        print(
            f"airport trajectory model ({r['behaviour']}, {r['vertices']} vertices x "
            f"{r['slices']} slices = {r['timed_states']} states, A {r['actions']}, K "
            f"{r['features']}), one logp+gradient [{before} / {load()}]"
        )
        for name in ("nearby", "fresh"):
            x = r[name]
            print(
                f"  {name:<7} min {fmt(x['min_s']):>10}  median {fmt(x['median_s']):>10}  "
                f"hit rate {x['hit_rate']:.2f}  ({x['calls']} calls)"
            )
    if "miss" in only:
        before = load()
        r = bench_miss(args.card, quick=args.quick)
        r["load"] = [before, load()]
        res["miss"] = r
        print(
            f"Op planner on a timed graph of {r['vertices']} vertices x {r['slices']} slices = "
            f"{r['timed_states']} states (A {r['actions']}, K {r['features']}, nnz {r['nnz']}) "
            f"[{before} / {load()}]"
        )
        for name in ("solve_uncached", "cache_miss", "cache_hit", "condensation"):
            if name in r:
                x = r[name]
                print(f"  {name:<15} min {fmt(x['min_s']):>10}  median {fmt(x['median_s']):>10}")
    if "crossover" in only and _has_components():
        before = load()
        rows = bench_crossover(quick=args.quick)
        res["crossover"] = {"rows": rows, "load": [before, load()]}
        print(f"component pass vs whole-world policy iteration, 2000 states [{before} / {load()}]")
        print(f"  {'block share':>11} {'whole':>10} {'components':>11} {'gain':>6}")
        for row in rows:
            print(
                f"  {row['largest_share']:>11.2f} {fmt(row['whole_s']):>10} "
                f"{fmt(row['components_s']):>11} {row['gain']:>5.2f}x"
            )
    if args.json:
        args.json.write_text(json.dumps(res, indent=2, default=float))


if __name__ == "__main__":
    main()
