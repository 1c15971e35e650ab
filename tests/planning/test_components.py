"""The planner in the order of the strongly connected components (pm_birl.planning.components).

Its results must be policy iteration's on the whole world (the canonical policy, ``Q*``
and ``psi`` to rounding): on layered random controller graphs with cyclic blocks, on a
time-expanded graph of a moving scene, and a grid (one big component) keeps the
whole-world path.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

import pm_birl
from pm_birl import planning
from pm_birl.mdp import CompiledMDP
from pm_birl.planning import components, kernels
from pm_birl.testing import dense_optimal_q


def layered_mdp(
    n_layers: int = 12,
    width: int = 25,
    n_actions: int = 4,
    n_features: int = 3,
    *,
    cyclic_layers=(-1,),
    successors: int = 2,
    discount: float = 0.95,
    duplicate: bool = False,
    rng=0,
) -> CompiledMDP:
    """A layered random controller graph: the states of layer ``l`` reach layers ``l + 1``
    to ``l + 3``, those of a cyclic layer also their own layer (a cyclic block), those of
    the last layer only their own; state 0 of the last layer is terminal. ``duplicate``
    makes action 1 a copy of action 0 wherever both exist (exact ties)."""
    rng = np.random.default_rng(rng)
    L, W, A, K = n_layers, width, n_actions, n_features
    S = L * W
    cyc = {c % L for c in cyclic_layers}
    terminal = np.zeros(S, dtype=bool)
    terminal[(L - 1) * W] = True
    mask = np.zeros((S, A), dtype=bool)
    features = rng.normal(size=(S, A, K))
    indptr, indices, probs = [0], [], []
    for s in range(S):
        layer = s // W
        keep = rng.random(A) < 0.7
        keep[rng.integers(A)] = True
        if duplicate:
            keep[1] = keep[0]
            if not keep.any():
                keep[:2] = True
        mask[s] = keep & ~terminal[s]
        rows = []
        for a in range(A):
            if not mask[s, a]:
                rows.append(([], []))
                continue
            if duplicate and a == 1:
                rows.append(rows[0])
                features[s, 1] = features[s, 0]
                continue
            if layer == L - 1 or (layer in cyc and rng.random() < 0.6):
                lo, hi = layer * W, (layer + 1) * W
            else:
                lo, hi = (layer + 1) * W, min(S, (layer + 4) * W)
            nxt = np.sort(rng.choice(np.arange(lo, hi), size=successors, replace=False))
            rows.append((nxt.tolist(), rng.dirichlet(np.ones(successors)).tolist()))
        for nxt, p in rows:
            indices.extend(nxt)
            probs.extend(p)
            indptr.append(len(indices))
    features[~mask] = 0.0
    return CompiledMDP(
        indptr=np.array(indptr, dtype=np.int64),
        indices=np.array(indices, dtype=np.int64),
        probs=np.array(probs, dtype=np.float64),
        features=features,
        discount=discount,
        action_mask=mask,
        terminal=terminal,
    )


def _settings(tol=1e-12, dense=planning.DENSE_MAX_STATES, solver=kernels.AUTO):
    return kernels.SolverSettings(dense, tol, 1_000_000, 100_000, solver)


def _whole(mdp, w, settings):
    """Policy iteration on the whole world (the kernel, which never takes the SCC path)."""
    pi0 = np.zeros(mdp.n_states, dtype=np.int64)
    return kernels.policy_iteration(mdp.arrays, w, pi0, settings)


def _assert_same(a, b, *, atol=1e-10):
    pi_a, psi_a, Q_a = a[:3]
    pi_b, psi_b, Q_b = b[:3]
    np.testing.assert_array_equal(pi_a, pi_b)
    fin = np.isfinite(Q_b)
    np.testing.assert_array_equal(np.isfinite(Q_a), fin)
    scale = 1.0 + np.abs(Q_b[fin]).max()
    np.testing.assert_allclose(Q_a[fin], Q_b[fin], rtol=0, atol=atol * scale)
    np.testing.assert_allclose(psi_a, psi_b, rtol=0, atol=atol * (1.0 + np.abs(psi_b).max()))


def _edges(mdp):
    S, A = mdp.n_states, mdp.n_actions
    rows = np.repeat(np.arange(S * A), np.diff(mdp.indptr)) // A
    keep = mdp.probs > 0
    return sp.csr_array((np.ones(keep.sum()), (rows[keep], mdp.indices[keep])), shape=(S, S))


# --- the condensation ----------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_condensation_is_scipys_components_in_reverse_topological_order(seed):
    mdp = layered_mdp(cyclic_layers=(3, 7, -1), rng=seed)
    comp, order, comp_ptr, cyclic = components.condensation(mdp.arrays)
    n = comp_ptr.shape[0] - 1
    G = _edges(mdp)
    n_ref, labels = connected_components(G, directed=True, connection="strong")
    assert n == n_ref
    # the same partition: each of our components is one of scipy's
    for c in range(n):
        members = order[comp_ptr[c] : comp_ptr[c + 1]]
        assert (comp[members] == c).all()
        assert len(set(labels[members])) == 1
        assert np.all(np.diff(members) > 0) or members.size == 1
    assert np.array_equal(np.sort(order), np.arange(mdp.n_states))
    # sinks first: every edge goes to a component listed no later
    coo = G.tocoo()
    assert np.all(comp[coo.col] <= comp[coo.row])
    # cyclic: more than one state, or a self-loop
    sizes = np.diff(comp_ptr)
    loops = np.zeros(mdp.n_states, dtype=bool)
    loops[coo.row[coo.row == coo.col]] = True
    expect = (sizes > 1) | np.array([loops[order[comp_ptr[c]]] for c in range(n)])
    np.testing.assert_array_equal(cyclic, expect)
    assert cyclic.sum() >= 3 and sizes.max() <= 25  # a cyclic block lies in one layer


def test_condensation_of_a_cycle_a_self_loop_and_a_dag():
    # 0 -> 1 -> 2 -> 0 (a cycle), 3 -> 0, 3 -> 3 (a self-loop), 4 -> 3 (acyclic), 5 terminal
    P = np.zeros((6, 1, 6))
    P[0, 0, 1] = P[1, 0, 2] = P[2, 0, 0] = 1.0
    P[3, 0, [0, 3]] = 0.5
    P[4, 0, 3] = 0.5
    P[4, 0, 5] = 0.5
    world = pm_birl.ControllerGraph.from_arrays(
        P, np.ones((6, 1, 1)), 0.9, terminal=np.array([0, 0, 0, 0, 0, 1], dtype=bool)
    )
    comp, order, comp_ptr, cyclic = components.condensation(world.mdp.arrays)
    assert comp_ptr.shape[0] - 1 == 4
    assert comp[0] == comp[1] == comp[2]
    assert comp[0] < comp[3] < comp[4] and comp[5] < comp[4]
    assert cyclic[comp[0]] and cyclic[comp[3]]
    assert not cyclic[comp[4]] and not cyclic[comp[5]]


# --- equal to policy iteration on the whole world ------------------------------------------
@pytest.mark.parametrize(
    ("seed", "discount", "cyclic_layers"),
    [(0, 0.95, (-1,)), (1, 0.95, (2, 6, -1)), (2, 0.999, (4, -1)), (3, 0.9, ())],
)
def test_equals_policy_iteration_on_layered_graphs(seed, discount, cyclic_layers):
    mdp = layered_mdp(discount=discount, cyclic_layers=cyclic_layers, rng=seed)
    assert mdp.n_states > planning.DENSE_MAX_STATES
    cond = components.condensation(mdp.arrays)
    assert components.use_components(cond[2], mdp.n_states, planning.DENSE_MAX_STATES)
    rng = np.random.default_rng(10 + seed)
    for solver in (kernels.AUTO, kernels.GAUSS_SEIDEL):
        st = _settings(solver=solver)
        for _ in range(3):
            w = rng.normal(size=mdp.n_features)
            got = components.solve_components(mdp.arrays, w, cond, st)
            _assert_same(got, _whole(mdp, w, st))
            live = mdp.action_mask & ~mdp.terminal[:, None]
            ref = dense_optimal_q(mdp, w, max_iter=100_000)
            np.testing.assert_allclose(got[2][live], ref[live], rtol=0, atol=1e-8)


def test_cyclic_blocks_within_dense_max_and_above_it():
    """A cyclic block larger than ``dense_max_states`` goes through the envelope or
    Gauss-Seidel solve, a smaller one through the dense solve: the same result."""
    mdp = layered_mdp(n_layers=6, width=60, cyclic_layers=(1, -1), rng=5)
    cond = components.condensation(mdp.arrays)
    w = np.array([0.7, -1.2, 0.4])
    for dense in (20, 100, 256):
        st = _settings(dense=dense)
        _assert_same(components.solve_components(mdp.arrays, w, cond, st), _whole(mdp, w, st))


def test_exact_ties_take_the_canonical_action():
    """Action 1 duplicates action 0: both are optimal together, and the lowest is taken."""
    mdp = layered_mdp(duplicate=True, cyclic_layers=(5, -1), rng=6)
    cond = components.condensation(mdp.arrays)
    st = _settings()
    w = np.array([0.3, 1.1, -0.8])
    got = components.solve_components(mdp.arrays, w, cond, st)
    _assert_same(got, _whole(mdp, w, st))
    both = mdp.action_mask[:, 0] & mdp.action_mask[:, 1] & ~mdp.terminal
    assert not np.any(got[0][both] == 1)


def test_successor_features_of_a_policy_equal_the_whole_worlds():
    mdp = layered_mdp(cyclic_layers=(3, -1), rng=7)
    cond = components.condensation(mdp.arrays)
    rng = np.random.default_rng(7)
    pi = np.array(
        [rng.choice(np.flatnonzero(m)) if m.any() else 0 for m in mdp.action_mask],
        dtype=np.int64,
    )
    st = _settings()
    X = components.evaluate_components(
        mdp.arrays, pi, cond, st, np.zeros((mdp.n_states, mdp.n_features))
    )
    psi = kernels.lift(mdp.arrays, X, mdp.features)
    ref = kernels.successor_features(mdp.arrays, pi, st)
    np.testing.assert_allclose(psi, ref, rtol=0, atol=1e-10 * (1 + np.abs(ref).max()))
    np.testing.assert_allclose(planning.successor_features(mdp, pi), psi, rtol=0, atol=1e-12)


def test_warm_start_components_hits_and_misses():
    mdp = layered_mdp(cyclic_layers=(-1,), rng=8)
    cond = components.condensation(mdp.arrays)
    st = _settings()
    w0 = np.array([1.0, -0.5, 0.2])
    pi, psi, Q, _ = components.solve_components(mdp.arrays, w0, cond, st)
    same = components.warm_start_components(mdp.arrays, w0 * (1 + 1e-9), pi, psi, cond, st)
    assert same[3] == 0
    np.testing.assert_array_equal(same[0], pi)
    w1 = np.array([-1.0, 0.5, 0.9])
    moved = components.warm_start_components(mdp.arrays, w1, pi, psi, cond, st)
    assert moved[3] >= 1
    _assert_same(moved, _whole(mdp, w1, st))


# --- the public planner -------------------------------------------------------------------
def test_public_planner_takes_the_component_path_where_it_applies():
    mdp = layered_mdp(cyclic_layers=(4, -1), rng=9)
    w = np.array([0.4, -0.9, 1.3])
    res = planning.policy_iteration(mdp, w, tol=1e-12)
    st = _settings(tol=1e-12)
    _assert_same((res.policy, res.psi, res.Q), _whole(mdp, w, st))
    assert res.n_iter >= 1
    Q = planning.optimal_q(mdp, w)  # "auto": exact, not value iteration, on such a world
    np.testing.assert_array_equal(Q, res.Q)
    V, P, _ = planning.policy_values(mdp, np.stack([w, 1.01 * w, -w]), w)
    np.testing.assert_array_equal(P[0], res.policy)
    np.testing.assert_allclose(V[0], res.V, rtol=0, atol=1e-12 * (1 + np.abs(res.V).max()))
    ref = _whole(mdp, -w, st)
    np.testing.assert_array_equal(P[2], ref[0])


def test_a_grid_is_one_component_and_keeps_the_whole_world_path():
    world = pm_birl.GridWorld(size=17, n_features=3, slip=0.1, seed=3, goals=[(16, 16)])
    mdp = world.mdp
    cond = components.condensation(mdp.arrays)
    sizes = np.diff(cond[2])
    assert sizes.max() == mdp.n_states - 1  # all but the goal
    assert not components.use_components(cond[2], mdp.n_states, planning.DENSE_MAX_STATES)
    assert planning._components_of(mdp, planning.DENSE_MAX_STATES) is None
    w = np.array([0.5, -1.0, 0.3])
    res = planning.policy_iteration(mdp, w, tol=1e-12)
    ref = _whole(mdp, w, _settings(tol=1e-12))
    np.testing.assert_array_equal(res.policy, ref[0])
    np.testing.assert_array_equal(res.Q, ref[2])  # the same kernel ran: bit for bit
    # forced through the components all the same, the result agrees
    got = components.solve_components(mdp.arrays, w, cond, _settings(tol=1e-12))
    _assert_same(got, ref)


def test_small_worlds_keep_the_dense_path():
    mdp = layered_mdp(n_layers=5, width=20, rng=10)
    assert mdp.n_states <= planning.DENSE_MAX_STATES
    cond = components.condensation(mdp.arrays)
    assert not components.use_components(cond[2], mdp.n_states, planning.DENSE_MAX_STATES)
    assert components.use_components(cond[2], mdp.n_states, 50)


# --- a time-expanded graph -----------------------------------------------------------------
def test_timed_graph_is_many_components_and_equals_policy_iteration(small_timed_graph):
    mdp = small_timed_graph.mdp
    assert mdp.n_states > planning.DENSE_MAX_STATES
    cond = components.condensation(mdp.arrays)
    sizes = np.diff(cond[2])
    # every slice but the last is acyclic: the cyclic states all lie in the frozen slice
    cyc_states = np.concatenate(
        [cond[1][cond[2][c] : cond[2][c + 1]] for c in np.flatnonzero(cond[3])]
    )
    assert (cyc_states // small_timed_graph.n_vertices == small_timed_graph.n_slices - 1).all()
    assert sizes.max() <= small_timed_graph.n_vertices
    assert components.use_components(cond[2], mdp.n_states, planning.DENSE_MAX_STATES)
    rng = np.random.default_rng(11)
    st = _settings()
    for _ in range(4):
        w = -np.abs(rng.normal(size=mdp.n_features))
        _assert_same(components.solve_components(mdp.arrays, w, cond, st), _whole(mdp, w, st))
    w = np.array([-3.0, -0.1, -0.1])
    res = planning.policy_iteration(small_timed_graph, w, tol=1e-12)
    _assert_same((res.policy, res.psi, res.Q), _whole(mdp, w, st))
