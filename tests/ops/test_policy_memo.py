"""The policy cache's memo of evaluated policies (dense worlds): the same bits, fewer solves.

A memo belongs to one world's cache entry; an entry that takes another world (eviction)
starts with an empty memo, and each thread has its own.
"""

import threading

import numpy as np
import pytest

import pm_birl
from pm_birl.mdp import CompiledMDP
from pm_birl.ops import cache_stats, clear_cache, policy_cache
from pm_birl.testing import random_mdp


def _walk(m, K, n, rng, dense_max=256):
    """``n`` cached solves along a random walk, each checked bitwise against an uncached one."""
    key = policy_cache.key()
    w = rng.normal(size=K)
    for step in range(n):
        w = w + rng.normal(scale=(0.03, 0.3)[step % 2], size=K)
        Q, psi = policy_cache.solve(key, True, m, w, dense_max, 1e-12)
        Qc, psic = policy_cache.solve(key, False, m, w, dense_max, 1e-12)
        np.testing.assert_array_equal(Q, Qc)
        np.testing.assert_array_equal(psi, psic)


@pytest.fixture
def grid():
    return pm_birl.GridWorld(size=5, n_features=3, slip=0.1, discount=0.95, seed=1).mdp


def test_cached_solves_equal_uncached_ones_bitwise_and_the_memo_answers(grid, cold_cache):
    _walk(grid.arrays, 3, 300, np.random.default_rng(1))
    s, memo = cache_stats(), policy_cache.memo_stats()
    assert s["misses"] > 50
    assert memo["memo_hits"] > 0 and memo["solves"] > 0
    assert memo["memo_hits"] + memo["solves"] >= s["policy_steps"]
    clear_cache()
    assert policy_cache.memo_stats() == {"solves": 0, "memo_hits": 0}


def test_a_world_evicted_and_replaced_leaves_no_memo_behind(cold_cache):
    """Worlds of one shape whose policies coincide but whose features differ: a memo left
    in a reused entry would hand one world's successor features to another."""
    base = random_mdp(10, 3, 2, n_terminal=1, drop_actions=True, rng=21)
    worlds = []
    for i in range(policy_cache.N_SLOTS + 2):
        worlds.append(
            CompiledMDP(
                indptr=base.indptr, indices=base.indices, probs=base.probs,
                features=base.features * (1.0 + 0.1 * i), discount=base.discount,
                action_mask=base.action_mask, terminal=base.terminal,
            )
        )  # fmt: skip
    rng = np.random.default_rng(22)
    for _ in range(3):
        for mdp in worlds:
            _walk(mdp.arrays, 2, 12, rng)
    assert cache_stats()["entries"] == policy_cache.N_SLOTS
    assert policy_cache.memo_stats()["memo_hits"] > 0


def test_no_memo_above_dense_max_states_and_switching_settings(grid, cold_cache):
    S, A, K = grid.features.shape
    assert policy_cache.memo_slots(S, A, K, S - 1) == 0
    assert policy_cache.memo_slots(S, A, K, S) == 64
    assert policy_cache.memo_slots(256, 4, 8, 256) == (1 << 18) // (2 + 256 + 256 * 32)
    assert policy_cache.memo_slots(256, 64, 64, 256) == 0  # fewer than 2 would fit
    rng = np.random.default_rng(2)
    key = policy_cache.key()
    w = rng.normal(size=K)
    for step in range(60):  # one world, two settings: the entry is rebuilt at each switch
        w = w + rng.normal(scale=0.2, size=K)
        dense_max = (256, 1)[step % 2]
        Q, psi = policy_cache.solve(key, True, grid.arrays, w, dense_max, 1e-12)
        Qc, psic = policy_cache.solve(key, False, grid.arrays, w, dense_max, 1e-12)
        # (a policy cached under one setting and still optimal is reused under the other,
        # as before the memo: equal to rounding, not to the bit)
        np.testing.assert_allclose(Q, Qc, rtol=0, atol=1e-9)
        np.testing.assert_allclose(psi, psic, rtol=0, atol=1e-9)
    assert cache_stats()["entries"] == 1


def test_threads_keep_memos_of_their_own(grid, cold_cache):
    errors, stats = [], {}

    def run(t):
        try:
            _walk(grid.arrays, 3, 150, np.random.default_rng(100 + t))
            stats[t] = policy_cache.memo_stats()
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(t,)) for t in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    assert all(s["memo_hits"] > 0 for s in stats.values())
    assert policy_cache.memo_stats() == {"solves": 0, "memo_hits": 0}  # the main thread's
