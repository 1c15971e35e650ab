"""Every BIRL method of pm_birl on one task, over seeds: normalised EVD, cosine and time.

Run from the repository root::

    python benchmarks/compare_methods.py                    # 10 seeds, every method
    python benchmarks/compare_methods.py --seeds 3 --methods avril brex
    python benchmarks/compare_methods.py --json out.json

The task is the survey's: ``GridWorld(size=8, n_features=4, slip=0.1, discount=0.95,
seed=s)`` with ``w_true ~ N(0, 1)`` drawn from seed ``s``. Each method is one
:class:`pm_birl.experiments.GridworldExperiment` (so the world, the truth and the metrics
are the same code for all) -- see :data:`METHODS` for the settings:

* ``birl_nuts``: the Boltzmann-action likelihood, 100% state coverage, NUTS (nutpie, low-rank
  mass matrix), 4 x (1000 + 1000);
* ``birl_policy_walk``: the same likelihood under the uniform prior on [-2, 2]^4, sampled by
  PolicyWalk (delta 0.05, 50 iterations per recorded draw, 4 x (500 + 5000) draws);
* ``avril``: AVRIL from the same demonstrations, linear reward, no planner;
* ``brex``: B-REX, 20 rollouts of 20 steps by Boltzmann actors of rationalities
  0.2, 1, 5, 50, ranked by true return (all strictly ordered pairs), NUTS;
* ``trajectory``: the trajectory-sample likelihood, 10 expert rollouts of 20 steps, 10
  iterations of MAP.

For each it prints the median and range over seeds of the normalised EVD of the posterior
mean (:func:`pm_birl.metrics.normalized_evd`), the centred cosine, and the wall time of the
whole run (world, data, compilation, fit, log-likelihood). The issue's target is a median
normalised EVD <= 0.1 for every method.
"""

from __future__ import annotations

import argparse
import json
import logging
import time

import numpy as np

from pm_birl.experiments import GridworldExperiment, run_experiment

BASE = dict(size=8, n_features=4, slip=0.1, discount=0.95)
METHODS: dict[str, dict] = {
    "birl_nuts": dict(coverage=1.0, method="nuts", cores=2),
    "birl_policy_walk": dict(
        coverage=1.0,
        method="policy_walk",
        prior="uniform",
        prior_scale=2.0,
        fit_options={"delta": 0.05, "n_steps": 50},
        draws=5000,
        tune=500,
        cores=2,
    ),
    "avril": dict(coverage=1.0, method="avril"),
    "brex": dict(
        likelihood="preference",
        coverage=None,
        n_trajectories=20,
        horizon=20,
        beta=1.0,
        method="nuts",
        cores=2,
    ),
    "trajectory": dict(
        likelihood="trajectory", coverage=None, n_trajectories=10, horizon=20, iterations=10
    ),
}
TARGET_NEVD = 0.1


def run(methods, seeds) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for name in methods:
        rows = []
        for seed in seeds:
            exp = GridworldExperiment(**BASE, **METHODS[name], seed=seed)
            t0 = time.perf_counter()
            res = run_experiment(exp)
            rows.append(
                {
                    "seed": seed,
                    "nevd": res.metrics["nevd"],
                    "cosine": res.metrics["cosine"],
                    "seconds": time.perf_counter() - t0,
                    "rhat_max": None if res.diagnosis is None else res.diagnosis.rhat_max,
                }
            )
            print(
                f"  {name:<17} seed {seed}: nEVD {rows[-1]['nevd']:.4f}  "
                f"cosine {rows[-1]['cosine']:.3f}  {rows[-1]['seconds']:.1f} s",
                flush=True,
            )
        out[name] = rows
    return out


def table(results: dict[str, list[dict]]) -> str:
    lines = [
        "| method | median nEVD (min-max) | median cosine | median s per fit | nEVD <= 0.1 |",
        "|---|---|---|---|---|",
    ]
    for name, rows in results.items():
        nevd = np.array([r["nevd"] for r in rows])
        cos = np.array([r["cosine"] for r in rows])
        sec = np.array([r["seconds"] for r in rows])
        ok = "yes" if np.median(nevd) <= TARGET_NEVD else "NO"
        lines.append(
            f"| {name} | {np.median(nevd):.4f} ({nevd.min():.4f}-{nevd.max():.4f}) | "
            f"{np.median(cos):.3f} | {np.median(sec):.1f} | {ok} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=10, help="seeds 0 .. N-1 (10)")
    parser.add_argument("--methods", nargs="+", choices=list(METHODS), default=list(METHODS))
    parser.add_argument("--json", help="write every run's figures as JSON")
    args = parser.parse_args()
    logging.getLogger("pymc").setLevel(logging.ERROR)
    logging.getLogger("pm_birl").setLevel(logging.ERROR)
    results = run(args.methods, range(args.seeds))
    print()
    print(f"8x8 grid world, 4 features, {args.seeds} seeds:")
    print(table(results))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)


if __name__ == "__main__":
    main()
