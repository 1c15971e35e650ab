"""pm_birl._blas: one BLAS thread inside the block, the previous limits after it."""

import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from pm_birl._blas import single_blas_thread


def _blas_threads() -> list[int]:
    return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]


#: Why a limit cannot be checked: NumPy's wheels ship OpenBLAS (Linux, Windows, Intel
#: macOS), which threadpoolctl controls; Apple's Accelerate (arm64 macOS wheels) has no
#: thread setting, so single_blas_thread has nothing to limit there.
NO_BLAS = "NumPy's BLAS has no thread limit threadpoolctl can set (Accelerate): nothing to limit"


def test_one_blas_thread_inside_and_the_previous_limit_after():
    np.ones((2, 2)) @ np.ones((2, 2))  # NumPy's BLAS is loaded
    if not _blas_threads():
        pytest.skip(NO_BLAS)
    with threadpool_limits(limits=2, user_api="blas"):
        before = _blas_threads()
        assert max(before) == 2
        with single_blas_thread():
            assert _blas_threads() == [1] * len(before)
        assert _blas_threads() == before


def test_the_limit_is_restored_when_the_block_raises():
    """The error leaves the block unchanged and the limits are as before (where there is no
    BLAS to limit, both lists are empty and the block still raises)."""
    np.ones((2, 2)) @ np.ones((2, 2))
    with threadpool_limits(limits=2, user_api="blas"):
        before = _blas_threads()
        with pytest.raises(RuntimeError, match="inside"), single_blas_thread():
            raise RuntimeError("inside")
        assert _blas_threads() == before
