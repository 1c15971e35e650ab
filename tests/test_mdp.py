"""CompiledMDP: validation of every array (a WorldError naming the culprit) and views."""

import numpy as np
import pytest
import xarray as xr

from pm_birl import WorldError
from pm_birl.mdp import ROW_SUM_TOL, CompiledMDP
from pm_birl.testing import dense_transitions


def base(**overrides):
    """A valid 3-state, 2-action, 2-feature MDP as keyword arguments.

    State 0: action 0 -> {0: 0.3, 1: 0.7}, action 1 -> {2: 1.0}.
    State 1: action 0 -> {0: 1.0}, action 1 unavailable.
    State 2: terminal, both rows empty.
    """
    kwargs = dict(
        indptr=np.array([0, 2, 3, 4, 4, 4, 4], dtype=np.int64),
        indices=np.array([0, 1, 2, 0], dtype=np.int64),
        probs=np.array([0.3, 0.7, 1.0, 1.0]),
        features=np.arange(12, dtype=np.float64).reshape(3, 2, 2) / 10,
        discount=0.9,
        action_mask=np.array([[True, True], [True, False], [True, True]]),
        terminal=np.array([False, False, True]),
        feature_names=("speed", "risk"),
    )
    kwargs.update(overrides)
    return kwargs


def refused(match, **overrides):
    with pytest.raises(WorldError, match=match) as info:
        CompiledMDP(**base(**overrides))
    assert isinstance(info.value, ValueError)
    return str(info.value)


def test_a_valid_mdp_and_its_shapes():
    mdp = CompiledMDP(**base())
    assert (mdp.n_states, mdp.n_actions, mdp.n_features, mdp.nnz) == (3, 2, 2, 4)
    assert mdp.discount == 0.9 and isinstance(mdp.discount, float)
    assert mdp.feature_names == ("speed", "risk")
    np.testing.assert_array_equal(mdp.start_states, [0, 1])  # the non-terminal states
    for name in ("indptr", "indices", "start_states"):
        assert getattr(mdp, name).dtype == np.int64
    assert mdp.probs.dtype == mdp.features.dtype == np.float64
    text = repr(mdp)
    assert "n_states=3" in text and "nnz=4" in text and "n_terminal=1" in text


def test_defaults_all_actions_no_terminals_generated_names():
    mdp = CompiledMDP(
        indptr=np.array([0, 1, 2]),
        indices=np.array([1, 0]),
        probs=np.array([1.0, 1.0]),
        features=np.zeros((2, 1, 3)),
        discount=0,
    )
    assert mdp.action_mask.all() and mdp.action_mask.shape == (2, 1)
    assert not mdp.terminal.any() and mdp.terminal.shape == (2,)
    assert mdp.feature_names == ("f0", "f1", "f2")
    np.testing.assert_array_equal(mdp.start_states, [0, 1])
    assert mdp.discount == 0.0


def test_int32_and_list_inputs_are_converted():
    kw = base(
        indptr=[0, 2, 3, 4, 4, 4, 4],
        indices=np.array([0, 1, 2, 0], dtype=np.int32),
        probs=[0.3, 0.7, 1.0, 1.0],
        features=base()["features"].tolist(),
    )
    mdp = CompiledMDP(**kw)
    assert mdp.indptr.dtype == mdp.indices.dtype == np.int64
    np.testing.assert_array_equal(mdp.indices, [0, 1, 2, 0])


# --- bad features and probabilities ---------------------------------------------------------


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_features_are_refused(value):
    features = base()["features"].copy()
    features[1, 0, 1] = value
    msg = refused("`features` must be finite", features=features)
    assert "[1, 0, 1]" in msg


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_non_finite_probabilities_are_refused(value):
    msg = refused("`probs` must be finite", probs=np.array([0.3, value, 1.0, 1.0]))
    assert "probs[1]" in msg


def test_a_negative_probability_is_refused_and_located():
    refused(r"P\[s=0, a=0, s'=1\] = -0.3 is negative", probs=np.array([1.3, -0.3, 1.0, 1.0]))


@pytest.mark.parametrize("p", [0.6, 0.8, 1.0 + 1e-6])
def test_a_row_that_does_not_sum_to_one_is_refused(p):
    refused(r"transition row P\[s=0, a=0, :\] sums to", probs=np.array([0.3, p, 1.0, 1.0]))


def test_row_sum_tolerance():
    CompiledMDP(**base(probs=np.array([0.3, 0.7 + ROW_SUM_TOL / 10, 1.0, 1.0])))
    refused("sums to", probs=np.array([0.3, 0.7 + ROW_SUM_TOL * 10, 1.0, 1.0]))


def test_features_of_the_wrong_rank_or_empty():
    refused(r"`features` must be a 3-D array", features=np.zeros((3, 2)))
    refused(r"`features` must have shape \(S, A, K\)", features=np.zeros((3, 2, 0)))
    refused("`features` must be an array of real numbers", features=[["a"]])


# --- graph structure ------------------------------------------------------------------------


def test_a_non_terminal_state_without_an_available_action_is_refused():
    kw = base(
        action_mask=np.array([[True, True], [False, False], [True, True]]),
        indptr=np.array([0, 2, 3, 3, 3, 3, 3]),
        indices=np.array([0, 1, 2]),
        probs=np.array([0.3, 0.7, 1.0]),
    )
    with pytest.raises(WorldError, match="state 1 has no outgoing edge"):
        CompiledMDP(**kw)
    kw["terminal"] = np.array([False, True, True])  # as a goal the same state is fine
    assert CompiledMDP(**kw).terminal[1]


def test_a_world_whose_every_state_is_terminal_is_refused():
    # issue 9: such a world was accepted and `demonstrate` then failed in numpy
    kw = base(
        terminal=np.ones(3, dtype=bool),
        action_mask=np.zeros((3, 2), dtype=bool),
        indptr=np.zeros(7, dtype=np.int64),
        indices=np.zeros(0, dtype=np.int64),
        probs=np.zeros(0),
    )
    with pytest.raises(WorldError, match=r"`terminal` marks all 3 states terminal.*non-terminal"):
        CompiledMDP(**kw)


@pytest.mark.parametrize("value", [1e306, -1e51])
def test_features_too_large_for_a_finite_q_are_refused(value):
    # issue 9: features of 1e306 overflowed Q* silently
    features = base()["features"].copy()
    features[1, 0, 1] = value
    with pytest.raises(
        WorldError, match=r"`features`\[1, 0, 1\] = .* is too large: magnitudes must be <= 1e\+50"
    ):
        CompiledMDP(**base(features=features))
    features[1, 0, 1] = 1e50  # the bound itself is fine
    assert CompiledMDP(**base(features=features)).features[1, 0, 1] == 1e50


@pytest.mark.parametrize("bad", [3, 7, -1])
def test_a_successor_index_out_of_range_is_refused(bad):
    msg = refused(rf"`indices`\[2\] = {bad} is not a state", indices=np.array([0, 1, bad, 0]))
    assert "0 <= s' < 3" in msg


def test_float_or_malformed_indptr_is_refused():
    refused("`indptr` must be an integer array", indptr=np.array([0, 2, 3, 4, 4, 4, 4.0]))
    refused("`indptr` must be an integer array", indptr=np.array([[0, 2, 3, 4, 4, 4, 4]]))
    refused("`indptr` must start at 0", indptr=np.array([1, 2, 3, 4, 4, 4, 4]))
    refused("`indptr` must start at 0 and never decrease", indptr=np.array([0, 3, 2, 4, 4, 4, 4]))


def test_a_decreasing_unsigned_indptr_is_refused():
    # regression: np.diff of an unsigned array wraps around instead of going negative
    indptr = np.array([0, 3, 2, 4, 4, 4, 4], dtype=np.uint64)
    refused("`indptr` must start at 0 and never decrease", indptr=indptr)
    ok = CompiledMDP(**base(indptr=np.array([0, 2, 3, 4, 4, 4, 4], dtype=np.uint32)))
    assert ok.indptr.dtype == np.int64


def test_float_indices_are_refused():
    refused("`indices` must be an integer array", indices=np.array([0.0, 1.0, 2.0, 0.0]))


def test_shape_mismatches_are_refused():
    # features imply S * A = 8 rows, indptr has 6
    refused(
        r"`indptr` must be an integer array of shape \(S \* A \+ 1,\) = \(9,\)",
        features=np.zeros((4, 2, 2)),
        action_mask=None,
        terminal=None,
    )
    refused(
        r"`indptr` must be an integer array of shape \(S \* A \+ 1,\) = \(7,\)",
        indptr=np.array([0, 2, 3, 4, 4, 4]),
    )
    refused(
        r"`indices` must be an integer array of shape \(indptr\[-1\],\) = \(4,\)",
        indices=np.array([0, 1, 2]),
    )
    refused(r"`probs` must have shape \(4,\) like `indices`", probs=np.array([0.3, 0.7, 1.0]))
    refused("`probs` must be a 1-D array", probs=np.array([[0.3, 0.7, 1.0, 1.0]]))
    refused(
        r"`action_mask` must be a boolean array of shape \(S, A\) = \(3, 2\)",
        action_mask=np.ones((2, 3), dtype=bool),
    )
    refused("`action_mask` must be a boolean array", action_mask=np.ones((3, 2), dtype=int))
    refused(
        r"`terminal` must be a boolean array of shape \(S,\) = \(3,\)",
        terminal=np.zeros(2, dtype=bool),
    )
    refused("`terminal` must be a boolean array", terminal=np.array([0, 0, 1]))


@pytest.mark.parametrize("discount", [-0.1, 1.0, 1.5, "abc", np.nan, None])
def test_a_discount_outside_zero_one_is_refused(discount):
    refused(r"`discount` must (be a number in|lie in) \[0, 1\)", discount=discount)


@pytest.mark.parametrize(
    "names", [("a", "a"), ("a",), ("a", "b", "c"), ("a", 3)], ids=["dup", "short", "long", "int"]
)
def test_bad_feature_names_are_refused(names):
    refused("`feature_names` must be 2 distinct strings", feature_names=names)


def test_rows_of_unavailable_or_terminal_pairs_must_be_empty():
    # a transition on the unavailable pair (1, 1)
    msg = refused(
        r"P\[s=1, a=1, :\] has 1 entries but the pair is unavailable",
        indptr=np.array([0, 2, 3, 4, 5, 5, 5]),
        indices=np.array([0, 1, 2, 0, 0]),
        probs=np.array([0.3, 0.7, 1.0, 1.0, 1.0]),
    )
    assert "must be empty" in msg
    # a transition out of the terminal state 2
    refused(
        r"P\[s=2, a=0, :\] has 1 entries but the pair is terminal",
        indptr=np.array([0, 2, 3, 4, 4, 5, 5]),
        indices=np.array([0, 1, 2, 0, 0]),
        probs=np.array([0.3, 0.7, 1.0, 1.0, 1.0]),
    )


def test_bad_start_states_are_refused():
    refused(r"`start_states`\[1\] = 3 is not a state", start_states=np.array([0, 3]))
    refused("`start_states` must be a non-empty 1-D integer array", start_states=np.array([]))
    refused("`start_states` must be a non-empty 1-D integer array", start_states=np.array([0.0]))
    mdp = CompiledMDP(**base(start_states=np.array([1], dtype=np.int32)))
    np.testing.assert_array_equal(mdp.start_states, [1])


# --- immutability and views -----------------------------------------------------------------

ARRAYS = ("indptr", "indices", "probs", "features", "action_mask", "terminal", "start_states")


def test_arrays_are_read_only():
    mdp = CompiledMDP(**base())
    for name in ARRAYS:
        arr = getattr(mdp, name)
        assert not arr.flags.writeable, name
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = arr[0]
    with pytest.raises(AttributeError):
        mdp.discount = 0.5


def test_the_callers_arrays_are_neither_frozen_nor_aliased():
    # regression: the MDP froze and kept the caller's own arrays when no conversion was needed
    kw = base(start_states=np.array([0, 1], dtype=np.int64))
    mdp = CompiledMDP(**kw)
    for name in ARRAYS:
        assert kw[name].flags.writeable, name
        assert not np.shares_memory(kw[name], getattr(mdp, name)), name
    kw["features"][0, 0, 0] = 99.0
    kw["probs"][0] = 5.0
    assert mdp.features[0, 0, 0] == 0.0 and mdp.probs[0] == 0.3


def test_features_xarray_has_named_dims_and_coords():
    mdp = CompiledMDP(**base())
    da = mdp.features_xarray()
    assert isinstance(da, xr.DataArray)
    assert da.dims == ("state", "action", "feature")
    assert list(da.coords["feature"].values) == ["speed", "risk"]
    np.testing.assert_array_equal(da.coords["state"], [0, 1, 2])
    np.testing.assert_array_equal(da.coords["action"], [0, 1])
    np.testing.assert_array_equal(da.values, mdp.features)
    assert da.sel(feature="risk", state=2, action=1).item() == mdp.features[2, 1, 1]


def test_transition_matrix_and_reward():
    mdp = CompiledMDP(**base())
    P = mdp.transition_matrix()
    assert P.shape == (6, 3)
    assert mdp.transition_matrix() is P  # built once
    np.testing.assert_array_equal(P.toarray().reshape(3, 2, 3), dense_transitions(mdp))
    assert P[0, 1] == 0.7 and P[1, 2] == 1.0 and P[2, 0] == 1.0
    w = np.array([2.0, -1.0])
    np.testing.assert_allclose(mdp.reward(w), mdp.features @ w)
    with pytest.raises(WorldError, match=r"`w` must have shape \(2,\)"):
        mdp.reward([1.0, 2.0, 3.0])
    with pytest.raises(WorldError, match="`w` must be finite"):
        mdp.reward([1.0, np.nan])


def test_arrays_is_the_one_kernel_tuple():
    """``CompiledMDP.arrays``: the validated arrays, no copies, in MDPArrays' field order."""
    from pm_birl.mdp import MDPArrays

    mdp = CompiledMDP(**base())
    m = mdp.arrays
    assert isinstance(m, MDPArrays)
    assert m._fields == (
        "indptr", "indices", "probs", "features", "action_mask", "terminal", "discount",
    )  # fmt: skip
    for name in m._fields[:-1]:
        assert getattr(m, name) is getattr(mdp, name)
        assert not getattr(m, name).flags.writeable
    assert isinstance(m.discount, float) and m.discount == 0.9
    assert [a.dtype for a in m[:-1]] == [np.int64, np.int64, np.float64, np.float64, bool, bool]
