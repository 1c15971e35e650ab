"""Execute the notebooks at full size, in place, so they are committed with their outputs.

Usage (from the repository root, with the project's environment and the ``[jupyter]``
extra, which ``[dev]`` covers)::

    .venv/bin/python scripts/execute_notebooks.py                 # every notebook
    .venv/bin/python scripts/execute_notebooks.py notebooks/01_gridworld_boltzmann.ipynb

Each notebook runs top to bottom in a fresh kernel of this interpreter (the ``python3``
kernelspec resolves to ``sys.executable``), in a temporary working directory (the study
and calibration notebooks write their result folders there), with every ``PM_BIRL_NB_*``
size variable removed from the environment so the notebooks use their full defaults (the
test suite, ``tests/test_notebooks.py``, sets small values instead and never writes the
files). ``MPLBACKEND`` is removed too, so figures are stored inline as PNG.

A notebook is written only when every cell ran without error, and only if the file on disk
is still the one that was read (another edit made meanwhile is never overwritten: the
script says so and exits non-zero). The docs site renders the stored outputs
(``nb_execution_mode = "off"`` in ``docs/conf.py``).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK_DIR = ROOT / "notebooks"
#: Prefix of the variables through which the test suite shrinks the notebooks.
SIZE_PREFIX = "PM_BIRL_NB_"


def _say(text: str) -> None:
    sys.stdout.write(text + "\n")
    sys.stdout.flush()


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def full_size_environment() -> dict[str, str]:
    """This process's environment without the size variables and without ``MPLBACKEND``.

    Returns
    -------
    dict of str to str
        The environment the kernel is started with.
    """
    env = {k: v for k, v in os.environ.items() if not k.startswith(SIZE_PREFIX)}
    env.pop("MPLBACKEND", None)  # the kernel's inline backend stores the figures
    # Some jupyter_core versions warn unless the platformdirs paths are opted in.
    env.setdefault("JUPYTER_PLATFORM_DIRS", "1")
    return env


def execute(path: Path, *, timeout: int | None, kernel_name: str) -> float:
    """Run one notebook in a fresh kernel and write it back with its outputs.

    Parameters
    ----------
    path : Path
        The ``.ipynb`` file, rewritten in place.
    timeout : int or None
        Seconds any one cell may run (``None``: no limit).
    kernel_name : str
        The Jupyter kernelspec to run it in.

    Returns
    -------
    float
        Wall seconds of the run.

    Raises
    ------
    RuntimeError
        When the file changed on disk while it ran (nothing is written).
    nbclient.exceptions.CellExecutionError, nbclient.exceptions.CellTimeoutError
        When a cell raised or ran past ``timeout`` (nothing is written).
    nbclient.exceptions.DeadKernelError
        When the kernel died (nothing is written).
    """
    import nbclient
    import nbformat

    before = _digest(path)
    nb = nbformat.read(path, as_version=4)
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix=f"{path.stem}-") as workdir:
        client = nbclient.NotebookClient(
            nb,
            kernel_name=kernel_name,
            timeout=timeout,
            record_timing=False,  # no per-cell timestamps: the stored diff is the outputs
            resources={"metadata": {"path": workdir}},
        )
        # the kernel inherits the environment of the process that starts it
        saved = dict(os.environ)
        os.environ.clear()
        os.environ.update(full_size_environment())
        try:
            client.execute()
        finally:
            os.environ.clear()
            os.environ.update(saved)
    seconds = time.perf_counter() - start
    if _digest(path) != before:
        raise RuntimeError(
            f"{path} changed on disk while it ran; not written (run it again on the new version)"
        )
    nbformat.validate(nb)
    nbformat.write(nb, path)
    return seconds


def main(argv: list[str] | None = None) -> int:
    """Command line entry point; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "notebooks",
        nargs="*",
        type=Path,
        help="notebooks to run (default: every notebooks/*.ipynb, in order)",
    )
    parser.add_argument(
        "--timeout", type=int, default=None, help="seconds one cell may run (default: none)"
    )
    parser.add_argument("--kernel", default="python3", help="kernelspec (default: python3)")
    args = parser.parse_args(argv)
    paths = args.notebooks or sorted(NOTEBOOK_DIR.glob("*.ipynb"))
    missing = [str(p) for p in paths if not p.is_file() or p.suffix != ".ipynb"]
    if missing:
        parser.error(f"not a notebook file: {', '.join(missing)}")
    dropped = sorted(k for k in os.environ if k.startswith(SIZE_PREFIX))
    if dropped:
        _say(f"full size: ignoring {', '.join(dropped)}")

    import nbclient

    failed = []
    for path in paths:
        _say(f"{path.name}: running ...")
        try:
            seconds = execute(path, timeout=args.timeout, kernel_name=args.kernel)
        except (
            nbclient.exceptions.CellExecutionError,
            nbclient.exceptions.CellTimeoutError,
            nbclient.exceptions.DeadKernelError,
            RuntimeError,
        ) as exc:
            failed.append(path.name)
            _say(f"{path.name}: FAILED, not written\n{exc}")
            continue
        _say(f"{path.name}: written with outputs ({seconds:.0f} s)")
    if failed:
        _say(f"failed: {', '.join(failed)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
