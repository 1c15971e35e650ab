"""The OptimalQ Op: values, successor features, gradient, shapes, input types, backends."""

import warnings

import numpy as np
import pymc as pm
import pytensor
import pytensor.tensor as pt
import pytest
from pytensor.compile.mode import Mode
from pytensor.gradient import DisconnectedInputError, NullTypeGradError, verify_grad
from pytensor.link.numba.dispatch.basic import numba_funcify_and_cache_key
from pytensor.link.numba.linker import NumbaLinker

import pm_birl
from pm_birl.errors import WorldError
from pm_birl.mdp import CompiledMDP
from pm_birl.ops import OptimalQ, mdp_tensors, optimal_q, optimal_q_and_psi
from pm_birl.testing import dense_optimal_q, random_mdp, tie_free_weights

_INPUT_NAMES = ("w", "features", "indptr", "indices", "probs", "action_mask", "terminal")


# --- worlds -----------------------------------------------------------------------------
def chain_mdp(n_states=11, n_features=4, *, discount=0.9, rng=0) -> CompiledMDP:
    """A slippery corridor: actions left / stay / right, the last state terminal.

    Its ``I - discount P_pi`` is banded, so the planner's profile elimination (not LAPACK)
    solves it; the random MDPs below have wide profiles and go through LAPACK.
    """
    rng = np.random.default_rng(rng)
    S, A = n_states, 3
    terminal = np.zeros(S, dtype=bool)
    terminal[-1] = True
    mask = np.ones((S, A), dtype=bool)
    mask[0, 0] = False  # no "left" at the wall
    indptr, indices, probs = [0], [], []
    for s in range(S):
        for a in range(A):
            if mask[s, a] and not terminal[s]:
                target = min(max(s + a - 1, 0), S - 1)
                nxt = sorted({max(s - 1, 0), s, min(s + 1, S - 1), target})
                p = np.full(len(nxt), 0.1 / len(nxt))
                p[nxt.index(target)] += 0.9
                indices.extend(nxt)
                probs.extend(p.tolist())
            indptr.append(len(indices))
    return CompiledMDP(
        indptr=np.array(indptr, dtype=np.int64),
        indices=np.array(indices, dtype=np.int64),
        probs=np.array(probs),
        features=rng.normal(size=(S, A, n_features)),
        discount=discount,
        action_mask=mask,
        terminal=terminal,
    )


WORLDS = {
    "S7-A3-K5": lambda: random_mdp(7, 3, 5, n_terminal=1, drop_actions=True, rng=11),
    "S13-A2-K3": lambda: random_mdp(13, 2, 3, n_terminal=2, drop_actions=True, rng=12),
    "S10-A4-K6-full": lambda: random_mdp(10, 4, 6, successors=4, discount=0.95, rng=13),
    "chain-S11-A3-K4": lambda: chain_mdp(11, 4, rng=14),
}


def q_function(mdp, *, mode=None, **op_kwargs):
    """Compiled ``w -> (Q, psi)`` with the world's arrays as constants."""
    m = mdp_tensors(mdp)
    w = pt.vector("w", dtype="float64")
    op = OptimalQ(m.discount, **op_kwargs)
    Q, psi = op(w, m.features, m.indptr, m.indices, m.probs, m.action_mask, m.terminal)
    return pytensor.function([w], [Q, psi], mode=mode)


def symbolic_world():
    """Symbolic inputs for every array of a world, in the Op's order (after ``w``)."""
    return [
        pt.tensor3("features", dtype="float64"),
        pt.vector("indptr", dtype="int64"),
        pt.vector("indices", dtype="int64"),
        pt.vector("probs", dtype="float64"),
        pt.matrix("action_mask", dtype="bool"),
        pt.vector("terminal", dtype="bool"),
    ]


def world_arrays(mdp):
    return [mdp.features, mdp.indptr, mdp.indices, mdp.probs, mdp.action_mask, mdp.terminal]


def unavailable(mdp):
    """Pairs whose Q output is 0 by convention: unavailable actions and terminal states."""
    return ~mdp.action_mask | mdp.terminal[:, None]


# --- values -------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(WORLDS))
def test_q_matches_dense_reference_and_psi_reproduces_q(name):
    mdp = WORLDS[name]()
    assert mdp.terminal.any() or name.endswith("full")
    f = q_function(mdp)
    off = unavailable(mdp)
    for w in tie_free_weights(mdp, 5, rng=1):
        Q, psi = f(w)
        assert Q.shape == (mdp.n_states, mdp.n_actions)
        assert psi.shape == (mdp.n_states, mdp.n_actions, mdp.n_features)
        assert np.isfinite(Q).all() and np.isfinite(psi).all()
        ref = dense_optimal_q(mdp, w)
        np.testing.assert_allclose(Q[~off], ref[~off], rtol=0, atol=1e-8)
        assert (Q[off] == 0.0).all(), "Q must be 0 (not -inf) where no action is available"
        assert (psi[off] == 0.0).all()
        np.testing.assert_allclose(psi @ w, Q, rtol=0, atol=1e-10)


def test_iterative_evaluation_matches_dense_reference():
    """``dense_max_states`` below S sends the Op through Gauss-Seidel evaluation."""
    mdp = WORLDS["S13-A2-K3"]()
    f_iter = q_function(mdp, dense_max_states=4)
    off = unavailable(mdp)
    for w in tie_free_weights(mdp, 5, rng=2):
        Q, psi = f_iter(w)
        np.testing.assert_allclose(Q[~off], dense_optimal_q(mdp, w)[~off], rtol=0, atol=1e-8)
        assert (Q[off] == 0.0).all()
        np.testing.assert_allclose(psi @ w, Q, rtol=0, atol=1e-9)


def test_gridworld_with_goals_matches_dense_reference():
    world = pm_birl.GridWorld(size=5, n_features=3, slip=0.1, seed=3, goals=[(4, 4), 7])
    mdp = world.mdp
    f = q_function(mdp)
    off = unavailable(mdp)
    for w in tie_free_weights(mdp, 3, rng=3):
        Q, _ = f(w)
        np.testing.assert_allclose(Q[~off], dense_optimal_q(mdp, w)[~off], rtol=0, atol=1e-8)
        assert (Q[mdp.terminal] == 0.0).all()


# --- gradient -----------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["S7-A3-K5", "S13-A2-K3", "chain-S11-A3-K4"])
def test_verify_grad_at_tie_free_points(name):
    mdp = WORLDS[name]()
    for i, w in enumerate(tie_free_weights(mdp, 5, rng=4)):
        verify_grad(
            lambda w_: optimal_q(w_, mdp),
            [w],
            rng=np.random.default_rng(100 + i),
            abs_tol=1e-6,
            rel_tol=1e-6,
        )


def test_gradient_is_the_psi_contraction():
    mdp = WORLDS["S7-A3-K5"]()
    w = pt.vector("w")
    Q, psi = optimal_q_and_psi(w, mdp)
    C = np.random.default_rng(5).normal(size=(mdp.n_states, mdp.n_actions))
    f = pytensor.function([w], [pt.grad((Q * C).sum(), w), psi])
    for w0 in tie_free_weights(mdp, 3, rng=5):
        g, psi0 = f(w0)
        np.testing.assert_allclose(g, np.einsum("sa,sak->k", C, psi0), rtol=1e-12, atol=1e-12)


def test_gradient_with_cache_on_and_off_is_identical():
    mdp = WORLDS["S13-A2-K3"]()
    fns = {}
    for cache in (True, False):
        w = pt.vector("w")
        Q, psi = optimal_q_and_psi(w, mdp, cache=cache)
        cost = (Q * np.arange(Q.type.shape[1])).sum() + pt.sqr(Q).sum()
        fns[cache] = pytensor.function([w], [Q, psi, pt.grad(cost, w)])
    rng = np.random.default_rng(6)
    w0 = rng.normal(size=mdp.n_features)
    # a random walk with repeats and small steps: cache hits, warm-started misses, cold misses
    for step in range(40):
        w0 = (
            w0
            if step % 5 == 0
            else w0 + rng.normal(scale=[0.01, 0.3, 2.0][step % 3], size=w0.shape)
        )
        on, off = fns[True](w0), fns[False](w0)
        for a, b in zip(on, off, strict=True):
            np.testing.assert_array_equal(a, b)


def test_pullback_when_only_psi_is_used_is_zero():
    mdp = WORLDS["S7-A3-K5"]()
    w = pt.vector("w")
    Q, psi = optimal_q_and_psi(w, mdp)
    g_psi = pt.grad(psi.sum(), w)
    g_q = pt.grad(Q.sum(), w)
    g_both = pt.grad(Q.sum() + 3.0 * psi.sum(), w)
    f = pytensor.function([w], [g_psi, g_q, g_both])
    for w0 in tie_free_weights(mdp, 2, rng=7):
        gp, gq, gb = f(w0)
        assert gp.shape == (mdp.n_features,)
        np.testing.assert_array_equal(gp, np.zeros(mdp.n_features))
        np.testing.assert_allclose(gb, gq, rtol=1e-14)


def test_gradient_with_respect_to_the_world_is_not_implemented():
    mdp = WORLDS["S7-A3-K5"]()
    world = symbolic_world()
    w = pt.vector("w")
    Q = OptimalQ(mdp.discount)(w, *world)[0]
    with pytest.raises(NullTypeGradError, match="features"):
        pt.grad(Q.sum(), world[0])
    with pytest.raises(NullTypeGradError, match="transitions"):
        pt.grad(Q.sum(), world[3])
    # the integer and boolean structure is disconnected: an error by default, zeros if ignored
    for i in (1, 2, 4, 5):  # indptr, indices, action_mask, terminal
        with pytest.raises(DisconnectedInputError):
            pt.grad(Q.sum(), world[i])
    g = pt.grad(Q.sum(), world[1], disconnected_inputs="ignore")
    np.testing.assert_array_equal(g.eval({world[1]: mdp.indptr}), np.zeros(mdp.indptr.shape))


def test_non_contiguous_inputs():
    """Views (a transposed feature tensor, a strided w) reach the planner as their values."""
    mdp = WORLDS["S7-A3-K5"]()
    f_ref = q_function(mdp)
    w_full = pt.vector("w_full")
    feat_t = pt.tensor3("feat_t")  # (A, S, K)
    m = mdp_tensors(mdp)
    Q, psi = OptimalQ(mdp.discount)(
        w_full[::2], feat_t.transpose(1, 0, 2), m.indptr, m.indices, m.probs,
        m.action_mask, m.terminal,
    )  # fmt: skip
    for mode in (None, "FAST_COMPILE"):
        f = pytensor.function([w_full, feat_t], [Q, psi], mode=mode)
        for w0 in tie_free_weights(mdp, 2, rng=10):
            padded = np.zeros(2 * w0.size - 1)
            padded[::2] = w0
            got = f(padded, np.ascontiguousarray(mdp.features.transpose(1, 0, 2)))
            for a, b in zip(got, f_ref(w0), strict=True):
                np.testing.assert_array_equal(a, b)


# --- shapes ---------------------------------------------------------------------------------
@pytest.mark.parametrize("S, A, K", [(7, 3, 5), (13, 2, 3), (4, 6, 1)])
def test_infer_shape_needs_no_evaluation_of_the_op(S, A, K):
    w = pt.vector("w")
    world = symbolic_world()
    Q, psi = OptimalQ(0.9)(w, *world)
    assert Q.type.ndim == 2 and psi.type.ndim == 3
    f = pytensor.function([w, *world], [Q.shape, psi.shape], on_unused_input="ignore")
    assert not any(isinstance(n.op, OptimalQ) for n in f.maker.fgraph.apply_nodes)
    # garbage transitions: the Op would fail if it ran
    q_shape, psi_shape = f(
        np.zeros(K + 2),
        np.zeros((S, A, K)),
        np.zeros(1, dtype=np.int64),
        np.zeros(0, dtype=np.int64),
        np.zeros(0),
        np.zeros((1, 1), dtype=bool),
        np.zeros(0, dtype=bool),
    )
    assert tuple(q_shape) == (S, A) and tuple(psi_shape) == (S, A, K)


def test_static_shapes_follow_constant_features():
    mdp = WORLDS["S13-A2-K3"]()
    Q, psi = optimal_q_and_psi(pt.vector("w"), mdp)
    assert Q.type.shape == (13, 2)
    assert psi.type.shape == (13, 2, 3)


# --- input types ----------------------------------------------------------------------------
def _good_inputs(mdp):
    return [np.zeros(mdp.n_features), *world_arrays(mdp)]


@pytest.mark.parametrize(
    "name, bad",
    [
        ("w", np.zeros((2, 5))),
        ("features", np.zeros((7, 15))),
        ("indptr", None),  # float indptr, filled in below
        ("indptr", np.zeros((2, 11), dtype=np.int64)),
        ("indices", None),  # float indices
        ("probs", np.zeros((3, 3))),
        ("action_mask", np.zeros((7, 3))),  # float mask
        ("action_mask", np.zeros(21, dtype=bool)),
        ("terminal", np.zeros(7, dtype=np.int64)),
        ("w", np.zeros(5, dtype=np.complex128)),
    ],
)
def test_make_node_rejects_wrong_rank_and_dtype(name, bad):
    mdp = WORLDS["S7-A3-K5"]()
    inputs = _good_inputs(mdp)
    i = _INPUT_NAMES.index(name)
    if bad is None:
        bad = inputs[i].astype(np.float64)
    inputs[i] = bad
    with pytest.raises(TypeError, match=f"`{name}`"):
        OptimalQ(mdp.discount)(*inputs)


def test_make_node_rejects_wrong_number_of_inputs():
    mdp = WORLDS["S7-A3-K5"]()
    with pytest.raises(TypeError, match="takes 7 inputs"):
        OptimalQ(mdp.discount)(*_good_inputs(mdp)[:-1])


def test_make_node_casts_safe_dtypes():
    mdp = WORLDS["S7-A3-K5"]()
    w0 = tie_free_weights(mdp, 1, rng=8)[0]
    w = pt.vector("w", dtype="float32")
    Q, _ = OptimalQ(mdp.discount)(
        w,
        mdp.features.astype(np.float32),
        mdp.indptr.astype(np.int32),
        mdp.indices.astype(np.int32),
        mdp.probs,
        mdp.action_mask,
        mdp.terminal,
    )
    assert Q.type.dtype == "float64"
    node = Q.owner
    assert [inp.type.dtype for inp in node.inputs] == [
        "float64", "float64", "int64", "int64", "float64", "bool", "bool",
    ]  # fmt: skip
    f = pytensor.function([w], Q)
    off = unavailable(mdp)
    ref = dense_optimal_q(
        CompiledMDP(
            indptr=mdp.indptr,
            indices=mdp.indices,
            probs=mdp.probs,
            features=mdp.features.astype(np.float32).astype(np.float64),
            discount=mdp.discount,
            action_mask=mdp.action_mask,
            terminal=mdp.terminal,
        ),
        w0.astype(np.float32).astype(np.float64),
    )
    np.testing.assert_allclose(f(w0.astype(np.float32))[~off], ref[~off], atol=1e-8)


def test_discount_outside_unit_interval_is_refused():
    for bad in (1.0, -0.1, 1.5):
        with pytest.raises(WorldError, match=r"`discount` must lie in \[0, 1\)"):
            OptimalQ(bad)


# --- props --------------------------------------------------------------------------------
def test_props_distinguish_cache_on_and_off():
    on, off = OptimalQ(0.9), OptimalQ(0.9, cache=False)
    assert on == OptimalQ(0.9, cache=True) and hash(on) == hash(OptimalQ(0.9, cache=True))
    assert on != off and hash(on) != hash(off)
    assert on.cache is True and off.cache is False
    assert "cache=True" in str(on) and "cache=False" in str(off)
    assert OptimalQ(0.9) != OptimalQ(0.8)
    assert OptimalQ(0.9) != OptimalQ(0.9, dense_max_states=10)
    # ... and so do the numba implementations' disk-cache keys
    mdp = WORLDS["S7-A3-K5"]()
    nodes = [op(np.zeros(5), *world_arrays(mdp))[0].owner for op in (on, off)]
    keys = [numba_funcify_and_cache_key(n.op, node=n)[1] for n in nodes]
    assert keys[0] is not None and keys[1] is not None and keys[0] != keys[1]


def test_graphs_with_cache_on_and_off_are_not_merged():
    mdp = WORLDS["S7-A3-K5"]()
    w = pt.vector("w")
    q_on = optimal_q(w, mdp, cache=True)
    q_off = optimal_q(w, mdp, cache=False)
    f = pytensor.function([w], [q_on, q_off])
    ops = [n.op for n in f.maker.fgraph.apply_nodes if isinstance(n.op, OptimalQ)]
    assert sorted(op.cache for op in ops) == [False, True]


# --- backends -----------------------------------------------------------------------------
def _value_and_grad_fn(mdp, mode):
    w = pt.vector("w")
    Q, psi = optimal_q_and_psi(w, mdp)
    C = np.linspace(-1.0, 1.0, mdp.n_states * mdp.n_actions).reshape(mdp.n_states, mdp.n_actions)
    return pytensor.function([w], [Q, psi, pt.grad((C * Q).sum(), w)], mode=mode)


def test_numba_and_python_implementations_agree(monkeypatch):
    mdp = WORLDS["S13-A2-K3"]()
    f_numba = _value_and_grad_fn(mdp, None)
    assert isinstance(f_numba.maker.linker, NumbaLinker), "numba is the default backend"
    performed = []
    perform = OptimalQ.perform

    def counting_perform(self, node, inputs, output_storage):
        performed.append(self)
        return perform(self, node, inputs, output_storage)

    monkeypatch.setattr(OptimalQ, "perform", counting_perform)
    python_fns = {
        "FAST_COMPILE": _value_and_grad_fn(mdp, "FAST_COMPILE"),
        "py": _value_and_grad_fn(mdp, Mode(linker="py", optimizer="fast_run")),
        "cvm": _value_and_grad_fn(mdp, Mode(linker="cvm", optimizer="fast_run")),
    }
    n_before = len(performed)
    f_numba(np.ones(mdp.n_features))
    assert len(performed) == n_before, "the numba graph must not call the Python perform"
    for w0 in tie_free_weights(mdp, 4, rng=9):
        expected = f_numba(w0)
        for name, f in python_fns.items():
            n_before = len(performed)
            got = f(w0)
            assert len(performed) > n_before, f"{name} did not run the Python perform"
            for a, b in zip(got, expected, strict=True):
                np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12, err_msg=name)


def test_numba_compilation_has_no_object_mode_fallback(sample_kw):
    """A numba object-mode fallback warns "Numba will use object mode": make it an error."""
    world = pm_birl.GridWorld(size=3, n_features=2, slip=0.1, seed=0)
    demos = pm_birl.demonstrate(world, [1.0, -1.0], rng=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        w = pt.vector("w")
        Q, psi = optimal_q_and_psi(w, world)
        f = pytensor.function([w], [Q, psi, pt.grad(Q.sum(), w)])
        assert isinstance(f.maker.linker, NumbaLinker)
        assert any(isinstance(n.op, OptimalQ) for n in f.maker.fgraph.apply_nodes)
        Q0, _, g0 = f(np.array([1.0, -1.0]))
        assert np.isfinite(Q0).all() and np.isfinite(g0).all()
        model = pm_birl.boltzmann_model(world, demos, beta=2.0)
        idata = pm.sample(
            draws=20,
            tune=20,
            chains=1,
            random_seed=1,
            model=model,
            **sample_kw,
        )
    assert idata["posterior"]["w"].shape == (1, 20, 2)


# --- the world as a symbolic input ----------------------------------------------------------
def _perturbed(mdp, *, features=None, probs=None, discount=None):
    return CompiledMDP(
        indptr=mdp.indptr,
        indices=mdp.indices,
        probs=mdp.probs if probs is None else probs,
        features=mdp.features if features is None else features,
        discount=mdp.discount if discount is None else discount,
        action_mask=mdp.action_mask,
        terminal=mdp.terminal,
    )


def test_one_compiled_function_serves_several_worlds_of_the_same_shape():
    a = random_mdp(9, 3, 4, n_terminal=1, drop_actions=True, rng=21)
    b = random_mdp(9, 3, 4, n_terminal=1, drop_actions=True, rng=22)
    # a world that differs from `a` in one feature entry: a stale cached policy and its
    # successor features would give a's values here
    feat = a.features.copy()
    feat[0, int(np.flatnonzero(a.action_mask[0])[0]), 0] += 0.5
    c = _perturbed(a, features=feat)
    # ... and one whose transitions differ from `a` in two probabilities of one row
    probs = a.probs.copy()
    lo = a.indptr[0]
    probs[lo : lo + 2] = probs[lo : lo + 2][::-1]
    d = _perturbed(a, probs=probs)
    worlds = {"a": a, "b": b, "c": c, "d": d}
    w = pt.vector("w")
    sym = symbolic_world()
    Q = OptimalQ(a.discount)(w, *sym)[0]
    f = pytensor.function([w, *sym], Q)
    rng = np.random.default_rng(23)
    base = tie_free_weights(a, 1, rng=24)[0]
    for step in range(24):
        name = "abcdadcb"[step % 8]
        mdp = worlds[name]
        x = base + rng.normal(scale=1e-3 if step % 2 else 0.3, size=base.shape)
        got = f(x, *world_arrays(mdp))
        off = unavailable(mdp)
        ref = dense_optimal_q(mdp, x)
        np.testing.assert_allclose(got[~off], ref[~off], atol=1e-8, err_msg=f"world {name}")


def test_the_discount_is_part_of_the_cache_key():
    mdp = random_mdp(8, 3, 3, rng=25)
    w = pt.vector("w")
    sym = symbolic_world()
    fns = {g: pytensor.function([w, *sym], OptimalQ(g)(w, *sym)[0]) for g in (0.5, 0.9)}
    for w0 in tie_free_weights(mdp, 3, rng=26):
        for g in (0.5, 0.9, 0.5):
            ref = dense_optimal_q(_perturbed(mdp, discount=g), w0)
            np.testing.assert_allclose(fns[g](w0, *world_arrays(mdp)), ref, atol=1e-8)


# --- batching -------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", [None, "py"])
def test_vectorize_graph_batches_over_draws_of_w(mode):
    """With its gufunc signature, OptimalQ vectorizes to a Blockwise over a (D, K) batch."""
    from pytensor.graph.replace import vectorize_graph
    from pytensor.tensor.blockwise import Blockwise

    mdp = WORLDS["chain-S11-A3-K4"]()
    mode = Mode(linker="py", optimizer="fast_run") if mode == "py" else None
    w = pt.vector("w")
    Q, psi = optimal_q_and_psi(w, mdp)
    W = pt.matrix("W")
    QB, psiB = vectorize_graph([Q, psi], replace={w: W})
    assert isinstance(QB.owner.op, Blockwise) and isinstance(QB.owner.op.core_op, OptimalQ)
    gW = pt.grad((QB * np.arange(1.0, 1.0 + mdp.n_actions)).sum(), W)
    f_batch = pytensor.function([W], [QB, psiB, gW], mode=mode)
    f_one = pytensor.function(
        [w], [Q, psi, pt.grad((Q * np.arange(1.0, 1.0 + mdp.n_actions)).sum(), w)], mode=mode
    )
    draws = np.stack(tie_free_weights(mdp, 5, rng=41))
    got = f_batch(draws)
    assert got[0].shape == (5, mdp.n_states, mdp.n_actions)
    assert got[1].shape == (5, mdp.n_states, mdp.n_actions, mdp.n_features)
    for d, w0 in enumerate(draws):
        for batched, one in zip(got, f_one(w0), strict=True):
            np.testing.assert_allclose(batched[d], one, rtol=1e-13, atol=1e-13)


def test_disconnected_cotangents_are_disconnected_type():
    """The structure inputs get ``DisconnectedType`` cotangents, as PyTensor's own Ops give."""
    from pytensor.gradient import DisconnectedType

    mdp = WORLDS["S7-A3-K5"]()
    w = pt.vector("w")
    Q, psi = optimal_q_and_psi(w, mdp)
    node = Q.owner
    grads = node.op.pullback(node.inputs, node.outputs, [pt.ones_like(Q), psi.zeros_like()])
    assert [isinstance(g.type, DisconnectedType) for g in grads] == [
        False, False, True, True, False, True, True,
    ]  # fmt: skip
