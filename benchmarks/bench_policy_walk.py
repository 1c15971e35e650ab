"""PolicyWalk speed and efficiency on the 8x8 grid world with 4 features.

Prints, for ``GridWorld(size=8, n_features=4, slip=0.1)`` with 100% coverage
demonstrations and ``beta = 5``:

1. microseconds per walk iteration of the compiled loop (one ``step`` call running many
   iterations, so PyMC's per-draw overhead is excluded), against the 15 us target, and
   per iteration through ``pm.sample`` (overhead included);
2. bulk ESS per second (min over features) of PolicyWalk (``pm.sample``, 4 chains) and of
   NUTS (nutpie, 4 x 1000 + 1000), by sampling time only and including compilation,
   with their ratios.

Run: ``python benchmarks/bench_policy_walk.py [--iters N] [--draws D] [--n-steps M]``.
"""

from __future__ import annotations

import argparse
import time

import arviz as az
import numpy as np
import nutpie
import pymc as pm

import pm_birl
from pm_birl.fitting.policy_walk import PolicyWalk

W_TRUE = np.array([1.0, -0.6, 0.3, -0.9])


def build(beta: float = 5.0, scale: float = 1.0):
    world = pm_birl.GridWorld(size=8, n_features=4, slip=0.1, seed=0)
    demos = pm_birl.demonstrate(world, W_TRUE, rng=0)
    model = pm_birl.boltzmann_model(world, demos, beta=beta, prior="uniform", prior_scale=scale)
    return world, demos, model


def per_iteration(model, *, delta: float, iters: int, repeats: int = 3) -> dict:
    """Microseconds per iteration of the compiled walk, from a burnt-in state."""
    with model:
        step = PolicyWalk(delta=delta, n_steps=iters, rng=0)
    point = model.initial_point()
    point, _ = step.step(point)  # burn in (and JIT warm-up)
    best = np.inf
    stats = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        point, [stats] = step.step(point)
        best = min(best, time.perf_counter() - t0)
    return {
        "us_per_iter": best / iters * 1e6,
        "accept_rate": stats["accept_rate"],
        "resolve_rate": stats["n_resolves"] / iters,
    }


def min_bulk_ess(idata) -> float:
    return float(az.ess(idata, var_names=["w"], method="bulk")["w"].min())


def run_policy_walk(model, *, delta: float, draws: int, tune: int, n_steps: int) -> dict:
    t0 = time.perf_counter()
    with model:
        step = PolicyWalk(delta=delta, n_steps=n_steps)
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    with model:
        idata = pm.sample(
            draws, tune=tune, step=step, chains=4, cores=1, random_seed=1, progressbar=False
        )
    t_sample = time.perf_counter() - t0
    ess = min_bulk_ess(idata)
    rhat = float(az.rhat(idata, var_names=["w"])["w"].max())
    iters = 4 * (draws + tune) * n_steps
    return {
        "ess": ess,
        "rhat": rhat,
        "t_build": t_build,
        "t_sample": t_sample,
        "us_per_iter_pm": t_sample / iters * 1e6,
        "idata": idata,
    }


def run_nuts(model) -> dict:
    t0 = time.perf_counter()
    compiled = nutpie.compile_pymc_model(model)
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    idata = nutpie.sample(
        compiled, chains=4, tune=1000, draws=1000, cores=1, seed=1, progress_bar=False
    )
    t_sample = time.perf_counter() - t0
    ess = min_bulk_ess(idata)
    rhat = float(az.rhat(idata, var_names=["w"])["w"].max())
    return {"ess": ess, "rhat": rhat, "t_build": t_build, "t_sample": t_sample, "idata": idata}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--delta", type=float, default=0.02)
    ap.add_argument("--iters", type=int, default=200_000, help="iterations for the us figure")
    ap.add_argument("--draws", type=int, default=2000, help="PolicyWalk draws per chain")
    ap.add_argument("--tune", type=int, default=200, help="PolicyWalk burn-in draws per chain")
    ap.add_argument("--n-steps", type=int, default=50, help="iterations per recorded draw")
    args = ap.parse_args()

    _, demos, model = build()
    print(f"8x8 grid, 4 features, slip 0.1, {len(demos)} demos, beta 5, uniform(-1, 1) prior")
    it = per_iteration(model, delta=args.delta, iters=args.iters)
    print(
        f"compiled walk: {it['us_per_iter']:.2f} us/iteration (target <= 15 us: "
        f"{'met' if it['us_per_iter'] <= 15 else 'MISSED'}), accept rate "
        f"{it['accept_rate']:.3f}, re-solves per iteration {it['resolve_rate']:.4f}"
    )
    pw = run_policy_walk(
        model, delta=args.delta, draws=args.draws, tune=args.tune, n_steps=args.n_steps
    )
    nuts = run_nuts(model)
    print(
        f"PolicyWalk 4 x ({args.tune} + {args.draws}) draws x {args.n_steps} steps, "
        f"delta {args.delta}: ESS {pw['ess']:.0f}, R-hat {pw['rhat']:.3f}, "
        f"set-up {pw['t_build']:.2f} s, sampling {pw['t_sample']:.2f} s "
        f"({pw['us_per_iter_pm']:.2f} us/iteration through pm.sample)"
    )
    print(
        f"NUTS (nutpie) 4 x (1000 + 1000): ESS {nuts['ess']:.0f}, R-hat {nuts['rhat']:.3f}, "
        f"compile {nuts['t_build']:.2f} s, sampling {nuts['t_sample']:.2f} s"
    )
    pw_s = pw["ess"] / pw["t_sample"]
    pw_all = pw["ess"] / (pw["t_sample"] + pw["t_build"])
    nuts_s = nuts["ess"] / nuts["t_sample"]
    nuts_all = nuts["ess"] / (nuts["t_sample"] + nuts["t_build"])
    print(
        f"ESS/s sampling only: PolicyWalk {pw_s:.1f}, NUTS {nuts_s:.1f}, "
        f"ratio PolicyWalk/NUTS {pw_s / nuts_s:.3f}"
    )
    print(
        f"ESS/s incl. compilation: PolicyWalk {pw_all:.1f}, NUTS {nuts_all:.1f}, "
        f"ratio PolicyWalk/NUTS {pw_all / nuts_all:.3f}"
    )
    m_pw = pw["idata"].posterior["w"].mean(("chain", "draw")).values
    m_nuts = nuts["idata"].posterior["w"].mean(("chain", "draw")).values
    print(f"posterior means: PolicyWalk {np.round(m_pw, 3)}, NUTS {np.round(m_nuts, 3)}")


if __name__ == "__main__":
    main()
