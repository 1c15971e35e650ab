"""The world checks inside the ``OptimalQ`` Op (issue 9): every path raises a named error.

The Op's inputs are the world arrays, which ``pm.set_data`` or nutpie's ``with_data`` can
replace without any builder's validation; the Op checks their shapes (constant time) and,
whenever the world is not already in the cache, their contents
(:func:`pm_birl.planning.checks.check_world`), in Python (``perform``) and numba modes,
cached or not.
"""

from __future__ import annotations

import numpy as np
import pytensor
import pytensor.tensor as pt
import pytest

import pm_birl
from pm_birl.errors import WorldError
from pm_birl.ops.optimal_q import OptimalQ
from pm_birl.planning.checks import check_world

WORLD = pm_birl.GridWorld(size=4, n_features=2, seed=0)
W = np.array([0.5, -1.0])
NAMES = ("features", "indptr", "indices", "probs", "action_mask", "terminal")


def _arrays():
    m = WORLD.mdp
    return {n: getattr(m, n).copy() for n in NAMES}


def _bad(kind):
    a = _arrays()
    if kind == "index":
        a["indices"][3] = 16
    elif kind == "negative_index":
        a["indices"][0] = -1
    elif kind == "indptr_order":
        a["indptr"][5] = a["indptr"][4] - 1
    elif kind == "indptr_end":
        a["indptr"][-1] += 1
    elif kind == "nan_prob":
        a["probs"][2] = np.nan
    elif kind == "negative_prob":
        a["probs"][0] = -0.5
    elif kind == "row_sum":
        a["probs"] = a["probs"] * 1.5
    elif kind == "nan_feature":
        a["features"][1, 0, 0] = np.nan
    elif kind == "short_indptr":
        a["indptr"] = a["indptr"][:-1]
    elif kind == "short_probs":
        a["probs"] = a["probs"][:-1]
    elif kind == "short_terminal":
        a["terminal"] = a["terminal"][:-1]
    elif kind == "huge_feature":
        a["features"][2, 1, 1] = 1e51  # finite, but Q* of such features overflows
    elif kind == "dead_state":
        _empty_rows(a, 5)
        a["action_mask"][5] = False
    elif kind == "all_terminal":
        for s in range(len(a["terminal"])):
            _empty_rows(a, s)
        a["action_mask"][:] = False
        a["terminal"][:] = True
    return a


def _empty_rows(a, s):
    """Remove the transition rows of state ``s`` from the CSR arrays ``a``, in place."""
    n_actions = a["action_mask"].shape[1]
    lo, hi = a["indptr"][s * n_actions], a["indptr"][(s + 1) * n_actions]
    a["indices"] = np.delete(a["indices"], np.s_[lo:hi])
    a["probs"] = np.delete(a["probs"], np.s_[lo:hi])
    a["indptr"][s * n_actions + 1 : (s + 1) * n_actions + 1] = lo
    a["indptr"][(s + 1) * n_actions + 1 :] -= hi - lo


MATCH = {
    "index": r"transition_indices\[3\] is outside \[0, S\) = \[0, 16\)",
    "negative_index": r"transition_indices\[0\]",
    "indptr_order": r"transition_indptr\[5\] is below",
    "indptr_end": r"transition_indptr\[64\] must be",
    "nan_prob": r"transition_probs\[2\]",
    "negative_prob": r"transition_probs\[0\]",
    "row_sum": r"P\[s=0, a=0, :\] does not sum to 1",
    "nan_feature": r"features\[1, 0, 0\]",
    "short_indptr": r"transition_indptr has length 64; it must be S \* A \+ 1 = 65",
    "short_probs": r"transition_probs has length",
    "short_terminal": r"terminal has length 15; it must be S = 16",
    "huge_feature": r"features\[2, 1, 1\] is NaN, infinite or of magnitude above MAX_MAGNITUDE",
    "dead_state": r"state 5 is not terminal but has no available action",
    "all_terminal": r"terminal marks all 16 states terminal",
}


def _function(mode, cache):
    inputs = [
        pt.tensor3("features"), pt.lvector("indptr"), pt.lvector("indices"), pt.dvector("probs"),
        pt.tensor("action_mask", dtype="bool", shape=(None, None)),
        pt.tensor("terminal", dtype="bool", shape=(None,)),
    ]  # fmt: skip
    w = pt.dvector("w")
    Q, psi = OptimalQ(WORLD.mdp.discount, cache=cache)(w, *inputs)
    return pytensor.function([w, *inputs], [Q, psi], mode=mode)


@pytest.fixture(scope="module", params=[("NUMBA", True), ("NUMBA", False), ("FAST_COMPILE", True)])
def f(request):
    return _function(*request.param)


def test_valid_world_passes(f):
    a = _arrays()
    Q, _ = f(W, *(a[n] for n in NAMES))
    assert np.isfinite(Q).all()
    assert check_world(WORLD.mdp.arrays) == 0


@pytest.mark.parametrize("kind", sorted(MATCH))
def test_bad_world_raises_named_error(f, kind):
    a = _bad(kind)
    with pytest.raises(WorldError, match=MATCH[kind]):
        f(W, *(a[n] for n in NAMES))
    good = _arrays()  # and the function still works on a good world afterwards
    Q, _ = f(W, *(good[n] for n in NAMES))
    assert np.isfinite(Q).all()
