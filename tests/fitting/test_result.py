"""FitResult and :func:`as_datatree`, the one coercion of a fit result to its DataTree."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

import pm_birl
from pm_birl.fitting.result import FitResult, as_datatree


def _tree() -> xr.DataTree:
    post = xr.Dataset(
        {"w": (("chain", "draw", "feature"), np.zeros((2, 3, 4)))},
        coords={"feature": ["a", "b", "c", "d"]},
    )
    return xr.DataTree.from_dict({"posterior": post})


def test_as_datatree_accepts_a_datatree_a_fit_result_and_an_idata_holder():
    tree = _tree()
    assert as_datatree(tree) is tree
    assert as_datatree(FitResult(tree, None, "map", 1.0)) is tree

    class Holder:
        idata = tree

    assert as_datatree(Holder()) is tree


@pytest.mark.parametrize(
    ("value", "shown"),
    [
        ({"posterior": 1}, "builtins.dict"),
        (np.zeros((10, 4)), "numpy.ndarray"),
        (xr.Dataset(), "single group"),
    ],
)
def test_as_datatree_names_the_argument_the_type_and_the_accepted_forms(value, shown):
    with pytest.raises(pm_birl.ParameterError) as err:
        as_datatree(value, arg="idata")
    msg = str(err.value)
    assert msg.startswith("`idata` must be")
    assert shown in msg
    assert "FitResult" in msg and "DataTree" in msg
    assert len(msg) < 400
