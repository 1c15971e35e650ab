"""Import time of pm_birl on top of PyMC, in fresh processes.

Target (issue 8): ``import pm_birl`` adds at most 0.5 s to ``import pymc``. Each figure is
the median over ``--runs`` fresh interpreters (``python -c ...``; the wall clock of the
import statement inside the process, so interpreter start-up is left out), the figures
interleaved run by run so that a change of load hits each alike. Also timed: the first use
of ``pm_birl.boltzmann_model`` (which imports PyMC, the Ops and the planner).

Also timed (issue 13): ``pm-birl --help``, ``pm-birl fit --help`` and ``pm-birl --version``,
as a user runs them: the wall clock of the whole ``pm-birl`` process, interpreter start-up
included (target: under 1 s; they import no PyMC, see ``tests/test_cli.py``).

Usage::

    .venv/bin/python benchmarks/bench_import.py [--runs 7]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

TARGET_S = 0.5
#: Most seconds for ``pm-birl --help`` / ``--version``, the whole process.
CLI_TARGET_S = 1.0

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


def _cli_command() -> list[str]:
    """The installed ``pm-birl`` script beside this interpreter (else ``python -m``)."""
    script = Path(sys.executable).with_name("pm-birl")
    return [str(script)] if script.exists() else [sys.executable, "-m", "pm_birl.cli"]


def _time_cli(args: list[str]) -> float:
    """Wall seconds of one ``pm-birl ARGS`` process, start-up included."""
    t0 = time.perf_counter()
    subprocess.run([*_cli_command(), *args], capture_output=True, text=True, check=True)
    return time.perf_counter() - t0


_CLI = {"pm-birl --help": ["--help"], "pm-birl fit --help": ["fit", "--help"],
        "pm-birl --version": ["--version"]}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=7, help="fresh processes per figure")
    args = parser.parse_args()
    _time("import pymc")  # warm the file-system cache and __pycache__ once
    times: dict[str, list[float]] = {label: [] for label in _SNIPPETS}
    times |= {label: [] for label in _CLI}
    for _ in range(args.runs):  # interleaved, so that a change of load hits every figure
        for label, stmt in _SNIPPETS.items():
            times[label].append(_time(stmt))
        for label, cli_args in _CLI.items():
            times[label].append(_time_cli(cli_args))
    medians = {label: statistics.median(t) for label, t in times.items()}
    for label, t in times.items():
        print(
            f"{label:26s} median {medians[label]:6.3f} s  (min {min(t):.3f}, "
            f"max {max(t):.3f}, {args.runs} runs)"
        )
    extra = medians["pymc + pm_birl"] - medians["pymc"]
    verdict = "ok" if extra <= TARGET_S else "OVER TARGET"
    print(f"pm_birl on top of pymc: {extra:+.3f} s (target <= {TARGET_S} s): {verdict}")
    slowest = max(_CLI, key=lambda label: medians[label])
    verdict = "ok" if medians[slowest] < CLI_TARGET_S else "OVER TARGET"
    print(
        f"slowest CLI answer, whole process: {slowest} {medians[slowest]:.3f} s "
        f"(target < {CLI_TARGET_S} s): {verdict}"
    )
    load = os.getloadavg()
    print(f"load average (1, 5, 15 min): {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")


if __name__ == "__main__":
    main()
