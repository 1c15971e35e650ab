"""The per-thread policy cache behind OptimalQ: hits, misses, eviction, thread isolation, samplers.

``cache_stats()`` and ``clear_cache()`` act on the calling thread's cache only.
"""

import threading

import numpy as np
import pymc as pm
import pytensor
import pytensor.tensor as pt
import pytest

import pm_birl
from pm_birl.mdp import CompiledMDP
from pm_birl.ops import OptimalQ, cache_stats, clear_cache, policy_cache
from pm_birl.testing import dense_optimal_q, random_mdp, tie_free_weights

ZERO = {"hits": 0, "misses": 0, "policy_steps": 0, "entries": 0}


def _symbolic_fn(discount, *, cache=True):
    """Compiled ``(w, *world arrays) -> (Q, psi)``: the world is an input, not a constant."""
    w = pt.vector("w")
    sym = [
        pt.tensor3("features"),
        pt.vector("indptr", dtype="int64"),
        pt.vector("indices", dtype="int64"),
        pt.vector("probs"),
        pt.matrix("action_mask", dtype="bool"),
        pt.vector("terminal", dtype="bool"),
    ]
    Q, psi = OptimalQ(discount, cache=cache)(w, *sym)
    return pytensor.function([w, *sym], [Q, psi])


def _arrays(mdp):
    return [mdp.features, mdp.indptr, mdp.indices, mdp.probs, mdp.action_mask, mdp.terminal]


def _with_features(mdp, features):
    return CompiledMDP(
        indptr=mdp.indptr,
        indices=mdp.indices,
        probs=mdp.probs,
        features=features,
        discount=mdp.discount,
        action_mask=mdp.action_mask,
        terminal=mdp.terminal,
    )


def _live(mdp):
    return mdp.action_mask & ~mdp.terminal[:, None]


@pytest.fixture
def world():
    return random_mdp(12, 3, 4, n_terminal=1, drop_actions=True, rng=31)


# --- counters -----------------------------------------------------------------------------
def test_hits_on_repeated_and_nearby_weights(world):
    f = _symbolic_fn(world.discount)
    data = _arrays(world)
    w0 = tie_free_weights(world, rng=32, margin=1e-3)[0]
    clear_cache()
    assert cache_stats() == ZERO
    Q0, psi0 = f(w0, *data)
    s = cache_stats()
    assert (s["hits"], s["misses"], s["entries"]) == (0, 1, 1) and s["policy_steps"] >= 1
    Q1, psi1 = f(w0, *data)
    assert cache_stats()["hits"] == 1
    np.testing.assert_array_equal(Q1, Q0)
    np.testing.assert_array_equal(psi1, psi0)
    for i in range(1, 6):  # nearby weights: the cached policy stays optimal
        w = w0 + 1e-6 * i * np.sin(np.arange(world.n_features) + i)
        Q, psi = f(w, *data)
        np.testing.assert_array_equal(psi, psi0)
        np.testing.assert_allclose(
            Q[_live(world)], dense_optimal_q(world, w)[_live(world)], atol=1e-8
        )
    s = cache_stats()
    assert (s["hits"], s["misses"], s["entries"]) == (6, 1, 1)
    # a far-away w changes the optimal policy: a (warm-started) miss in the same entry
    steps = s["policy_steps"]
    Q, _ = f(-w0, *data)
    np.testing.assert_allclose(
        Q[_live(world)], dense_optimal_q(world, -w0)[_live(world)], atol=1e-8
    )
    s = cache_stats()
    assert (s["hits"], s["misses"], s["entries"]) == (6, 2, 1) and s["policy_steps"] > steps


def test_uncached_op_leaves_the_cache_alone(world):
    f = _symbolic_fn(world.discount, cache=False)
    clear_cache()
    for _ in range(3):
        f(np.ones(world.n_features), *_arrays(world))
    assert cache_stats() == ZERO


def test_a_change_in_the_world_data_is_a_miss(world):
    f = _symbolic_fn(world.discount)
    w0 = tie_free_weights(world, rng=33, margin=1e-3)[0]
    feat = world.features.copy()
    feat[3, int(np.flatnonzero(world.action_mask[3])[0]), 1] += 1e-9  # one entry, barely
    other = _with_features(world, feat)
    clear_cache()
    f(w0, *_arrays(world))
    Q, _ = f(w0, *_arrays(other))
    assert cache_stats()["misses"] == 2 and cache_stats()["entries"] == 2
    np.testing.assert_allclose(
        Q[_live(other)], dense_optimal_q(other, w0)[_live(other)], atol=1e-8
    )
    # each world now hits its own entry, in any order
    f(w0, *_arrays(world))
    f(w0, *_arrays(other))
    f(w0, *_arrays(world))
    assert cache_stats()["hits"] == 3 and cache_stats()["misses"] == 2
    # probabilities, masks and the discount are part of the key too
    probs = world.probs.copy()
    lo, hi = world.indptr[0], world.indptr[1]
    probs[lo:hi] = probs[lo:hi][::-1] if hi - lo > 1 else probs[lo:hi]
    f(w0, *_arrays(world)[:3], probs, *_arrays(world)[4:])
    mask = world.action_mask.copy()
    mask[-1, :] = ~mask[-1, :]  # the last state is terminal: its mask has no effect on Q
    f(w0, *_arrays(world)[:4], mask, world.terminal)
    _symbolic_fn(0.5)(w0, *_arrays(world))
    assert cache_stats()["misses"] == 2 + int(hi - lo > 1) + 2


def test_clear_cache_resets_counters_and_entries(world):
    f = _symbolic_fn(world.discount)
    clear_cache()
    for i in range(4):
        f(np.full(world.n_features, float(i)), *_arrays(world))
    assert cache_stats()["entries"] == 1 and cache_stats()["hits"] + cache_stats()["misses"] == 4
    clear_cache()
    assert cache_stats() == ZERO
    f(np.ones(world.n_features), *_arrays(world))
    assert cache_stats()["misses"] == 1 and cache_stats()["hits"] == 0
    clear_cache()
    clear_cache()  # idempotent
    assert cache_stats() == ZERO


def test_least_recently_used_entry_is_evicted(world):
    n = policy_cache.N_SLOTS
    rng = np.random.default_rng(34)
    worlds = [_with_features(world, rng.normal(size=world.features.shape)) for _ in range(n + 1)]
    f = _symbolic_fn(world.discount)
    w0 = np.linspace(-1.0, 1.0, world.n_features)
    clear_cache()
    for m in worlds[:n]:
        f(w0, *_arrays(m))
    assert cache_stats()["entries"] == n and cache_stats()["misses"] == n
    f(w0, *_arrays(worlds[0]))  # refresh world 0: world 1 is now the oldest
    assert cache_stats()["hits"] == 1
    f(w0, *_arrays(worlds[n]))  # evicts world 1
    assert cache_stats()["entries"] == n
    f(w0, *_arrays(worlds[0]))
    assert cache_stats()["hits"] == 2
    Q, _ = f(w0, *_arrays(worlds[1]))
    assert cache_stats()["misses"] == n + 2
    np.testing.assert_allclose(
        Q[_live(worlds[1])], dense_optimal_q(worlds[1], w0)[_live(worlds[1])], atol=1e-8
    )


# --- threads ------------------------------------------------------------------------------
def _run_threads(call, worlds, n_threads=4, n_calls=120, seed=35):
    """Run ``call(world, w)`` in ``n_threads`` threads on interleaved worlds and random w's.

    Returns per-thread lists of ``(world index, w, Q, psi)`` and per-thread cache stats.
    """
    rng = np.random.default_rng(seed)
    patterns = ["01", "0011", "10", "0001110"]
    tasks = []
    for t in range(n_threads):
        p = patterns[t % len(patterns)]
        last = {}
        task = []
        for i in range(n_calls):
            k = int(p[i % len(p)])
            if k in last and i % 3 == 0:  # a near-repeat on the same world: a hit
                w = last[k] + 1e-7
            else:
                w = rng.normal(scale=2.0, size=worlds[0].n_features)
            last[k] = w
            task.append((k, w))
        tasks.append(task)
    results = [[] for _ in range(n_threads)]
    stats = [None] * n_threads
    errors = []
    barrier = threading.Barrier(n_threads)

    def worker(t):
        try:
            clear_cache()
            barrier.wait()
            for k, w in tasks[t]:
                Q, psi = call(worlds[k], w)
                results[t].append((k, w, Q.copy(), psi.copy()))
            stats[t] = cache_stats()
        except BaseException as exc:  # noqa: BLE001 - re-raised in the main thread
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(t,)) for t in range(n_threads)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    if errors:
        raise errors[0]
    return results, stats


def _check_thread_results(results, stats, worlds, n_calls):
    uncached = _symbolic_fn(worlds[0].discount, cache=False)
    for t, (res, st) in enumerate(zip(results, stats, strict=True)):
        assert len(res) == n_calls
        # the counters are the calling thread's own
        assert st["hits"] + st["misses"] == n_calls, (t, st)
        assert st["hits"] > 0 and st["entries"] == len({k for k, *_ in res})
        for i, (k, w, Q, psi) in enumerate(res):
            mdp = worlds[k]
            Qu, psiu = uncached(w, *_arrays(mdp))
            np.testing.assert_array_equal(Q, Qu, err_msg=f"thread {t} call {i}")
            np.testing.assert_array_equal(psi, psiu, err_msg=f"thread {t} call {i}")
            ref = dense_optimal_q(mdp, w)
            live = _live(mdp)
            np.testing.assert_allclose(Q[live], ref[live], atol=1e-8, err_msg=f"thread {t}")


@pytest.fixture
def two_worlds():
    a = random_mdp(60, 3, 4, n_terminal=3, drop_actions=True, rng=36)
    b = random_mdp(60, 3, 4, n_terminal=3, drop_actions=True, rng=37)
    return [a, b]


def test_threads_calling_the_planner_in_parallel_keep_their_own_caches(two_worlds):
    """``policy_cache.solve`` is ``nogil``: the four threads really run at the same time."""

    def call(mdp, w):
        return policy_cache.solve(policy_cache.key(), True, mdp.arrays, w, 256, 1e-12)

    main_before = cache_stats()
    results, stats = _run_threads(call, two_worlds)
    assert cache_stats() == main_before, "other threads must not touch the main thread's cache"
    _check_thread_results(results, stats, two_worlds, 120)


def test_threads_sharing_one_compiled_function_keep_their_own_caches(two_worlds):
    """As nutpie does: one numba-compiled graph function called from several threads."""
    f = _symbolic_fn(two_worlds[0].discount)
    jit_fn = f.vm.jit_fn

    def call(mdp, w):
        return jit_fn(w, *_arrays(mdp))

    main_before = cache_stats()
    results, stats = _run_threads(call, two_worlds, seed=38)
    assert cache_stats() == main_before
    _check_thread_results(results, stats, two_worlds, 120)


# --- samplers -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def grid_models():
    world = pm_birl.GridWorld(size=5, n_features=3, slip=0.1, seed=4, goals=[(4, 4)])
    demos = pm_birl.demonstrate(world, [1.0, -0.5, 0.3], beta=5.0, rng=4)
    return {
        cache: pm_birl.boltzmann_model(world, demos, beta=5.0, cache=cache)
        for cache in (True, False)
    }


def _op_cache_flags(model):
    fn = model.compile_logp()
    return {n.op.cache for n in fn.f.maker.fgraph.apply_nodes if isinstance(n.op, OptimalQ)}


@pytest.mark.parametrize("sampler", ["nutpie", "pymc"])
def test_parallel_chains_with_and_without_cache_draw_identical_samples(
    grid_models, sampler, sample_kw
):
    """The cache must stay correct when chains run in parallel.

    nutpie runs the 4 chains as threads on 2 cores, sharing one compiled logp function (a
    plain global cache would race silently); PyMC's sampler runs them in 2 processes.
    Identical dynamics need identical logp and gradient values at every step.
    """
    assert _op_cache_flags(grid_models[True]) == {True}
    assert _op_cache_flags(grid_models[False]) == {False}
    draws = {}
    for cache, model in grid_models.items():
        idata = pm.sample(
            draws=200,
            tune=200,
            chains=4,
            cores=2,
            random_seed=7,
            model=model,
            nuts_sampler=sampler,
            **sample_kw,
        )
        draws[cache] = idata["posterior"]["w"].values
    assert draws[True].shape == (4, 200, 3)
    assert np.isfinite(draws[True]).all()
    # the chains are not copies of one another
    assert np.abs(draws[True][0] - draws[True][1]).max() > 0.1
    np.testing.assert_allclose(draws[True], draws[False], rtol=1e-8, atol=0)


def test_a_hit_returns_arrays_of_its_own(world):
    """On a hit the cache hands out a copy of its successor features, never its memory."""
    w0 = tie_free_weights(world, rng=39, margin=1e-3)[0]
    clear_cache()
    key = policy_cache.key()
    _, psi_miss = policy_cache.solve(key, True, world.arrays, w0, 256, 1e-12)
    Q_hit, psi_hit = policy_cache.solve(key, True, world.arrays, w0, 256, 1e-12)
    assert cache_stats()["hits"] == 1
    np.testing.assert_array_equal(psi_hit, psi_miss)
    psi_hit[...] = np.nan  # scribbling on the result must not reach the cache
    Q_again, psi_again = policy_cache.solve(key, True, world.arrays, w0, 256, 1e-12)
    assert cache_stats()["hits"] == 2
    np.testing.assert_array_equal(psi_again, psi_miss)
    np.testing.assert_array_equal(Q_again, Q_hit)


def test_large_world_at_discount_0999_cached_equals_uncached_and_value_iteration():
    """Above dense_max_states at discount 0.999 a cache miss warm-starts from the cached
    policy, and the envelope's direct solve makes the result the cold solve's, bit for bit."""
    world = pm_birl.GridWorld(size=17, n_features=3, slip=0.1, discount=0.999, seed=3)
    mdp = world.mdp
    from pm_birl import planning

    assert mdp.n_states > planning.DENSE_MAX_STATES
    cached, uncached = _symbolic_fn(0.999), _symbolic_fn(0.999, cache=False)
    arrays = _arrays(mdp)
    clear_cache()
    rng = np.random.default_rng(7)
    w0 = rng.normal(size=3)
    for i in range(6):
        w = w0 + rng.normal(scale=0.3, size=3)
        Q, psi = cached(w, *arrays)
        Qu, psiu = uncached(w, *arrays)
        np.testing.assert_array_equal(Q, Qu)
        np.testing.assert_array_equal(psi, psiu)
        if i < 2:
            vi = planning.value_iteration(mdp, w, tol=1e-10)
            np.testing.assert_allclose(Q, vi.Q, rtol=0, atol=1e-7)
            top2 = np.sort(vi.Q, axis=1)[:, -2:]
            clear = top2[:, 1] - top2[:, 0] > 1e-8  # off the corners' exact ties
            np.testing.assert_array_equal(np.argmax(Q, 1)[clear], vi.policy[clear])
    stats = cache_stats()
    assert stats["misses"] >= 3 and stats["policy_steps"] >= stats["misses"] - 1
