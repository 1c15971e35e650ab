"""Construction time of worlds, with the targets that used to be unit-test asserts.

Targets (wall clock on this machine, which may be shared: the minimum is the best
estimate of the cost):

* ``GridWorld()`` (8 x 8, 4 features): under 50 ms, best of 5;
* ``ControllerGraph.from_arrays`` on 10^5 states x 10 actions x 3 successors (sparse
  CSR, state features): under 10 s, and no networkx graph built;
* with ``--builds``: the default ``build_navigation_graph`` of the lobby, corridor and
  airport presets (``rng=0``): under 120 s each (a few minutes in all).

Usage::

    .venv/bin/python benchmarks/bench_worlds.py [--builds]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.sparse as sp

from pm_birl.worlds import ControllerGraph, GridWorld

GRID_TARGET_S = 0.05
FROM_ARRAYS_TARGET_S = 10.0
BUILD_TARGET_S = 120.0


def _timed(f) -> tuple[float, object]:
    t0 = time.perf_counter()
    out = f()
    return time.perf_counter() - t0, out


def _report(name: str, seconds: float, target: float) -> bool:
    ok = seconds < target
    print(f"{name:<48} {seconds * 1e3:10.1f} ms   target < {target * 1e3:.0f} ms   "
          f"{'ok' if ok else 'MISSED'}")  # fmt: skip
    return ok


def bench_grid() -> bool:
    GridWorld()  # warm-up
    best = min(_timed(GridWorld)[0] for _ in range(5))
    return _report("GridWorld() 8x8, best of 5", best, GRID_TARGET_S)


def bench_from_arrays() -> bool:
    S, A, m = 100_000, 10, 3
    rng = np.random.default_rng(0)
    rows = np.repeat(np.arange(S * A), m)
    cols = (np.arange(S * A)[:, None] // A + np.arange(m)).ravel() % S  # distinct successors
    T = sp.csr_array((np.full(S * A * m, 1.0 / m), (rows, cols)), shape=(S * A, S))
    feats = rng.normal(size=(S, 2))
    seconds, world = _timed(lambda: ControllerGraph.from_arrays(T, feats, 0.9))
    assert world._graph is None, "from_arrays built the networkx graph eagerly"
    return _report(f"ControllerGraph.from_arrays {S} x {A} x {m}", seconds, FROM_ARRAYS_TARGET_S)


def bench_builds() -> bool:
    from pm_birl.worlds.navigation import airport, build_navigation_graph, corridor, lobby

    ok = True
    for preset in (lobby, corridor, airport):
        seconds, nav = _timed(lambda p=preset: build_navigation_graph(p(rng=0), rng=0))
        ok &= _report(f"build_navigation_graph({preset.__name__}), S={nav.n_states}",
                      seconds, BUILD_TARGET_S)  # fmt: skip
    return ok


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--builds", action="store_true", help="also time the preset builds")
    args = parser.parse_args()
    ok = bench_grid() & bench_from_arrays()
    if args.builds:
        ok &= bench_builds()
    print("all targets met" if ok else "some targets MISSED")


if __name__ == "__main__":
    main()
