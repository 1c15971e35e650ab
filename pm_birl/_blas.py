"""One BLAS thread while pm_birl optimises or samples small problems.

NumPy and SciPy ship OpenBLAS builds that start one thread per core for every BLAS call.
pm_birl's fits make many tiny calls (L-BFGS-B's updates on a handful of weights, LAPACK
solves of small systems inside the planner's kernels): waking threads costs more than the
arithmetic, and on a shared machine, where the other cores are busy, each call waits for a
core. **Measured** on the 2 shared cores at load 5.6-6.2 (scipy 1.18, OpenBLAS 0.3.34):
``scipy.optimize.minimize(method="L-BFGS-B")`` on 8 weights took 13.6-16.9 ms an
iteration with OpenBLAS's 2 threads and 0.15-0.18 ms with one; the survey study's
trajectory-sample fit spent 6.7 of its 12.4 s inside L-BFGS-B's own routine.

:func:`single_blas_thread` limits every loaded BLAS library to one thread for the duration
of a block (``threadpoolctl``) and restores the previous limits afterwards. The limit is
process-wide (BLAS libraries have no per-thread setting): a fit running in another thread
meanwhile runs with one BLAS thread too, which changes its speed, never its results.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from threadpoolctl import threadpool_limits

__all__ = ["single_blas_thread"]


@contextlib.contextmanager
def single_blas_thread() -> Iterator[None]:
    """Run the block with every loaded BLAS library limited to one thread."""
    with threadpool_limits(limits=1, user_api="blas"):
        yield
