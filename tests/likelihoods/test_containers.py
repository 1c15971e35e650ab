"""Raw ``pm.set_data`` into a pm_birl model raises a named error (issue 9).

``pm.set_data`` passes an array with a NaN entry on as a masked array, which numba cannot
take: before :mod:`pm_birl.likelihoods.containers` the next logp call died in numba's
argument typing (``NumbaTypeError: Unsupported array type: numpy.ma.MaskedArray``), before
any of the package's checks could run.
"""

from __future__ import annotations

import numpy as np
import pymc as pm
import pytest
from pymc.model.fgraph import clone_model

import pm_birl
from pm_birl.errors import DemonstrationError, WorldError
from pm_birl.likelihoods.containers import CheckedData, PairData, WorldData

WORLD = pm_birl.GridWorld(size=3, n_features=2, seed=0)
DEMOS = pm_birl.demonstrate(WORLD, [1.0, -1.0], rng=0)


@pytest.fixture
def model():
    return pm_birl.boltzmann_model(WORLD, DEMOS)


def _nan_at(array, index):
    bad = np.array(array, dtype=float)
    bad[index] = np.nan
    return bad


@pytest.mark.parametrize(
    ("name", "value", "error", "match"),
    [
        ("features", _nan_at(WORLD.mdp.features, (1, 0, 1)), WorldError, r"features\[1, 0, 1\]"),
        ("transition_probs", _nan_at(WORLD.mdp.probs, 4), WorldError, r"transition_probs\[4\]"),
        ("demo_state", _nan_at(DEMOS.states, 2), DemonstrationError, r"demo_state\[2\]"),
        ("demo_state", DEMOS.states + 0.5, DemonstrationError, r"dtype int(32|64) .*got float64"),
        ("action_mask", WORLD.mdp.action_mask.astype(float), WorldError, "dtype bool"),
    ],
)  # fmt: skip
def test_raw_set_data_of_a_value_the_data_cannot_take(model, name, value, error, match):
    f = model.compile_logp()
    point = model.initial_point()
    before = f(point)
    old = model[name].get_value().copy()
    with pytest.raises(error, match=match), model:
        pm.set_data({name: value})
    assert np.array_equal(model[name].get_value(), old)  # unchanged
    assert f(point) == before


def test_a_masked_array_with_nothing_masked_is_its_data(model):
    f = model.compile_logp()
    point = model.initial_point()
    before = f(point)
    model["features"].set_value(np.ma.MaskedArray(WORLD.mdp.features, mask=False))
    assert type(model["features"].get_value()) is np.ndarray
    assert f(point) == before


def test_a_plain_nan_reaches_the_op_check(model):
    """Not masked (``set_value`` directly, as nutpie's ``with_data`` does): the Op names it."""
    f = model.compile_logp()
    model["features"].set_value(_nan_at(WORLD.mdp.features, (2, 3, 0)))
    with pytest.raises(WorldError, match=r"features\[2, 3, 0\] is NaN"):
        f(model.initial_point())


@pytest.mark.parametrize("clone", [lambda m: m.copy(), clone_model, lambda m: pm.do(m, {})])
def test_clones_keep_the_checked_data(model, clone):
    other = clone(model)
    kinds = {v.name: type(v) for v in other.data_vars}
    assert kinds["features"] is WorldData and kinds["demo_state"] is PairData
    with pytest.raises(WorldError, match=r"transition_probs\[0\]"), other:
        pm.set_data({"transition_probs": _nan_at(WORLD.mdp.probs, 0)})


@pytest.mark.parametrize(
    "build",
    [
        lambda: pm_birl.boltzmann_model(WORLD, DEMOS),
        lambda: pm_birl.trajectory_model(WORLD, DEMOS, DEMOS),
        lambda: pm_birl.preference_model(
            WORLD,
            pm_birl.Preferences(WORLD, [[(0, 1), (1, 1)], [(2, 0)]], [(0, 1)]),
        ),
    ],
)
def test_every_builder_registers_checked_data(build):
    model = build()
    assert all(isinstance(v, CheckedData) for v in model.data_vars)
