"""Import time of pm_birl on top of PyMC, in fresh processes.

Target (issue 8): ``import pm_birl`` adds at most 0.5 s to ``import pymc``. Each figure is
the median over ``--runs`` fresh interpreters (``python -c ...``; the wall clock of the
import statement inside the process, so interpreter start-up is left out), the figures
interleaved run by run so that a change of load hits each alike. Also timed: the first use
of ``pm_birl.boltzmann_model`` (which imports PyMC, the Ops and the planner).

Usage::

    .venv/bin/python benchmarks/bench_import.py [--runs 7]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys

TARGET_S = 0.5

_SNIPPETS = {
    "numpy": "import numpy",
    "pymc": "import pymc",
    "pymc + pm_birl": "import pymc; import pm_birl",
    "pm_birl": "import pm_birl",
    "pm_birl.boltzmann_model": "import pm_birl; pm_birl.boltzmann_model",
}


def _time(stmt: str) -> float:
    """Seconds that ``stmt`` takes in a fresh interpreter."""
    code = f"import time; t0 = time.perf_counter(); {stmt}; print(time.perf_counter() - t0)"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    return float(out.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=7, help="fresh processes per figure")
    args = parser.parse_args()
    _time("import pymc")  # warm the file-system cache and __pycache__ once
    times: dict[str, list[float]] = {label: [] for label in _SNIPPETS}
    for _ in range(args.runs):  # interleaved, so that a change of load hits every figure
        for label, stmt in _SNIPPETS.items():
            times[label].append(_time(stmt))
    medians = {label: statistics.median(t) for label, t in times.items()}
    for label, t in times.items():
        print(
            f"{label:26s} median {medians[label]:6.3f} s  (min {min(t):.3f}, "
            f"max {max(t):.3f}, {args.runs} runs)"
        )
    extra = medians["pymc + pm_birl"] - medians["pymc"]
    verdict = "ok" if extra <= TARGET_S else "OVER TARGET"
    print(f"pm_birl on top of pymc: {extra:+.3f} s (target <= {TARGET_S} s): {verdict}")
    load = os.getloadavg()
    print(f"load average (1, 5, 15 min): {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")


if __name__ == "__main__":
    main()
