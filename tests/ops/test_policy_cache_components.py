"""The Op's policy cache on worlds of many strongly connected components (the SCC path).

A world above ``dense_max_states`` whose condensation qualifies
(:func:`pm_birl.planning.components.use_components`) is solved on a cache miss by one pass
over its components; its condensation is computed once and kept in the world's cache
entry. These tests check that the Op's values and gradients are policy iteration's, that
the cache hits and misses as before, that entries of same-sized worlds never read each
other's condensation, and that threads (nutpie's chains) keep their own caches.
"""

from __future__ import annotations

import numpy as np
import pymc as pm
import pytensor
import pytensor.tensor as pt
import pytest
from pytensor.gradient import verify_grad

import pm_birl
from pm_birl import planning
from pm_birl.mdp import CompiledMDP
from pm_birl.ops import OptimalQ, cache_stats, clear_cache, optimal_q, policy_cache
from pm_birl.planning import components, kernels

from .test_policy_cache import _arrays, _run_threads, _symbolic_fn


def _layered(n_layers=12, width=25, n_actions=4, n_features=3, *, rng, discount=0.95, mixed=False):
    """Layered random controller graph (as tests/planning/test_components.py's): layer ``l``
    reaches ``l + 1 .. l + 3``; layers 4 and the last are cyclic blocks; one terminal.
    ``mixed``: successors anywhere instead (one big component: the whole-world path)."""
    rng = np.random.default_rng(rng)
    L, W, A, K = n_layers, width, n_actions, n_features
    S = L * W
    terminal = np.zeros(S, dtype=bool)
    terminal[(L - 1) * W] = True
    mask = np.zeros((S, A), dtype=bool)
    indptr, indices, probs = [0], [], []
    for s in range(S):
        layer = s // W
        keep = rng.random(A) < 0.7
        keep[rng.integers(A)] = True
        mask[s] = keep & ~terminal[s]
        for a in range(A):
            if mask[s, a]:
                if mixed:
                    lo, hi = 0, S
                elif layer == L - 1 or (layer == 4 and rng.random() < 0.6):
                    lo, hi = layer * W, (layer + 1) * W
                else:
                    lo, hi = (layer + 1) * W, min(S, (layer + 4) * W)
                indices.extend(np.sort(rng.choice(np.arange(lo, hi), size=2, replace=False)))
                probs.extend(rng.dirichlet(np.ones(2)))
            indptr.append(len(indices))
    features = np.where(mask[..., None], rng.normal(size=(S, A, K)), 0.0)
    return CompiledMDP(
        indptr=np.array(indptr, dtype=np.int64),
        indices=np.array(indices, dtype=np.int64),
        probs=np.array(probs, dtype=np.float64),
        features=features,
        discount=discount,
        action_mask=mask,
        terminal=terminal,
    )


def _whole(mdp, w):
    """Policy iteration on the whole world, as the Op's settings run it."""
    st = kernels.SolverSettings(planning.DENSE_MAX_STATES, 1e-12, 1_000_000, 100_000)
    pi0 = np.zeros(mdp.n_states, dtype=np.int64)
    _, psi, Q, _ = kernels.policy_iteration(mdp.arrays, w, pi0, st)
    return kernels.mask_unavailable(mdp.arrays, Q, 0.0), psi


def _close(a, b, atol=1e-10):
    np.testing.assert_allclose(a, b, rtol=0, atol=atol * (1.0 + np.abs(b).max()))


@pytest.fixture(scope="module")
def layered():
    mdp = _layered(rng=40)
    cond = components.condensation(mdp.arrays)
    assert components.use_components(cond[2], mdp.n_states, planning.DENSE_MAX_STATES)
    return mdp


def test_op_equals_policy_iteration_and_the_cache_hits(layered):
    f = _symbolic_fn(layered.discount)
    fu = _symbolic_fn(layered.discount, cache=False)
    data = _arrays(layered)
    clear_cache()
    rng = np.random.default_rng(41)
    w0 = rng.normal(size=layered.n_features)
    Q0, psi0 = f(w0, *data)
    Qw, psiw = _whole(layered, w0)
    _close(Q0, Qw)
    _close(psi0, psiw)
    s = cache_stats()
    assert (s["hits"], s["misses"], s["entries"]) == (0, 1, 1) and s["policy_steps"] >= 1
    Q1, psi1 = f(w0 * (1 + 1e-9), *data)  # the cached policy is still optimal: a hit
    assert cache_stats()["hits"] == 1
    np.testing.assert_array_equal(psi1, psi0)
    for _ in range(4):  # misses, each the cold solve's result, bit for bit
        w = rng.normal(size=layered.n_features)
        Q, psi = f(w, *data)
        Qu, psiu = fu(w, *data)
        np.testing.assert_array_equal(Q, Qu)
        np.testing.assert_array_equal(psi, psiu)
        Qw, psiw = _whole(layered, w)
        _close(Q, Qw)
        _close(psi, psiw)
    assert cache_stats()["misses"] == 5


def test_same_sized_worlds_in_reused_entries_keep_their_own_condensation(layered):
    """More same-sized worlds than slots: entries are reused in place (same size), each
    world's condensation written with it; a grid-like world (one component: the
    whole-world path) of the same size shares the slots too."""
    worlds = [_layered(rng=50 + i, mixed=i % 3 == 1) for i in range(policy_cache.N_SLOTS + 3)]
    paths = [planning._components_of(m, planning.DENSE_MAX_STATES) is None for m in worlds]
    assert any(paths) and not all(paths)
    f = _symbolic_fn(layered.discount)
    fu = _symbolic_fn(layered.discount, cache=False)
    clear_cache()
    rng = np.random.default_rng(42)
    for rep in range(2):
        for mdp in worlds:
            w = rng.normal(size=mdp.n_features)
            Q, psi = f(w, *_arrays(mdp))
            Qu, psiu = fu(w, *_arrays(mdp))
            np.testing.assert_array_equal(Q, Qu, err_msg=f"round {rep}")
            np.testing.assert_array_equal(psi, psiu)
    assert cache_stats()["entries"] == policy_cache.N_SLOTS


def test_threads_sharing_one_compiled_function_on_the_scc_path(layered):
    """As nutpie runs chains: one numba-compiled graph function called from 4 threads on
    interleaved worlds; each thread's results are the uncached solve's."""
    worlds = [layered, _layered(rng=43)]
    f = _symbolic_fn(layered.discount)
    jit_fn = f.vm.jit_fn
    main_before = cache_stats()
    results, stats = _run_threads(lambda mdp, w: jit_fn(w, *_arrays(mdp)), worlds, n_calls=60)
    assert cache_stats() == main_before
    uncached = _symbolic_fn(layered.discount, cache=False)
    for t, (res, st) in enumerate(zip(results, stats, strict=True)):
        assert st["hits"] + st["misses"] == 60 and st["hits"] > 0, (t, st)
        for k, w, Q, psi in res:
            Qu, psiu = uncached(w, *_arrays(worlds[k]))
            np.testing.assert_array_equal(Q, Qu, err_msg=f"thread {t}")
            np.testing.assert_array_equal(psi, psiu, err_msg=f"thread {t}")


def test_op_on_a_timed_graph_equals_policy_iteration(small_timed_graph):
    mdp = small_timed_graph.mdp
    f = _symbolic_fn(mdp.discount)
    rng = np.random.default_rng(44)
    clear_cache()
    for _ in range(3):
        w = -np.abs(rng.normal(size=mdp.n_features))
        Q, psi = f(w, *_arrays(mdp))
        Qw, psiw = _whole(mdp, w)
        _close(Q, Qw)
        _close(psi, psiw)


def _tie_free(mdp, n, *, rng, margin=1e-3, negative=False):
    """``n`` weight vectors at which every state's best action beats the runner-up by
    more than ``margin`` (so finite differences do not cross a change of policy)."""
    gen = np.random.default_rng(rng)
    live = ~mdp.terminal & (mdp.action_mask.sum(axis=1) > 1)
    out = []
    while len(out) < n:
        w = gen.normal(size=mdp.n_features)
        w = -np.abs(w) if negative else w
        Q = planning.policy_iteration(mdp, w, tol=1e-12).Q
        q = np.sort(np.where(mdp.action_mask, Q, -np.inf)[live], axis=1)
        if np.all(q[:, -1] - q[:, -2] > margin):
            out.append(w)
    return out


def test_verify_grad_on_a_timed_graph_at_non_square_sizes(small_timed_graph):
    """S, A and K all differ; the gradient is psi's contraction, checked by finite
    differences at points away from ties (no policy changes within the steps)."""
    mdp = small_timed_graph.mdp
    S, A, K = mdp.features.shape
    assert len({S, A, K}) == 3
    C = np.random.default_rng(45).normal(size=(S, A))
    for i, w in enumerate(_tie_free(mdp, 2, rng=45, negative=True)):
        verify_grad(
            lambda w_: (optimal_q(w_, mdp) * C).sum(),
            [w],
            rng=np.random.default_rng(100 + i),
            eps=1e-5,  # Q* is linear between policy changes; 1e-7 steps round at |f| ~ 1e4
            abs_tol=1e-6,
            rel_tol=1e-6,
        )


def test_verify_grad_on_a_layered_world(layered):
    mdp = _layered(n_features=5, n_actions=3, width=23, rng=46)
    assert len({mdp.n_states, mdp.n_actions, mdp.n_features}) == 3
    for i, w in enumerate(_tie_free(mdp, 2, rng=200)):
        verify_grad(
            lambda w_: optimal_q(w_, mdp),
            [w],
            rng=np.random.default_rng(300 + i),
            abs_tol=1e-6,
            rel_tol=1e-6,
        )


@pytest.mark.slow  # about 3 min on 2 loaded cores (two nutpie compiles, uncached chains)
def test_nutpie_chains_with_and_without_cache_draw_identical_samples(small_timed_graph, sample_kw):
    """nutpie's 4 chains as threads on 2 cores, on the timed graph (the SCC path); the
    fast check of the same threading is the shared-function test above."""
    w_true = np.array([-3.0, -0.1, -0.1])
    demos = pm_birl.demonstrate(
        small_timed_graph.world,
        w_true,
        beta=5.0,
        n_trajectories=5,
        horizon=small_timed_graph.n_slices,
        rng=47,
    )
    draws = {}
    for cache in (True, False):
        model = pm_birl.boltzmann_model(small_timed_graph.world, demos, beta=5.0, cache=cache)
        fn = model.compile_logp()
        ops = {n.op.cache for n in fn.f.maker.fgraph.apply_nodes if isinstance(n.op, OptimalQ)}
        assert ops == {cache}
        idata = pm.sample(
            draws=100, tune=100, chains=4, cores=2, random_seed=8, model=model,
            nuts_sampler="nutpie", **sample_kw,
        )  # fmt: skip
        draws[cache] = idata["posterior"]["w"].values
    assert np.isfinite(draws[True]).all()
    assert np.abs(draws[True][0] - draws[True][1]).max() > 0.01
    np.testing.assert_allclose(draws[True], draws[False], rtol=1e-8, atol=0)


def test_pytensor_function_of_the_timed_world_as_constants(small_timed_graph):
    """The Op with the world as constants (as models embed it): values equal the arrays'."""
    w = pt.vector("w")
    fn = pytensor.function([w], optimal_q(w, small_timed_graph.mdp))
    w0 = np.array([-1.0, -0.2, -0.4])
    _close(fn(w0), _whole(small_timed_graph.mdp, w0)[0])
