"""The uniformity tests: calibrated under the null, powerful against shapes SBC shows."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from pm_birl.errors import ParameterError
from pm_birl.experiments.calibration.uniformity import (
    chi_square,
    ecdf_band,
    ecdf_test,
    holm,
    uniformity,
)


def test_ecdf_and_chi_square_p_values_are_uniform_under_the_null():
    rng = np.random.default_rng(0)
    p_e = np.array([ecdf_test(rng.uniform(size=60)) for _ in range(300)])
    p_c = np.array([chi_square(rng.uniform(size=60), bins=6)[1] for _ in range(300)])
    for p in (p_e, p_c):
        assert 0.02 <= np.mean(p < 0.1) <= 0.2
        assert 0.35 <= np.mean(p < 0.5) <= 0.65


@pytest.mark.parametrize(
    "bad",
    [lambda u: u**2, lambda u: 0.5 + 0.25 * (u - 0.5), lambda u: np.where(u < 0.5, u / 4, u)],
    ids=["shifted", "too-narrow", "hole"],
)
def test_non_uniform_values_are_caught(bad):
    u = bad(np.random.default_rng(1).uniform(size=200))
    assert ecdf_test(u) < 0.01 or chi_square(u, bins=10)[1] < 0.01


def test_ecdf_band_holds_a_uniform_ecdf_most_of_the_time():
    rng = np.random.default_rng(2)
    z, lo, hi = ecdf_band(50, prob=0.9)
    inside = 0
    for _ in range(300):
        f = np.searchsorted(np.sort(rng.uniform(size=50)), z, side="right") / 50
        inside += bool(np.all((f >= lo - 1e-12) & (f <= hi + 1e-12)))
    assert 0.8 <= inside / 300 <= 0.97


def test_holm():
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03]), [0.03, 0.06, 0.06])
    np.testing.assert_allclose(holm([0.5, 0.01, 0.02]), [0.5, 0.03, 0.04])
    np.testing.assert_allclose(holm([0.5, 0.9]), [1.0, 1.0])


def test_uniformity_dataset_and_verdict():
    rng = np.random.default_rng(3)
    u = rng.uniform(size=(100, 3))
    u[:, 2] = u[:, 2] ** 3
    pit = xr.DataArray(u, dims=("simulation", "quantity"),
                       coords={"quantity": ["a", "b", "c"]})  # fmt: skip
    ds = uniformity(pit, bins=10)
    assert ds.attrs["verdict"] == "fail"
    assert list(ds["rejected"].values) == [False, False, True]
    assert set(ds.data_vars) == {"chi2", "p_chi2", "p_ecdf", "p_value", "p_holm", "rejected"}
    assert uniformity(pit.isel(quantity=[0, 1]), bins=10).attrs["verdict"] == "pass"


def test_bad_input():
    with pytest.raises(ParameterError, match="`alpha`"):
        uniformity(xr.DataArray(np.full((5, 1), 0.5), dims=("simulation", "quantity")),
                   bins=5, alpha=2.0)  # fmt: skip
    with pytest.raises(ParameterError, match="PIT values"):
        ecdf_test([0.5, 1.5])
