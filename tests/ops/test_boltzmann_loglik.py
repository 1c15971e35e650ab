"""The Boltzmann log-likelihood Ops: values, gradient, checks, shapes, input types, backends."""

import numpy as np
import pytensor
import pytensor.tensor as pt
import pytest
from pytensor.compile.mode import Mode
from pytensor.gradient import NullTypeGradError, verify_grad
from pytensor.link.numba.dispatch.basic import numba_funcify_and_cache_key
from pytensor.link.numba.linker import NumbaLinker
from scipy.special import logsumexp

from pm_birl.errors import DemonstrationError, WorldError
from pm_birl.ops.boltzmann_loglik import (
    BoltzmannLoglik,
    BoltzmannLoglikGrad,
    DemonstrationCheck,
    boltzmann_loglik,
    checked_demonstrations,
)

PY_MODE = Mode(linker="py", optimizer="fast_run")
MODES = {"numba": None, "py": PY_MODE, "FAST_COMPILE": "FAST_COMPILE"}


def problem(S=7, A=3, D=11, *, rng=0):
    """Random ``Q (S, A)``, a mask with dropped actions and a row without any, and pairs
    at the available actions of the other rows."""
    rng = np.random.default_rng(rng)
    Q = rng.normal(size=(S, A))
    mask = rng.random((S, A)) < 0.7
    mask[np.arange(S), rng.integers(0, A, S)] = True  # every row keeps an action ...
    mask[S - 1] = False  # ... but the last, a dead state
    states = rng.integers(0, S - 1, D)
    actions = np.array([rng.choice(np.flatnonzero(mask[s])) for s in states])
    return Q, mask, states, actions


def reference(Q, beta, states, actions, mask):
    """``beta Q[s, a] - logsumexp_b beta Q[s, b]`` over the available ``b``, pair by pair."""
    out = []
    for s, a in zip(states, actions, strict=True):
        if not (0 <= a < Q.shape[1]) or not mask[s, a]:
            out.append(-np.inf)
        else:
            out.append(beta * Q[s, a] - logsumexp(beta * Q[s][mask[s]]))
    return np.array(out)


def loglik_fn(mode=None):
    Q, b = pt.matrix("Q"), pt.scalar("beta", dtype="float64")
    s, a = pt.vector("s", dtype="int64"), pt.vector("a", dtype="int64")
    m = pt.matrix("mask", dtype="bool")
    return pytensor.function([Q, b, s, a, m], boltzmann_loglik(Q, b, s, a, m), mode=mode)


# --- values -------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", sorted(MODES))
@pytest.mark.parametrize("D", [4, 11, 40], ids=lambda d: f"D{d}")  # D < S and D >= S
def test_values_match_the_reference(mode, D):
    Q, mask, states, actions = problem(S=9, A=4, D=D, rng=D)
    f = loglik_fn(MODES[mode])
    for beta in (0.3, 2.0, 7.5):
        got = f(Q, beta, states, actions, mask)
        assert got.shape == (D,) and np.isfinite(got).all()
        # atol: log of a sum near 1 in the reference keeps ~1e-16 absolute, not relative
        expected = reference(Q, beta, states, actions, mask)
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-14)


def test_near_certain_actions_keep_their_relative_precision():
    """``log P = -log1p(exp(-20)) ~ -2e-9``: exact to the last digits, not to 1e-16."""
    Q = np.array([[0.0, -20.0, -25.0], [1.0, 1.0, -40.0]])
    mask = np.ones((2, 3), dtype=bool)
    got = loglik_fn()(Q, 1.0, np.array([0, 1, 1]), np.array([0, 0, 1]), mask)
    exact = -np.log1p(np.exp(-20.0) + np.exp(-25.0))
    np.testing.assert_allclose(got[0], exact, rtol=1e-15)
    np.testing.assert_allclose(got[1:], -np.log1p(1.0 + np.exp(-41.0)), rtol=1e-15)


@pytest.mark.parametrize("mode", sorted(MODES))
def test_out_of_range_or_unavailable_actions_are_minus_inf(mode):
    Q, mask, states, actions = problem(S=6, A=3, D=8, rng=1)
    s_off = int(np.flatnonzero((~mask[:-1]).any(axis=1))[0])
    a_off = int(np.flatnonzero(~mask[s_off])[0])
    states = np.concatenate([states, [s_off, 0, 0, 5]])
    actions = np.concatenate([actions, [a_off, -1, 3, 0]])  # 5 is the dead state
    got = loglik_fn(MODES[mode])(Q, 1.5, states, actions, mask)
    assert np.isfinite(got[:8]).all()
    assert (got[8:] == -np.inf).all()
    np.testing.assert_allclose(
        got, reference(Q, 1.5, states, actions, mask), rtol=1e-12, atol=1e-14
    )


def test_finite_and_exact_where_a_probability_underflows():
    """``beta (max Q - Q[a]) >> 745``: exp underflows, the log-likelihood must not."""
    Q = np.array([[0.0, 1.0, -2.0], [3.0, 0.0, 0.5]])
    mask = np.ones((2, 3), dtype=bool)
    states, actions = np.array([0, 0, 1, 1]), np.array([2, 1, 1, 0])
    beta = 900.0
    got = loglik_fn()(Q, beta, states, actions, mask)
    assert np.isfinite(got).all()
    np.testing.assert_allclose(got, reference(Q, beta, states, actions, mask), rtol=1e-13)
    assert got[0] < -2000  # 900 * (1 - (-2)) = 2700
    Qs, bs = pt.matrix("Q"), pt.scalar("b", dtype="float64")
    total = boltzmann_loglik(Qs, bs, states, actions, mask).sum()
    g = pytensor.function([Qs, bs], pytensor.grad(total, [Qs, bs]))(Q, beta)
    assert all(np.isfinite(x).all() for x in g)


# --- gradient -----------------------------------------------------------------------------
@pytest.mark.parametrize("S, A, D", [(7, 3, 11), (9, 4, 5), (5, 2, 23)])
def test_verify_grad_at_non_square_sizes(S, A, D):
    Q, mask, states, actions = problem(S, A, D, rng=S * A + D)
    weights = np.random.default_rng(D).normal(size=D)  # a cotangent that is not all ones

    def f(Q_, beta_):
        return (weights * boltzmann_loglik(Q_, beta_, states, actions, mask)).sum()

    for beta in (0.4, 3.0):
        verify_grad(
            f, [Q, np.array(beta)], rng=np.random.default_rng(S), abs_tol=1e-7, rel_tol=1e-7
        )


def test_gradient_matches_the_closed_form_and_ignores_minus_inf_pairs():
    Q, mask, states, actions = problem(S=6, A=4, D=9, rng=3)
    beta = 1.7
    Qs, bs = pt.matrix("Q"), pt.scalar("b", dtype="float64")
    # one more pair, whose action is out of range: logp -inf, cotangent 1, no contribution
    bad_s, bad_a = np.concatenate([states, [0]]), np.concatenate([actions, [-3]])
    total = boltzmann_loglik(Qs, bs, bad_s, bad_a, mask).sum()
    gQ, gb = pytensor.function([Qs, bs], pytensor.grad(total, [Qs, bs]))(Q, beta)
    expected_Q = np.zeros_like(Q)
    expected_b = 0.0
    for s, a in zip(states, actions, strict=True):
        logits = np.where(mask[s], beta * Q[s], -np.inf)
        p = np.exp(logits - logsumexp(logits))
        expected_Q[s] += beta * ((np.arange(Q.shape[1]) == a) - p)
        expected_b += Q[s, a] - p @ np.where(mask[s], Q[s], 0.0)
    np.testing.assert_allclose(gQ, expected_Q, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(gb, expected_b, rtol=1e-12)
    assert (gQ[~mask] == 0).all()


def test_second_derivatives_are_not_implemented():
    Q, mask, states, actions = problem(rng=4)
    Qs = pt.matrix("Q")
    g = pytensor.grad(boltzmann_loglik(Qs, 1.0, states, actions, mask).sum(), Qs)
    with pytest.raises(NullTypeGradError):
        pytensor.grad(g.sum(), Qs)


def test_gradient_with_respect_to_integer_inputs_is_disconnected():
    Q, mask, states, actions = problem(rng=5)
    node = boltzmann_loglik(Q, 1.0, states, actions, mask).owner
    assert node.op.connection_pattern(node) == [[True], [True], [False], [False], [False]]


# --- the checks -------------------------------------------------------------------------------
def _world(S=6, A=3):
    mask = np.ones((S, A), dtype=bool)
    mask[1, 2] = False
    terminal = np.zeros(S, dtype=bool)
    terminal[S - 1] = True
    return mask, terminal


def check_fn(mode=None):
    s, a = pt.vector("s", dtype="int64"), pt.vector("a", dtype="int64")
    m, t = pt.matrix("m", dtype="bool"), pt.vector("t", dtype="bool")
    return pytensor.function([s, a, m, t], checked_demonstrations(s, a, m, t), mode=mode)


_BAD_PAIRS = [
    ("state-negative", [0, -1, 2], [0, 0, 0], r"demo_state\[1\] = -1 is not a state index"),
    ("state-too-large", [0, 6, 2], [0, 0, 0], r"demo_state\[1\] = 6 .*S = 6"),
    ("action-negative", [0, 1, 2], [0, -2, 0], r"demo_action\[1\] = -2 is not an action"),
    ("action-too-large", [0, 1, 2], [0, 0, 3], r"demo_action\[2\] = 3 .*A = 3"),
    ("terminal", [0, 5, 2], [0, 0, 0], r"demo_state\[1\] = 5 is a terminal state"),
    ("unavailable", [0, 1, 2], [0, 2, 0], r"demo_action\[1\] = 2 is not available .*= 1"),
    # a bad state anywhere is named before an earlier bad action
    ("states-first", [0, 1, 9], [0, 2, 0], r"demo_state\[2\] = 9"),
]


@pytest.mark.parametrize("mode", sorted(MODES))
@pytest.mark.parametrize("case", _BAD_PAIRS, ids=lambda c: c[0])
def test_bad_pairs_raise_a_named_error_in_every_mode(mode, case):
    _, states, actions, match = case
    mask, terminal = _world()
    f = check_fn(MODES[mode])
    with pytest.raises(DemonstrationError, match=match) as info:
        f(np.array(states), np.array(actions), mask, terminal)
    assert "pm_birl.swap_data" in str(info.value)


@pytest.mark.parametrize("mode", sorted(MODES))
def test_good_pairs_pass_the_check_unchanged(mode):
    mask, terminal = _world()
    states, actions = np.array([0, 1, 1, 4]), np.array([2, 0, 1, 2])
    out = check_fn(MODES[mode])(states, actions, mask, terminal)
    np.testing.assert_array_equal(out, states)


def test_the_check_refuses_mismatched_lengths():
    mask, terminal = _world()
    f = check_fn()
    with pytest.raises(DemonstrationError, match="demo_action has length 2"):
        f(np.array([0, 1, 2]), np.array([0, 0]), mask, terminal)
    with pytest.raises(WorldError, match="terminal has length 5"):
        f(np.array([0]), np.array([0]), mask, terminal[:5])


@pytest.mark.parametrize("mode", sorted(MODES))
def test_loglik_refuses_states_out_of_range(mode):
    Q, mask, states, actions = problem(rng=6)
    f = loglik_fn(MODES[mode])
    for D in (3, 30):  # the path that marks the demonstrated states, and the dense one
        s = np.resize(states, D)
        a = np.resize(actions, D)
        s[-1] = Q.shape[0]
        with pytest.raises(DemonstrationError, match=rf"demo_state\[{D - 1}\] = 7"):
            f(Q, 1.0, s, a, mask)
    Qs = pt.matrix("Q")
    s = states.copy()
    s[0] = -4
    g = pytensor.function(
        [Qs], pytensor.grad(boltzmann_loglik(Qs, 1.0, s, actions, mask).sum(), Qs)
    )
    with pytest.raises(DemonstrationError, match=r"demo_state\[0\] = -4"):
        g(Q)


def test_loglik_refuses_mismatched_shapes():
    Q, mask, states, actions = problem(rng=7)
    f = loglik_fn()
    with pytest.raises(WorldError, match="action_mask has shape"):
        f(Q, 1.0, states, actions, mask[:, :2])
    with pytest.raises(DemonstrationError, match="demo_action has length"):
        f(Q, 1.0, states, actions[:-1], mask)


# --- shapes and input types -------------------------------------------------------------------
def test_infer_shape_needs_no_evaluation():
    Q, b = pt.matrix("Q"), pt.scalar("b", dtype="float64")
    s, a = pt.vector("s", dtype="int64"), pt.vector("a", dtype="int64")
    m = pt.matrix("m", dtype="bool")
    logp = boltzmann_loglik(Q, b, s, a, m)
    gQ, gb = pytensor.grad(logp.sum(), [Q, b])
    outs = [logp.shape, gQ.shape, gb.shape]
    shape = pytensor.function([Q, b, s, a, m], outs, on_unused_input="ignore")
    nodes = shape.maker.fgraph.apply_nodes
    assert not any(isinstance(n.op, BoltzmannLoglik | BoltzmannLoglikGrad) for n in nodes)
    # inputs that no Op could take (the mask's shape, states beyond S): none is evaluated
    got = shape(
        np.zeros((5, 3)), 1.0, np.full(8, 99), np.zeros(2, dtype=np.int64), np.ones((1, 1), bool)
    )
    assert [tuple(x) for x in got] == [(8,), (5, 3), ()]


def test_static_shapes_follow_the_inputs():
    Q, mask, states, actions = problem(S=7, A=3, D=11, rng=8)
    logp = boltzmann_loglik(Q, 2.0, states, actions, mask)
    assert logp.type.shape == (11,)
    gQ, gb = BoltzmannLoglikGrad()(np.ones(11), Q, 2.0, states, actions, mask)
    assert gQ.type.shape == (7, 3) and gb.type.shape == ()


def test_integer_inputs_keep_int32_and_int64_and_cast_narrower_ones():
    Q, mask, states, actions = problem(rng=9)
    for dtype, kept in (("int32", "int32"), ("int64", "int64"), ("int8", "int64")):
        node = boltzmann_loglik(Q, 1.0, states.astype(dtype), actions.astype(dtype), mask).owner
        assert node.inputs[2].type.dtype == kept and node.inputs[3].type.dtype == kept
    expected = reference(Q, 1.0, states, actions, mask)
    for dtype in ("int32", "uint8"):
        got = boltzmann_loglik(Q, 1.0, states.astype(dtype), actions.astype(dtype), mask).eval()
        np.testing.assert_allclose(got, expected, rtol=1e-12)


@pytest.mark.parametrize(
    "where, bad",
    [
        (0, np.zeros(3)),  # Q 1-D
        (1, np.ones(2)),  # beta not a scalar
        (2, np.zeros(4)),  # float states
        (3, np.zeros(4, dtype=np.uint64)),  # uint64 actions
        (4, np.ones((3, 2))),  # a float mask
    ],
)
def test_make_node_rejects_wrong_rank_and_dtype(where, bad):
    Q, mask, states, actions = problem(rng=10)
    args = [Q, np.array(1.0), states, actions, mask]
    args[where] = bad
    with pytest.raises(TypeError, match="BoltzmannLoglik"):
        boltzmann_loglik(*args)


# --- backends -------------------------------------------------------------------------------
def test_numba_graph_runs_no_python_perform(monkeypatch):
    Q, mask, states, actions = problem(rng=11)
    Qs, bs = pt.matrix("Q"), pt.scalar("b", dtype="float64")
    terminal = np.zeros(Q.shape[0], dtype=bool)
    checked = checked_demonstrations(states, actions, mask, terminal)
    logp = boltzmann_loglik(Qs, bs, checked, actions, mask)
    outs = [logp, *pytensor.grad(logp.sum(), [Qs, bs])]
    f = pytensor.function([Qs, bs], outs)
    assert isinstance(f.maker.linker, NumbaLinker), "numba is the default backend"
    performed = []
    for cls in (BoltzmannLoglik, BoltzmannLoglikGrad, DemonstrationCheck):
        original = cls.perform

        def counting(self, node, inputs, output_storage, _original=original):
            performed.append(self)
            return _original(self, node, inputs, output_storage)

        monkeypatch.setattr(cls, "perform", counting)
    expected = f(Q, 2.0)
    assert not performed, "the numba graph must not call the Python perform"
    g = pytensor.function([Qs, bs], outs, mode=PY_MODE)
    got = g(Q, 2.0)
    assert {type(op) for op in performed} == {
        BoltzmannLoglik,
        BoltzmannLoglikGrad,
        DemonstrationCheck,
    }
    for x, y in zip(got, expected, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-13, atol=1e-15)


def test_numba_implementations_have_disk_cache_keys():
    Q, mask, states, actions = problem(rng=12)
    logp = boltzmann_loglik(Q, 1.0, states, actions, mask)
    grad_node = BoltzmannLoglikGrad()(np.ones(len(states)), Q, 1.0, states, actions, mask)[0].owner
    check = checked_demonstrations(states, actions, mask, np.zeros(Q.shape[0], bool)).owner
    keys = [numba_funcify_and_cache_key(n.op, node=n)[1] for n in (logp.owner, grad_node, check)]
    assert all(isinstance(k, str) and k.startswith("pm_birl.") for k in keys)
    assert len(set(keys)) == 3
