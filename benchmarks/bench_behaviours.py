"""A full navigation-behaviour fit per behaviour and seed: seconds, graph size, cosine.

For polite, sociable and rude on the lobby, merge on the corridor and slipstream on the
street
(:class:`pm_birl.experiments.navigation.NavigationExperiment` defaults otherwise),
runs :func:`~pm_birl.experiments.navigation.run_navigation_experiment` for each seed
and prints one row per run (absolute wall times: graph build, fit, total), then per
behaviour the median cosine, how many seeds matched their own expert's behaviour metrics
and the median behaviour-metric distance to each expert.

Run: ``python benchmarks/bench_behaviours.py [--seeds 5] [--iterations 10]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pm_birl.experiments.behaviours import LEARNED_IN
from pm_birl.experiments.navigation import NavigationExperiment, run_navigation_experiment

CASES = tuple(LEARNED_IN.items())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--iterations", type=int, default=10)
    args = parser.parse_args()
    t_all = time.perf_counter()
    print(
        f"{'behaviour':<9} {'scene':<8} {'seed':>4} {'S':>4} {'edges':>5} {'build s':>7} "
        f"{'fit s':>6} {'total s':>7} {'cosine':>6} jac reach closest   distances"
    )
    summary = {}
    for behaviour, scene in CASES:
        rows = []
        for seed in range(args.seeds):
            exp = NavigationExperiment(
                behaviour=behaviour, scene=scene, seed=seed, iterations=args.iterations
            )
            r = run_navigation_experiment(exp)
            dist = " ".join(f"{b}={d:.2f}" for b, d in r.distances.items())
            print(
                f"{behaviour:<9} {scene:<8} {seed:>4} {r.n_vertices:>4} {r.n_edges:>5} "
                f"{r.build_seconds:>7.1f} {r.fit_seconds:>6.1f} {r.seconds:>7.1f} "
                f"{r.cosine:>6.3f} {'yes' if r.jacobian else 'no':>3} "
                f"{'yes' if r.learned_path is not None else 'no':>5} {r.closest!s:<9} {dist}",
                flush=True,
            )
            rows.append(r)
        summary[behaviour] = rows
    print("\nper behaviour (median over seeds)")
    for behaviour, rows in summary.items():
        cos = np.median([r.cosine for r in rows])
        matched = sum(r.matches for r in rows)
        reached = sum(r.learned_path is not None for r in rows)
        names = list(rows[0].distances)
        med = {b: np.median([r.distances[b] for r in rows]) for b in names}
        own = med[behaviour]
        others = min(v for b, v in med.items() if b != behaviour)
        print(
            f"{behaviour:<9} median cosine {cos:.3f}  matched {matched}/{len(rows)}  "
            f"reached {reached}/{len(rows)}  "
            f"median distance own {own:.2f} vs nearest other {others:.2f}  "
            f"median fit {np.median([r.fit_seconds for r in rows]):.1f} s"
        )
    print(f"\ntotal {time.perf_counter() - t_all:.0f} s")


if __name__ == "__main__":
    main()
