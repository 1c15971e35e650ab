"""The shared number checks of pm_birl._validation."""

import math

import numpy as np
import pytest

from pm_birl._validation import (
    MAX_MAGNITUDE,
    check_magnitude,
    check_probability,
    check_real,
    check_weights,
)
from pm_birl.errors import ParameterError, WorldError


def test_check_real_takes_finite_numbers_and_bounds():
    assert check_real("x", 2) == 2.0 and isinstance(check_real("x", 2), float)
    assert check_real("x", np.float32(0.5), lower=0, strict=True) == 0.5
    assert check_real("x", 0, lower=0) == 0.0
    for bad in (True, "1", None, math.nan, math.inf, np.array([1.0])):
        with pytest.raises(ParameterError, match=r"`x` must be a finite number, got"):
            check_real("x", bad)
    with pytest.raises(WorldError, match=r"`r` must be a finite number > 0, got 0"):
        check_real("r", 0, lower=0, strict=True, error=WorldError)
    with pytest.raises(ParameterError, match=r"`r` must be a finite number >= 1, got 0.5"):
        check_real("r", 0.5, lower=1)


def test_check_probability_ends_open_as_asked():
    assert check_probability("p", 0) == 0.0 and check_probability("p", 1) == 1.0
    assert check_probability("p", np.float64(0.25), open_low=True) == 0.25
    with pytest.raises(ParameterError, match=r"`p` must lie in \(0, 1\], got 0"):
        check_probability("p", 0, open_low=True)
    with pytest.raises(ParameterError, match=r"`p` must lie in \[0, 1\), got 1"):
        check_probability("p", 1, open_high=True)
    with pytest.raises(ParameterError, match=r"`p` must lie in \[0, 1\], got nan"):
        check_probability("p", math.nan)
    with pytest.raises(WorldError, match=r"`p` must be a number in \[0, 1\], got True"):
        check_probability("p", True, error=WorldError)


def test_check_magnitude_names_the_value_index_and_bound():
    assert check_magnitude("x", MAX_MAGNITUDE) == MAX_MAGNITUDE
    with pytest.raises(
        ParameterError, match=r"`x` = -2e\+50 is too large: magnitudes must be <= 1e\+50"
    ):
        check_magnitude("x", -2e50)
    with pytest.raises(WorldError, match=r"`a`\[1, 0\] = 1e\+306 is too large"):
        check_magnitude("a", np.array([[0.0, 1.0], [1e306, 0.0]]), error=WorldError)


def test_weights_too_large_for_a_finite_q_are_refused():
    # issue 9: weights of 1e306 overflowed Q* silently (planning, demonstrate, metrics)
    import pm_birl

    world = pm_birl.GridWorld(size=3, n_features=2)
    with pytest.raises(ParameterError, match=r"`w`\[0\] = 1e\+306 is too large"):
        check_weights("w", [1e306, 0.0], ["f0", "f1"])
    with pytest.raises(ParameterError, match=r"`w`\[1\] = 1e\+306 is too large"):
        pm_birl.optimal_q(world, np.array([0.0, 1e306]))
    with pytest.raises(ParameterError, match=r"`w`\[1\] = 1e\+306 is too large"):
        pm_birl.demonstrate(world, np.array([0.0, 1e306]), rng=0)


def test_check_weights_returns_a_writable_copy():
    w = np.array([0.5, -1.0])
    w.setflags(write=False)  # as an experiment's w_true is
    out = check_weights("w", w, ["f0", "f1"])
    assert out.flags.writeable and out.flags.c_contiguous and out.dtype == np.float64
    assert not np.shares_memory(out, w)
    np.testing.assert_array_equal(out, w)


def test_a_read_only_w_compiles_no_second_planner_kernel():
    # numba types a read-only array as another type: without the copy, the planner's
    # kernels would compile once more for a read-only w (the demo's w_true)
    import pm_birl
    from pm_birl.planning import kernels

    world = pm_birl.GridWorld(size=3, n_features=2, seed=0)
    w = np.array([0.3, -0.7])
    pm_birl.optimal_q(world, w)
    n = len(kernels.policy_iteration.signatures)
    w.setflags(write=False)
    pm_birl.optimal_q(world, w)
    assert len(kernels.policy_iteration.signatures) == n
    assert all(sig[1].mutable for sig in kernels.policy_iteration.signatures)
