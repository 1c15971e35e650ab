"""The shared number checks of pm_birl._validation."""

import math

import numpy as np
import pytest

from pm_birl._validation import check_probability, check_real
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
