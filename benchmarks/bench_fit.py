"""Time per fit of each BIRL method on the 8x8 grid world, for K = 2, 4 and 8 features.

Run from the repository root::

    python benchmarks/bench_fit.py              # every method, K = 2, 4, 8
    python benchmarks/bench_fit.py --k 4 --methods map avril

Task: ``GridWorld(size=8, n_features=K, slip=0.1, discount=0.95, seed=0)``, ``w_true ~ N(0, 1)``
(seed 0), ``demonstrate(world, w_true, rng=0)`` (optimal expert, 100% state coverage) and
``boltzmann_model(world, demos, beta=5.0)`` (``prior="uniform", prior_scale=3`` for
PolicyWalk, whose lattice needs a bounded box). ``brex`` is B-REX: 20 rollouts of 20 steps
by Boltzmann actors of rationalities 0.2, 1, 5 and 50, ranked by true return,
``preference_model(beta=1)`` and NUTS; ``trajectory`` is
``fit_trajectory_birl(iterations=10)`` (MAP) from 10 expert rollouts of 20 steps. Each fit
runs twice in this process: the
first time includes compilation (PyTensor/numba, nutpie), the second is the warm cost.
Times are wall-clock seconds of ``pm_birl.fit`` (log-likelihood included), ratios are
against NUTS at the same K, and the normalized EVD of the posterior mean is printed too.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import pm_birl
from pm_birl.fitting.fit import fit
from pm_birl.metrics import normalized_evd

SETTINGS = {
    "nuts": dict(draws=1000, tune=1000, chains=4, cores=2, nuts={"adaptation": "low_rank"}),
    "policy_walk": dict(delta=0.05, n_steps=10, draws=1000, tune=200, chains=4, cores=2),
    "map": {},
    "advi": dict(n=20000, n_draws=1000),
    "avril": {},
    "brex": dict(draws=1000, tune=1000, chains=4, cores=2),
    "trajectory": dict(iterations=10),
}


def _task(k: int, *, uniform: bool):
    world = pm_birl.GridWorld(size=8, n_features=k, slip=0.1, discount=0.95, seed=0)
    w = np.random.default_rng(0).normal(size=k)
    demos = pm_birl.demonstrate(world, w, rng=0)
    prior = dict(prior="uniform", prior_scale=3.0) if uniform else {}
    return world, w, pm_birl.boltzmann_model(world, demos, beta=5.0, **prior)


def _fit(k: int, method: str, seed: int):
    """One fit, timed from building the data and model: (world, w_true, posterior mean)."""
    world, w, model = _task(k, uniform=method == "policy_walk")
    if method == "brex":
        rolled = pm_birl.rollouts(
            world, w, n_trajectories=20, horizon=20, beta=[0.2, 1.0, 5.0, 50.0], rng=0
        )
        model = pm_birl.preference_model(world, pm_birl.rank_by_return(rolled, w, world))
        res = fit(model, method="nuts", random_seed=seed, **SETTINGS[method])
        return world, w, res.w_mean()
    if method == "trajectory":
        expert = pm_birl.demonstrate(world, w, n_trajectories=10, horizon=20, rng=0)
        res = pm_birl.fit_trajectory_birl(world, expert, random_seed=seed, **SETTINGS[method])
        return world, w, res.w
    res = fit(model, method=method, random_seed=seed, **SETTINGS[method])
    return world, w, res.w_mean()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--k", type=int, nargs="+", default=[2, 4, 8])
    ap.add_argument("--methods", nargs="+", choices=list(SETTINGS), default=list(SETTINGS))
    args = ap.parse_args()
    methods = [m for m in args.methods if m in SETTINGS]
    rows = []
    for k in args.k:
        for method in methods:
            times = []
            for rep in range(2):
                t0 = time.perf_counter()
                world, w, w_hat = _fit(k, method, rep)
                times.append(time.perf_counter() - t0)
            nevd = normalized_evd(world, w, w_hat)
            rows.append((k, method, times[0], times[1], nevd))
            print(f"K={k} {method:<12} first {times[0]:8.2f} s  warm {times[1]:8.2f} s  "
                  f"nEVD {nevd:.4f}", flush=True)  # fmt: skip
    print("\n  K  method        first (s)   warm (s)   warm / nuts   nEVD")
    for k, method, first, warm, nevd in rows:
        base = [r[3] for r in rows if r[0] == k and r[1] == "nuts"]
        ratio = f"{warm / base[0]:10.3f}" if base else "       n/a"
        print(f"{k:>3}  {method:<12} {first:10.2f} {warm:10.2f}   {ratio}   {nevd:.4f}")


if __name__ == "__main__":
    main()
