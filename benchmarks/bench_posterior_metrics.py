"""Per-draw posterior metrics in one compiled call: the policy loss of 4,000 draws.

Run from the repository root::

    python benchmarks/bench_posterior_metrics.py [--draws 4000] [--repeats 5]

On the standard task (8x8 grid, 4 features, slip 0.1, discount 0.95) it scores the
normalised EVD of every one of ``--draws`` weight vectors spread like a posterior (a
random walk around ``w_true`` plus N(0, 0.3^2) noise per draw, so most draws change the
policy of their predecessor) with :func:`pm_birl.metrics.posterior_evd` (which calls
:func:`pm_birl.planning.policy_values`), and prints the wall and CPU seconds (minimum over
the repeats), the improvement steps, and the load average. Target (issue 12): <= 1 s for
4,000 draws. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import pm_birl
from pm_birl import planning
from pm_birl.metrics import posterior_evd


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=4000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    world = pm_birl.GridWorld(size=8, n_features=4, slip=0.1, discount=0.95, seed=0)
    w_true = np.random.default_rng(0).normal(size=4)
    rng = np.random.default_rng(1)
    walk = np.cumsum(rng.normal(0, 0.1, (args.draws, 4)), axis=0) * 0.05
    draws = w_true + walk + rng.normal(0, 0.3, (args.draws, 4))
    posterior_evd(world, w_true, draws[:10], n_draws=None)  # compile / load the kernels
    load0 = os.getloadavg()[0]
    walls, cpus = [], []
    for _ in range(args.repeats):
        c, t = time.process_time(), time.perf_counter()
        res = posterior_evd(world, w_true, draws, n_draws=None)
        walls.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
    _, _, steps = planning.policy_values(world, draws, w_true)
    print(
        f"posterior_evd of {args.draws} draws: wall min {min(walls):.3f} s, CPU min "
        f"{min(cpus):.3f} s (target <= 1 s); {steps} improvement steps "
        f"({steps / args.draws:.2f} per draw); mean nEVD {np.mean(res.nevd):.3f}; load average "
        f"{load0:.2f} -> {os.getloadavg()[0]:.2f}"
    )


if __name__ == "__main__":
    main()
