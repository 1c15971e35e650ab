"""Trajectory values zeta = counts . Q*: values, exact gradient, numba compilation."""

import warnings

import numpy as np
import pytensor
import pytensor.tensor as pt
import pytest
from pytensor.gradient import verify_grad
from pytensor.link.numba.linker import NumbaLinker

from pm_birl.ops import OptimalQ, optimal_q_and_psi
from pm_birl.ops.trajectory_values import contract_counts, trajectory_values
from pm_birl.testing import dense_optimal_q, random_mdp, tie_free_weights

WORLDS = {
    "S7-A3-K5": lambda: random_mdp(7, 3, 5, n_terminal=1, drop_actions=True, rng=21),
    "S13-A2-K3": lambda: random_mdp(13, 2, 3, n_terminal=2, drop_actions=True, rng=22),
    "S10-A4-K6": lambda: random_mdp(10, 4, 6, successors=4, discount=0.95, rng=23),
}


def random_counts(mdp, n, seed):
    """Visit counts on available, non-terminal pairs only (as trajectories have)."""
    rng = np.random.default_rng(seed)
    live = mdp.action_mask & ~mdp.terminal[:, None]
    return rng.integers(0, 4, size=(n, mdp.n_states, mdp.n_actions)) * live


@pytest.mark.parametrize("name", list(WORLDS))
def test_values_equal_the_dense_reference(name):
    mdp = WORLDS[name]()
    counts = random_counts(mdp, 5, seed=1)
    w = pt.vector("w")
    zeta, _ = trajectory_values(w, mdp, counts)
    f = pytensor.function([w], zeta)
    for x in tie_free_weights(mdp, 3, rng=2):
        Q = np.where(mdp.action_mask & ~mdp.terminal[:, None], dense_optimal_q(mdp, x), 0.0)
        expected = np.einsum("jsa,sa->j", counts, Q)
        np.testing.assert_allclose(f(x), expected, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("name", list(WORLDS))
def test_verify_grad_at_tie_free_points(name):
    mdp = WORLDS[name]()
    counts = random_counts(mdp, 4, seed=3).astype(np.float64)
    for i, x in enumerate(tie_free_weights(mdp, 3, rng=4)):
        verify_grad(
            lambda w_: trajectory_values(w_, mdp, counts)[0],
            [x],
            rng=np.random.default_rng(200 + i),
            abs_tol=1e-6,
            rel_tol=1e-6,
        )


def test_gradient_is_the_counts_psi_contraction():
    mdp = WORLDS["S7-A3-K5"]()
    counts = random_counts(mdp, 3, seed=5).astype(np.float64)
    w = pt.vector("w")
    zeta, _ = trajectory_values(w, mdp, counts)
    _, psi = optimal_q_and_psi(w, mdp)
    jac = pytensor.function([w], [pytensor.gradient.jacobian(zeta, w), psi])
    x = tie_free_weights(mdp, 1, rng=6)[0]
    J, P = jac(x)
    np.testing.assert_allclose(J, np.einsum("jsa,sak->jk", counts, P), rtol=1e-12, atol=1e-12)


def test_compiles_in_numba_without_object_mode():
    mdp = WORLDS["S13-A2-K3"]()
    counts = random_counts(mdp, 2, seed=7).astype(np.float64)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        w = pt.vector("w")
        c = pt.tensor3("c", dtype="float64")
        zeta, _ = trajectory_values(w, mdp, c)
        f = pytensor.function([w, c], [zeta, pt.grad(zeta.sum(), w)])
        assert isinstance(f.maker.linker, NumbaLinker)
        assert any(isinstance(n.op, OptimalQ) for n in f.maker.fgraph.apply_nodes)
        z, g = f(np.ones(3), counts)
    assert z.shape == (2,) and g.shape == (3,) and np.isfinite(g).all()


def test_contract_counts_checks_ranks_and_casts_integer_counts():
    Q = pt.matrix("Q")
    with pytest.raises(TypeError, match="`counts` must be 3-D"):
        contract_counts(Q, pt.matrix("c"))
    with pytest.raises(TypeError, match="`Q` must be 2-D"):
        contract_counts(pt.vector("q"), pt.tensor3("c"))
    q = np.arange(6.0).reshape(3, 2)
    c = np.array([[[1, 0], [0, 2], [0, 0]]], dtype=np.int64)
    out = contract_counts(q, c).eval()
    np.testing.assert_allclose(out, [0.0 + 2 * 3.0])
