"""Simulation-based calibration at the issue's sizes: wall time, compilations, verdicts.

Run from the repository root::

    python benchmarks/bench_calibration.py                     # both targets, N = 200
    python benchmarks/bench_calibration.py --only boltzmann --simulations 50
    python benchmarks/bench_calibration.py --variants          # also every broken variant

Targets (issue 11, 2 cores): N = 200 simulations of the Boltzmann model on a 5x5 world
with 3 features in <= 5 minutes wall, compilations included; the same for the preference
model in <= 2 minutes. Each run is :func:`pm_birl.calibration.run_calibration` on a local
cluster of ``--workers`` processes (default one per core), from the shipped cards with the
world changed to 5x5 and 3 features. It prints the wall time, the compilations, the
verdict and the smallest Holm p-value, and the machine's load (``os.getloadavg``) before
and after. No asserts: it measures.
"""

from __future__ import annotations

import argparse
import logging
import os
import time
from pathlib import Path

from pm_birl.calibration import load_calibration, run_calibration

MODELS = Path(__file__).resolve().parents[1] / "models"
TARGETS = {"boltzmann": 300.0, "preference": 120.0}
VARIANTS = {
    "boltzmann": ("double_beta", "wrong_discount", "drop_half", "no_likelihood"),
    "preference": ("double_beta", "drop_half", "no_likelihood"),
}


def _load() -> str:
    return "load {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def run(name: str, variant: str, args) -> None:
    card = load_calibration(MODELS / f"calibrate-{name}.toml").replace(
        size=5, n_features=3, simulations=args.simulations, variant=variant,
        name=f"bench-{name}-{variant}",
    )  # fmt: skip
    before = _load()
    start = time.perf_counter()
    result = run_calibration(card, workers=args.workers, progressbar=False)
    wall = time.perf_counter() - start
    target = TARGETS[name] if variant == "none" else float("nan")
    print(
        f"{name:10s} {variant:15s} N={result.dataset.sizes['simulation']:4d} "
        f"wall {wall:6.1f} s (target {target:g} s)  compilations {result.compilations}  "
        f"failed {len(result.failed)}  verdict {result.verdict}  min Holm p "
        f"{float(result.tests['p_holm'].min()):.3g}  [{before}; after: {_load()}]",
        flush=True,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--simulations", type=int, default=200)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--only", choices=sorted(TARGETS), default=None)
    parser.add_argument("--variants", action="store_true", help="also the broken variants")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    logging.getLogger("distributed").setLevel(logging.WARNING)  # the scheduler's INFO lines
    for name in [args.only] if args.only else list(TARGETS):
        run(name, "none", args)
        if args.variants:
            for variant in VARIANTS[name]:
                run(name, variant, args)


if __name__ == "__main__":
    main()
