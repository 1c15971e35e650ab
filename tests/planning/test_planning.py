"""The planner's public functions against independent dense NumPy references.

``pm_birl.testing.dense_optimal_q`` (dense policy iteration on the full ``P[s, a, s']``
tensor) is the reference for ``Q*``; policy evaluation and successor features are checked
against dense linear solves written here.
"""

import resource
import warnings

import numpy as np
import pytest
import scipy.sparse as sp

from pm_birl import GridWorld, planning
from pm_birl.errors import ParameterError, WorldError
from pm_birl.mdp import CompiledMDP
from pm_birl.testing import dense_optimal_q, dense_transitions, random_mdp

ATOL = 1e-8

#: (S, A, K, successors, n_terminal, drop_actions): non-square sizes, terminals, masks.
SHAPES = [
    (7, 3, 5, 3, 0, False),
    (7, 3, 5, 2, 2, True),
    (30, 4, 2, 2, 0, False),
    (30, 4, 2, 2, 4, True),
    (20, 5, 3, 1, 3, True),  # deterministic transitions
    (12, 1, 3, 3, 2, False),  # a single action slot
    (1, 2, 2, 1, 0, False),  # a single state with self loops
]
DISCOUNTS = [0.0, 0.5, 0.99]
SEEDS = [0, 1]
CASES = [
    pytest.param(
        shape,
        d,
        seed,
        id=f"S{shape[0]}-A{shape[1]}-K{shape[2]}-T{shape[4]}-"
        f"{'drop' if shape[5] else 'full'}-g{d}-seed{seed}",
    )
    for shape in SHAPES
    for d in DISCOUNTS
    for seed in SEEDS
]


def make(shape, discount, seed):
    S, A, K, m, n_terminal, drop = shape
    rng = np.random.default_rng(1000 * seed + 17 * S + A)
    mdp = random_mdp(
        S, A, K, successors=m, discount=discount, n_terminal=n_terminal, drop_actions=drop, rng=rng
    )
    w = rng.normal(size=K)
    return mdp, w


def assert_q_close(Q, Q_ref, mdp, atol=ATOL):
    """Same -inf pattern (unavailable pairs), 0 in terminal states, finite entries close."""
    Q = np.asarray(Q)
    assert Q.shape == (mdp.n_states, mdp.n_actions)
    live = mdp.action_mask & ~mdp.terminal[:, None]
    unavailable = ~mdp.action_mask & ~mdp.terminal[:, None]
    assert np.all(np.isneginf(Q[unavailable]))
    assert np.all(Q[mdp.terminal] == 0.0)
    assert np.all(np.isfinite(Q[live]))
    np.testing.assert_allclose(Q[live], Q_ref[live], rtol=0, atol=atol)


def random_policy(mdp, rng):
    """A random deterministic policy over the available actions (any slot in terminals)."""
    pi = np.zeros(mdp.n_states, dtype=np.int64)
    for s in range(mdp.n_states):
        pi[s] = rng.choice(np.flatnonzero(mdp.action_mask[s]))
    return pi


def random_stochastic_policy(mdp, rng):
    probs = np.zeros((mdp.n_states, mdp.n_actions))
    for s in range(mdp.n_states):
        avail = np.flatnonzero(mdp.action_mask[s])
        probs[s, avail] = rng.dirichlet(np.ones(avail.size))
    return probs


def dense_policy_values(mdp, probs, rhs):
    """Dense reference: ``X = solve(I - gamma P_pi, rhs_pi)`` and ``Y[s, a] = rhs + gamma P X``.

    ``probs`` is a stochastic policy ``(S, A)``; ``rhs`` is ``(S, A)`` or ``(S, A, K)``.
    Arriving in a terminal state ends the episode (value 0 there).
    """
    S, A = mdp.n_states, mdp.n_actions
    P = dense_transitions(mdp)
    P[mdp.terminal] = 0.0
    rhs = np.where(mdp.action_mask.reshape(S, A, *([1] * (rhs.ndim - 2))), rhs, 0.0)
    rhs = np.where(mdp.terminal.reshape(S, 1, *([1] * (rhs.ndim - 2))), 0.0, rhs)
    P_pi = np.einsum("sa,sat->st", probs, P)
    rhs_pi = np.einsum("sa,sa...->s...", probs, rhs)
    X = np.linalg.solve(np.eye(S) - mdp.discount * P_pi, rhs_pi)
    Y = rhs + mdp.discount * np.einsum("sat,t...->sa...", P, X)
    return X, Y


def one_hot(mdp, pi):
    probs = np.zeros((mdp.n_states, mdp.n_actions))
    probs[np.arange(mdp.n_states), pi] = 1.0
    return probs


# --- Q* against the dense reference ---------------------------------------------------------


@pytest.mark.parametrize(("shape", "discount", "seed"), CASES)
def test_every_solver_matches_the_dense_reference(shape, discount, seed):
    mdp, w = make(shape, discount, seed)
    Q_ref = dense_optimal_q(mdp, w)
    for method in ("auto", "policy_iteration", "value_iteration"):
        assert_q_close(planning.optimal_q(mdp, w, method=method), Q_ref, mdp)

    vi = planning.value_iteration(mdp, w)
    assert_q_close(vi.Q, Q_ref, mdp)
    pi_ = planning.policy_iteration(mdp, w)
    assert_q_close(pi_.Q, Q_ref, mdp)
    # above dense_max_states: Gauss-Seidel sweeps and the envelope's direct solve
    gs = planning.policy_iteration(mdp, w, dense_max_states=1, solver="gauss_seidel")
    assert_q_close(gs.Q, Q_ref, mdp)
    env = planning.policy_iteration(mdp, w, dense_max_states=1, solver="direct")
    assert_q_close(env.Q, Q_ref, mdp)

    V_ref = np.where(mdp.terminal, 0.0, Q_ref.max(axis=1))
    for res in (vi, pi_, gs, env):
        assert res.n_iter >= 1
        np.testing.assert_allclose(res.V, V_ref, rtol=0, atol=ATOL)
        live = ~mdp.terminal
        assert np.all(mdp.action_mask[np.flatnonzero(live), res.policy[live]])
        np.testing.assert_allclose(
            Q_ref[np.flatnonzero(live), res.policy[live]], V_ref[live], rtol=0, atol=ATOL
        )
        assert np.all(res.policy[mdp.terminal] == 0)
    assert vi.psi is None
    for res in (pi_, gs, env):  # psi are the successor features of the returned policy
        assert res.psi.shape == (mdp.n_states, mdp.n_actions, mdp.n_features)
        available = mdp.action_mask | mdp.terminal[:, None]
        assert_q_close(np.where(available, res.psi @ w, -np.inf), Q_ref, mdp)


@pytest.mark.parametrize(("shape", "discount", "seed"), CASES)
def test_policy_iteration_warm_started_from_random_policies(shape, discount, seed):
    mdp, w = make(shape, discount, seed)
    Q_ref = dense_optimal_q(mdp, w)
    rng = np.random.default_rng(seed + 99)
    for _ in range(3):
        pi0 = random_policy(mdp, rng)
        before = pi0.copy()
        assert_q_close(planning.policy_iteration(mdp, w, policy=pi0).Q, Q_ref, mdp)
        for solver in ("gauss_seidel", "direct"):
            res = planning.policy_iteration(mdp, w, policy=pi0, dense_max_states=1, solver=solver)
            assert_q_close(res.Q, Q_ref, mdp)
        np.testing.assert_array_equal(pi0, before)  # the warm start is not modified


@pytest.mark.parametrize("discount", DISCOUNTS)
def test_warm_start_from_the_optimal_policy_takes_one_step(discount):
    mdp, w = make((30, 4, 2, 2, 4, True), discount, 3)
    res = planning.policy_iteration(mdp, w)
    again = planning.policy_iteration(mdp, w, policy=res.policy)
    assert again.n_iter == 1
    np.testing.assert_array_equal(again.policy, res.policy)


def test_grid_world_with_goals_matches_the_reference():
    world = GridWorld(size=6, n_features=3, slip=0.2, discount=0.9, seed=4, goals=[(0, 0), 20])
    w = np.array([1.0, -0.5, 0.25])
    Q_ref = dense_optimal_q(world.mdp, w)
    for method in ("auto", "policy_iteration", "value_iteration"):
        assert_q_close(planning.optimal_q(world, w, method=method), Q_ref, world.mdp)


# --- conventions and the greedy policy ------------------------------------------------------


def test_unavailable_actions_are_minus_inf_and_terminal_states_zero():
    mdp, w = make((20, 5, 3, 2, 5, True), 0.9, 7)
    assert (~mdp.action_mask[~mdp.terminal]).any()  # the case is not vacuous
    for Q in (
        planning.optimal_q(mdp, w, method="policy_iteration"),
        planning.optimal_q(mdp, w, method="value_iteration"),
        planning.policy_iteration(mdp, w, dense_max_states=1).Q,
    ):
        live = ~mdp.terminal
        assert np.array_equal(np.isneginf(Q[live]), ~mdp.action_mask[live])
        assert np.all(Q[mdp.terminal] == 0.0)


@pytest.mark.parametrize("seed", range(6))
def test_optimal_policy_is_greedy_in_optimal_q(seed):
    mdp, w = make((30, 4, 2, 3, 3, True), 0.95, seed)
    Q = planning.optimal_q(mdp, w)
    for method in ("auto", "policy_iteration", "value_iteration"):
        pi = planning.optimal_policy(mdp, w, method=method)
        assert pi.shape == (mdp.n_states,) and pi.dtype == np.int64
        live = np.flatnonzero(~mdp.terminal)
        assert np.all(mdp.action_mask[live, pi[live]])
        np.testing.assert_array_equal(pi[live], np.argmax(Q[live], axis=1))
        assert np.all(pi[mdp.terminal] == 0)


def test_optimal_q_accepts_worlds_and_refuses_bad_arguments():
    world = GridWorld(size=4, n_features=2, seed=0)
    w = [1.0, -1.0]
    np.testing.assert_array_equal(planning.optimal_q(world, w), planning.optimal_q(world.mdp, w))
    assert planning.as_mdp(world) is world.mdp
    with pytest.raises(TypeError, match="world"):
        planning.optimal_q(object(), w)
    with pytest.raises(ParameterError, match="method"):
        planning.optimal_q(world, w, method="newton")
    with pytest.raises(ParameterError, match=r"`w` must have shape \(2,\)"):
        planning.optimal_q(world, [1.0, 2.0, 3.0])
    with pytest.raises(ParameterError, match="`w`"):
        planning.optimal_q(world, [1.0, np.nan])
    for tol in (0.0, -1e-3, np.inf):
        with pytest.raises(ParameterError, match="tol"):
            planning.value_iteration(world, w, tol=tol)
    with pytest.raises(WorldError, match="policy"):
        planning.policy_iteration(world, w, policy=np.zeros(3, dtype=np.int64))
    with pytest.raises(WorldError, match="policy"):
        planning.policy_iteration(world, w, policy=np.full(16, 4))
    for bad in ("lu", None, 1):
        with pytest.raises(ParameterError, match=r"`solver` must be one of \('auto'"):
            planning.policy_iteration(world, w, solver=bad)
        with pytest.raises(ParameterError, match="`solver`"):
            planning.successor_features(world, np.zeros(16, dtype=np.int64), solver=bad)


def test_an_unavailable_warm_start_action_is_refused():
    mdp, w = make((20, 5, 3, 2, 3, True), 0.9, 2)
    s, a = np.argwhere(~mdp.action_mask & ~mdp.terminal[:, None])[0]
    pi0 = random_policy(mdp, np.random.default_rng(0))
    pi0[s] = a
    with pytest.raises(WorldError, match=rf"`policy`\[{s}\] = {a} is not an available action"):
        planning.policy_iteration(mdp, w, policy=pi0)


# --- successor features and policy evaluation -----------------------------------------------


@pytest.mark.parametrize(("shape", "discount", "seed"), CASES)
def test_successor_features_give_q_pi_of_random_policies(shape, discount, seed):
    mdp, _ = make(shape, discount, seed)
    rng = np.random.default_rng(seed + 5)
    for _ in range(2):
        pi = random_policy(mdp, rng)
        _, psi_ref = dense_policy_values(mdp, one_hot(mdp, pi), mdp.features)
        for kwargs in (
            {},
            {"dense_max_states": 1, "solver": "gauss_seidel"},
            {"dense_max_states": 1, "solver": "direct"},
        ):
            psi = planning.successor_features(mdp, pi, **kwargs)
            assert psi.shape == (mdp.n_states, mdp.n_actions, mdp.n_features)
            assert np.all(psi[~mdp.action_mask] == 0.0)
            assert np.all(psi[mdp.terminal] == 0.0)
            np.testing.assert_allclose(psi, psi_ref, rtol=0, atol=ATOL)
            for _ in range(3):  # Q^pi = psi @ w for any w
                w = rng.normal(size=mdp.n_features)
                _, Q_pi = dense_policy_values(mdp, one_hot(mdp, pi), mdp.features @ w)
                live = mdp.action_mask & ~mdp.terminal[:, None]
                np.testing.assert_allclose((psi @ w)[live], Q_pi[live], rtol=0, atol=ATOL)


@pytest.mark.parametrize(("shape", "discount", "seed"), CASES)
def test_policy_evaluation_of_deterministic_and_stochastic_policies(shape, discount, seed):
    mdp, w = make(shape, discount, seed)
    rng = np.random.default_rng(seed + 11)
    R = mdp.features @ w
    for _ in range(2):
        pi = random_policy(mdp, rng)
        V_ref, _ = dense_policy_values(mdp, one_hot(mdp, pi), R)
        V = planning.policy_evaluation(mdp, pi, w)
        assert V.shape == (mdp.n_states,)
        np.testing.assert_allclose(V, V_ref, rtol=0, atol=ATOL)
        np.testing.assert_allclose(
            planning.policy_evaluation(mdp, one_hot(mdp, pi), w), V_ref, rtol=0, atol=ATOL
        )

        probs = random_stochastic_policy(mdp, rng)
        V_ref, _ = dense_policy_values(mdp, probs, R)
        V = planning.policy_evaluation(mdp, probs, w)
        np.testing.assert_allclose(V, V_ref, rtol=0, atol=ATOL)
        assert np.all(V[mdp.terminal] == 0.0)


def test_policy_evaluation_of_the_optimal_policy_is_v_star():
    mdp, w = make((30, 4, 2, 2, 4, True), 0.95, 5)
    Q_ref = dense_optimal_q(mdp, w)
    V = planning.policy_evaluation(mdp, planning.optimal_policy(mdp, w), w)
    np.testing.assert_allclose(V, np.where(mdp.terminal, 0.0, Q_ref.max(axis=1)), atol=ATOL)
    uniform = planning.policy_evaluation(mdp, planning.uniform_policy(mdp), w)
    assert np.all(uniform <= V + ATOL)  # no policy beats the optimal one


def test_policy_evaluation_refuses_malformed_policies():
    mdp, w = make((7, 3, 5, 2, 2, True), 0.9, 0)
    S, A = mdp.n_states, mdp.n_actions
    good = random_stochastic_policy(mdp, np.random.default_rng(0))
    with pytest.raises(WorldError, match=r"shape \(S, A\)"):
        planning.policy_evaluation(mdp, good[:, :2], w)
    neg = good.copy()
    s = int(np.flatnonzero(mdp.action_mask.sum(axis=1) > 1)[0])
    a0, a1 = np.flatnonzero(mdp.action_mask[s])[:2]
    neg[s, a0], neg[s, a1] = -0.5, neg[s, a0] + neg[s, a1] + 0.5
    with pytest.raises(WorldError, match=">= 0"):
        planning.policy_evaluation(mdp, neg, w)
    off = good.copy()
    off[0] *= 0.5
    with pytest.raises(WorldError, match=r"`policy`\[0\] sums to"):
        planning.policy_evaluation(mdp, off, w)
    masked = np.argwhere(~mdp.action_mask)
    if masked.size:
        bad = good.copy()
        bad[tuple(masked[0])] = 0.1
        with pytest.raises(WorldError, match="unavailable"):
            planning.policy_evaluation(mdp, bad, w)
    with pytest.raises(WorldError, match="policy"):
        planning.policy_evaluation(mdp, np.full(S, A), w)
    with pytest.raises(WorldError, match="policy"):
        planning.policy_evaluation(mdp, np.zeros(S), w)  # float action indices
    with pytest.raises(WorldError, match="policy"):
        planning.successor_features(mdp, np.zeros(S + 1, dtype=np.int64))


# --- Boltzmann and uniform policies ---------------------------------------------------------


def test_boltzmann_policy_is_a_softmax_over_available_actions():
    mdp, w = make((20, 5, 3, 2, 3, True), 0.9, 1)
    Q = planning.optimal_q(mdp, w)
    for beta in (0.1, 1.0, 10.0):
        p = planning.boltzmann_policy(Q, beta, mdp.action_mask)
        live = ~mdp.terminal
        np.testing.assert_allclose(p[live].sum(axis=1), 1.0, atol=1e-12)
        assert np.all(p[~mdp.action_mask] == 0.0)
        s = int(np.flatnonzero(live)[0])
        avail = mdp.action_mask[s]
        e = np.exp(beta * (Q[s, avail] - Q[s, avail].max()))
        np.testing.assert_allclose(p[s, avail], e / e.sum(), rtol=1e-12)
    # the default mask is the finite entries of Q: same result on the live states
    p_default = planning.boltzmann_policy(Q, 2.0)
    np.testing.assert_allclose(
        p_default[~mdp.terminal], planning.boltzmann_policy(Q, 2.0, mdp.action_mask)[~mdp.terminal]
    )
    # a large beta is the greedy policy; huge values do not overflow
    p = planning.boltzmann_policy(Q, 1e6, mdp.action_mask)
    live = np.flatnonzero(~mdp.terminal)
    np.testing.assert_allclose(p[live, np.argmax(Q[live], axis=1)], 1.0)
    p = planning.boltzmann_policy(np.array([[1e6, 1e6 + 1.0, -np.inf]]), 1.0)
    np.testing.assert_allclose(p, [[1 / (1 + np.e), np.e / (1 + np.e), 0.0]])


def test_boltzmann_policy_rows_without_an_available_action_are_zero_without_warnings():
    Q = np.array([[1.0, 2.0, -np.inf], [-np.inf, -np.inf, -np.inf], [0.0, 0.0, 0.0]])
    mask = np.array([[True, True, False], [False, False, False], [False, False, False]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        p_default = planning.boltzmann_policy(Q, 3.0)
        p_mask = planning.boltzmann_policy(Q, 3.0, mask)
    for p in (p_default, p_mask):
        assert np.all(np.isfinite(p))
        np.testing.assert_allclose(p[0].sum(), 1.0)
        np.testing.assert_array_equal(p[1], 0.0)
    np.testing.assert_array_equal(p_mask[2], 0.0)  # terminal row masked out: zeros
    np.testing.assert_allclose(p_default[2], 1 / 3)  # all finite, no mask: uniform

    world = GridWorld(size=4, n_features=2, seed=0, goals=[0, 15])
    Q = planning.optimal_q(world, [1.0, -1.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        p = planning.boltzmann_policy(Q, 5.0, world.mdp.action_mask)
    np.testing.assert_array_equal(p[[0, 15]], 0.0)
    np.testing.assert_allclose(np.delete(p, [0, 15], axis=0).sum(axis=1), 1.0)


@pytest.mark.parametrize("beta", [0.0, -1.0, np.nan, np.inf])
def test_boltzmann_policy_refuses_a_bad_beta(beta):
    with pytest.raises(ParameterError, match="beta"):
        planning.boltzmann_policy(np.zeros((2, 2)), beta)


def test_uniform_policy():
    mdp, _ = make((20, 5, 3, 2, 3, True), 0.9, 1)
    p = planning.uniform_policy(mdp)
    n = mdp.action_mask.sum(axis=1)
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    np.testing.assert_allclose(p[mdp.action_mask], np.repeat(1.0 / n, n))
    assert np.all(p[~mdp.action_mask] == 0.0)


# --- scale ----------------------------------------------------------------------------------


def sparse_random_mdp(S, A, m, K, discount, seed):
    """A large random CompiledMDP built with vectorised NumPy (``m`` successors per pair)."""
    rng = np.random.default_rng(seed)
    indices = rng.integers(S, size=(S * A, m))
    probs = rng.dirichlet(np.ones(m), size=S * A)
    return CompiledMDP(
        indptr=np.arange(0, S * A * m + 1, m, dtype=np.int64),
        indices=indices.ravel(),
        probs=probs.ravel(),
        features=rng.normal(size=(S, A, K)),
        discount=discount,
    )


def bellman_residual(mdp, Q, w):
    """``max |Q - (R + gamma P max_a Q)|`` with a SciPy sparse product (no dense matrix)."""
    V = np.where(mdp.terminal, 0.0, Q.max(axis=1))
    P = sp.csr_array(
        (mdp.probs, mdp.indices, mdp.indptr), shape=(mdp.n_states * mdp.n_actions, mdp.n_states)
    )
    backup = (mdp.features @ w).ravel() + mdp.discount * (P @ V)
    return float(np.max(np.abs(Q.ravel() - backup)))


def test_value_iteration_scales_to_20000_states_without_dense_matrices():
    S, A = 20_000, 5
    mdp = sparse_random_mdp(S, A, 2, 3, 0.95, seed=0)
    w = np.array([1.0, -0.5, 0.3])
    peak_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    res = planning.value_iteration(mdp, w, tol=1e-10)
    peak_growth_mib = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - peak_before) / 1024
    assert res.Q.shape == (S, A) and np.all(np.isfinite(res.Q))
    assert bellman_residual(mdp, res.Q, w) <= 1e-9
    assert peak_growth_mib < 500  # one dense S x S float64 matrix would be 3.2 GB
    # the default method picks value iteration for large worlds, to the same answer
    np.testing.assert_allclose(planning.optimal_q(mdp, w), res.Q, rtol=0, atol=1e-9)


def test_policy_iteration_on_a_large_world_uses_the_sparse_evaluation():
    mdp = sparse_random_mdp(3_000, 4, 3, 2, 0.9, seed=1)
    w = np.array([0.7, -1.2])
    vi = planning.value_iteration(mdp, w, tol=1e-11)
    pi_ = planning.policy_iteration(mdp, w)  # S > DENSE_MAX_STATES: Gauss-Seidel
    assert mdp.n_states > planning.DENSE_MAX_STATES
    np.testing.assert_allclose(pi_.Q, vi.Q, rtol=0, atol=1e-8)
    assert bellman_residual(mdp, pi_.Q, w) <= 1e-8
