"""Benchmarks of navigation controller graphs: build time and size, edge simulation, planner.

Run from the repository root::

    python benchmarks/bench_navigation.py            # 3 presets x 3 seeds (a few minutes)
    python benchmarks/bench_navigation.py --quick    # lobby only, one seed

For each preset scene (``lobby``, ``corridor``, ``airport``, ``rng=seed``) the default
:func:`pm_birl.worlds.navigation.builder.build_navigation_graph` (``rng=seed``) is timed
once in this process, and the result is summarised: vertices ``S``, action slots ``A``,
controllers (edges), controllers simulated, mean success probability. The planner is
timed on the built graph (reward ``-time``, ``pm_birl.planning.optimal_q``, minimum and
median of repeated calls after a warm-up). Also timed: ``POSQController.evaluate_edges``
on 1000 random edges of 0.3-1.8 m with 20 noisy rollouts each, in the static lobby.

Times are absolute wall-clock seconds on this machine (it may be shared: the minimum is
the best estimate of the cost).
"""

from __future__ import annotations

import argparse
import logging
import platform
import statistics
import time

import numpy as np

from pm_birl.planning import optimal_policy, optimal_q
from pm_birl.worlds.navigation.builder import build_navigation_graph
from pm_birl.worlds.navigation.controllers import POSQController
from pm_birl.worlds.navigation.presets import airport, corridor, lobby, street

PRESETS = {"lobby": lobby, "corridor": corridor, "airport": airport, "street": street}


def _repeat(fn, n: int) -> tuple[float, float]:
    fn()  # warm-up (numba compilation, caches)
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), statistics.median(times)


def bench_edges(n_edges: int = 1000) -> None:
    scene = lobby(rng=0)
    c = POSQController()
    rng = np.random.default_rng(0)
    xy = scene.sample_free(n_edges, rng=rng)
    d = rng.uniform(0.3, 1.8, n_edges)
    ang = rng.uniform(-np.pi, np.pi, n_edges)
    starts = np.column_stack([xy, rng.uniform(-np.pi, np.pi, n_edges)])
    targets = np.column_stack([xy[:, 0] + d * np.cos(ang), xy[:, 1] + d * np.sin(ang), ang])
    t0 = time.perf_counter()
    ev = c.evaluate_edges(scene, starts, targets, rng=1)
    dt = time.perf_counter() - t0
    runs = n_edges * (1 + c.n_rollouts)
    print(
        f"evaluate_edges: {n_edges} edges x (1 + {c.n_rollouts}) runs = {runs} runs in "
        f"{dt:.2f} s ({1e6 * dt / runs:.1f} us per run); {ev.success.sum()} nominal successes"
    )


def bench_build(name: str, seed: int, repeats: int) -> dict:
    scene = PRESETS[name](rng=seed)
    t0 = time.perf_counter()
    nav = build_navigation_graph(scene, rng=seed)
    build = time.perf_counter() - t0
    w = np.zeros(len(nav.feature_names))
    w[nav.feature_names.index("time")] = -1.0
    best, med = _repeat(lambda: optimal_q(nav, w), repeats)
    verts, acts = nav.vertex_path(optimal_policy(nav, w))
    probs = [d["probability"] for _, _, d in nav.graph.edges(data=True)]
    row = {
        "scene": name,
        "seed": seed,
        "S": nav.n_states,
        "A": nav.n_actions,
        "edges": nav.n_edges,
        "build_s": build,
        "plan_min_ms": 1e3 * best,
        "plan_med_ms": 1e3 * med,
        "path_vertices": len(verts),
        "path_time_s": float(sum(nav.durations[u, a] for u, a in zip(verts, acts, strict=False))),
        "mean_success": float(np.mean(probs)),
    }
    print(
        f"{name:9s} seed {seed}: S = {row['S']:3d}, A = {row['A']:2d}, edges = {row['edges']:4d}, "
        f"build {build:6.2f} s, optimal_q {row['plan_min_ms']:.3f} ms (median "
        f"{row['plan_med_ms']:.3f}), best path {row['path_vertices']} vertices / "
        f"{row['path_time_s']:.1f} s, mean success {row['mean_success']:.3f}"
    )
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="lobby only, one seed")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    print(f"python {platform.python_version()} on {platform.machine()}, {platform.node()}")
    bench_edges()
    names = ["lobby"] if args.quick else list(PRESETS)
    seeds = [0] if args.quick else [0, 1, 2]
    rows = [bench_build(n, s, repeats=20) for n in names for s in seeds]
    for n in names:
        mine = [r for r in rows if r["scene"] == n]
        print(
            f"{n:9s} mean over {len(mine)} seeds: S = {np.mean([r['S'] for r in mine]):.0f}, "
            f"edges = {np.mean([r['edges'] for r in mine]):.0f}, "
            f"build {np.mean([r['build_s'] for r in mine]):.2f} s, "
            f"optimal_q {np.mean([r['plan_min_ms'] for r in mine]):.3f} ms"
        )


if __name__ == "__main__":
    main()
