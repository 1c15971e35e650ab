"""Cost of the checks that travel with the data (issue 9), on the standard 8x8 task.

Run from the repository root::

    python benchmarks/bench_checks.py            # about a minute on 2 cores
    python benchmarks/bench_checks.py --sample   # plus the standard nutpie fit (4 chains)

Three kinds of check:

1. in the graph, the Boltzmann likelihood's ``CheckAndRaise`` on the pairs
   (``demo_state`` in ``[0, S)``, ``demo_action`` in ``[0, A)``, available, not terminal):
   ``O(D)`` every evaluation. Measured as one cached logp+gradient with the checks and with
   them rewired out of the graph;
2. in the Op's kernel, ``planning.checks.check_world`` (indptr, indices, probs, row sums,
   states without an action, features finite and at most ``MAX_MAGNITUDE``):
   ``O(S A K + nnz)``, run only when the world is not in the cache (a hit needs the arrays
   equal to an entry's, and only checked worlds are stored), so a cached logp+gradient
   never runs it; measured alone and against one uncached solve;
3. in the graph, the preference likelihood's ``CheckAndRaise`` that ``phi_better -
   phi_worse`` is finite: ``O(P K)`` every evaluation, as the likelihood itself (no
   planner). Measured as one logp+gradient of a preference model on the same world with
   and without it.

The ``pm.Data`` of the models refuse masked (NaN) and uncastable values in ``set_value``
(``likelihoods/containers.py``): Python code at ``pm.set_data``, nothing in the graph, so
nothing to measure here.

Times are the minimum over blocks (the machine is shared; the load average is printed).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_planner import (  # noqa: E402
    DEMO_RNG,
    POINT_SEED,
    WALK_SD,
    bench_nutpie,
    fmt_time,
    standard_task,
    time_calls,
)


def _logp_grad(model, *, checks: bool):
    """Compiled logp and gradient of ``model``; ``checks=False`` bypasses the pairs' checks."""
    import pytensor
    from pytensor.graph.fg import FunctionGraph
    from pytensor.raise_op import CheckAndRaise

    from pm_birl.errors import DemonstrationError

    logp = model.logp()
    outputs = [logp, *pytensor.grad(logp, model.value_vars)]
    inputs = model.value_vars
    if not checks:
        # not cloned: this rewires the model's own graph, so build the checked one first
        fg = FunctionGraph(outputs=outputs, clone=False)
        for node in list(fg.toposort()):
            op = node.op
            if isinstance(op, CheckAndRaise) and op.exc_type is DemonstrationError:
                fg.replace(node.outputs[0], node.inputs[0], import_missing=True)
        outputs = list(fg.outputs)
    return pytensor.function(inputs, outputs, trust_input=True, mode="NUMBA")


def _n_asserts(f) -> int:
    from pytensor.raise_op import CheckAndRaise

    return sum(isinstance(n.op, CheckAndRaise) for n in f.maker.fgraph.apply_nodes)


def bench_graph_checks(model, K: int, *, reps: int, n: int) -> dict:
    rng = np.random.default_rng(POINT_SEED + 1)
    start = rng.normal(size=K)
    steps = rng.normal(scale=WALK_SD, size=(reps * n, K))
    walk = list(np.ascontiguousarray(start + np.cumsum(steps, axis=0)))
    same = [start] * (reps * n)
    out = {}
    fns = {
        "with checks": _logp_grad(model, checks=True),
        "without": _logp_grad(model, checks=False),
    }
    for label, f in fns.items():
        for p in walk[:50]:
            f(p)
        out[label] = {"asserts": _n_asserts(f)}
    # interleave the two, so that a change of load hits both alike
    for name, points in (("same_point", same), ("random_walk", walk)):
        for _ in range(3):
            for label, f in fns.items():
                r = time_calls(f, points, repeats=reps)["wall_min_s"]
                prev = out[label].get(name)
                out[label][name] = r if prev is None else min(prev, r)
    return out


def bench_kernel_check(world, *, n: int) -> dict:
    import numba

    from pm_birl.ops import policy_cache
    from pm_birl.planning.checks import check_world

    @numba.njit
    def loop(m, n):
        code = 0
        for _ in range(n):
            code += check_world(m)
        return code

    m = world.mdp.arrays
    assert loop(m, 1) == 0
    best = np.inf
    for _ in range(7):
        t0 = time.perf_counter()
        loop(m, n)
        best = min(best, (time.perf_counter() - t0) / n)
    w = np.random.default_rng(POINT_SEED).normal(size=world.n_features)
    key = policy_cache.key()
    solve = min(
        time_calls(
            lambda p: policy_cache.solve(key, False, m, p, 256, 1e-12), [w] * 700, repeats=7
        )["wall_min_s"]
        for _ in range(2)
    )
    return {"check_world_s": best, "uncached_solve_s": solve}


def preference_task(world, w_true):
    """A preference model on the standard world: 20 rollouts, pairs ranked by return."""
    import pm_birl

    trajs = pm_birl.rollouts(
        world, w_true, n_trajectories=20, horizon=16, beta=[None, 1.0, 0.2], rng=DEMO_RNG
    )
    return pm_birl.preference_model(world, pm_birl.rank_by_return(trajs, w_true, world))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sample", action="store_true", help="also time the standard fit")
    args = parser.parse_args(argv)
    print(f"load average at start: {os.getloadavg()}")
    world, w_true, demos, model = standard_task()
    print(f"standard task: S={world.mdp.n_states} A={world.mdp.n_actions} "
          f"K={world.n_features} nnz={world.mdp.nnz} D={len(demos)}")  # fmt: skip
    g = bench_graph_checks(model, world.n_features, reps=7, n=1000)
    print("\n1. cached logp+gradient (numba), min over blocks")
    for name in ("same_point", "random_walk"):
        a, b = g["with checks"][name], g["without"][name]
        print(f"  {name:12s} with checks {fmt_time(a):>9s}  without {fmt_time(b):>9s}  "
              f"cost {fmt_time(a - b):>9s} ({100 * (a - b) / b:+.1f}%)")  # fmt: skip
    print(f"  CheckAndRaise nodes: with {g['with checks']['asserts']}, "
          f"without {g['without']['asserts']}")  # fmt: skip
    k = bench_kernel_check(world, n=20000)
    print("\n2. the Op's world check (runs only on a cache miss of the world)")
    print(f"  check_world {fmt_time(k['check_world_s'])}, one uncached solve "
          f"{fmt_time(k['uncached_solve_s'])} "
          f"({100 * k['check_world_s'] / k['uncached_solve_s']:.1f}% of it)")  # fmt: skip
    pref = preference_task(world, w_true)
    p = bench_graph_checks(pref, world.n_features, reps=7, n=2000)
    n_pairs = pref["phi_worse"].get_value().shape[0]
    print(f"\n3. preference model logp+gradient (numba, P={n_pairs} pairs), min over blocks")
    for name in ("same_point", "random_walk"):
        a, b = p["with checks"][name], p["without"][name]
        print(f"  {name:12s} with check  {fmt_time(a):>9s}  without {fmt_time(b):>9s}  "
              f"cost {fmt_time(a - b):>9s} ({100 * (a - b) / b:+.1f}%)")  # fmt: skip
    print(f"  CheckAndRaise nodes: with {p['with checks']['asserts']}, "
          f"without {p['without']['asserts']}")  # fmt: skip
    if args.sample:
        r = bench_nutpie(model, repeats=3)
        print(f"\n4. standard fit (nutpie, 4 chains on 2 cores): sampling wall min "
              f"{r['sample_wall_min_s']:.2f} s, "
              f"median {r['sample_wall_median_s']:.2f} s")  # fmt: skip
    print(f"\nload average at end: {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
