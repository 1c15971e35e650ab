"""Policy evaluation above dense_max_states: the envelope's direct solve, warm-started
Gauss-Seidel with its residual rule, the solver choice, and warm against cold starts.

Discount 0.999 is where a stopping rule on the sweep difference alone fails (it demands a
residual below float64's rounding and runs to ``max_iter``); the residual rule must stop
there with ``||rhs_pi + gamma P_pi X - X|| <= tol``.
"""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import pm_birl
from pm_birl import planning
from pm_birl.planning import evaluation as ev
from pm_birl.planning import kernels
from pm_birl.planning.kernels import SolverSettings
from pm_birl.testing import random_mdp

EPS = np.finfo(np.float64).eps


def reference(mdp, pi, rhs):
    """SciPy's sparse LU of ``(I - gamma P_pi) X = rhs_pi`` (terminal states 0)."""
    S, A = mdp.n_states, mdp.n_actions
    P = sp.csr_array((mdp.probs, mdp.indices, mdp.indptr), shape=(S * A, S))[np.arange(S) * A + pi]
    live = sp.diags((~mdp.terminal).astype(float))
    M = (sp.identity(S) - mdp.discount * (live @ P @ live)).tocsc()
    b = np.where(mdp.terminal[:, None], 0.0, rhs[np.arange(S), pi])
    return spla.splu(M).solve(b)


def residual(mdp, pi, rhs, X):
    """``max |rhs_pi + gamma P_pi X - X|`` over non-terminal states, computed with SciPy."""
    S, A = mdp.n_states, mdp.n_actions
    P = sp.csr_array((mdp.probs, mdp.indices, mdp.indptr), shape=(S * A, S))[np.arange(S) * A + pi]
    r = rhs[np.arange(S), pi] + mdp.discount * (P @ X) - X
    return float(np.max(np.abs(r[~mdp.terminal])))


def grid(size, discount, K=3, seed=0):
    return pm_birl.GridWorld(size=size, n_features=K, slip=0.1, discount=discount, seed=seed)


def policies(mdp, seed):
    """The optimal policy of one weight vector and of a nearby one (differing in some states)."""
    rng = np.random.default_rng(seed)
    w = rng.normal(size=mdp.n_features)
    pi = planning.policy_iteration(mdp, w, dense_max_states=1, solver="direct").policy
    for scale in (0.05, 0.1, 0.2, 0.4, 0.8):
        w2 = w + rng.normal(scale=scale, size=mdp.n_features)
        pi2 = planning.policy_iteration(mdp, w2, dense_max_states=1, solver="direct").policy
        if (pi2 != pi).any():
            return pi, pi2
    raise AssertionError("no nearby policy differs")  # pragma: no cover


# --- the envelope's direct solve ---------------------------------------------------------


@pytest.mark.parametrize("discount", [0.5, 0.95, 0.999])
@pytest.mark.parametrize("seed", range(3))
def test_envelope_solve_matches_sparse_lu(discount, seed):
    mdp = random_mdp(60, 4, 3, n_terminal=4, drop_actions=True, discount=discount, rng=seed)
    rng = np.random.default_rng(seed)
    live = [np.flatnonzero(row) for row in mdp.action_mask]
    pi = np.array([rng.choice(a) if a.size else 0 for a in live], dtype=np.int64)
    pi[mdp.terminal] = 0
    X = ev.evaluate_envelope(mdp.arrays, pi, mdp.features)
    ref = reference(mdp, pi, mdp.features)
    scale = 1.0 + np.max(np.abs(ref))
    np.testing.assert_allclose(X, ref, rtol=0, atol=1e-12 * scale / (1.0 - discount))
    assert np.all(X[mdp.terminal] == 0.0)
    assert residual(mdp, pi, mdp.features, X) <= 64 * EPS * scale
    dense = ev.evaluate_dense(mdp.arrays, pi, mdp.features)
    np.testing.assert_allclose(X, dense, rtol=0, atol=1e-12 * scale / (1.0 - discount))


def test_envelope_is_the_band_of_a_grid_and_its_work_is_exact_for_a_band():
    world = grid(6, 0.95)
    mdp = world.mdp
    pi = np.zeros(mdp.n_states, dtype=np.int64)  # "up" everywhere: slips reach s +- 1, s +- 6
    first, top, lo_ptr, up_ptr = ev.envelope(mdp.arrays, pi)
    s = np.arange(mdp.n_states)
    assert np.all(s - first <= 6) and np.all(s - top <= 6)
    assert lo_ptr[-1] == np.sum(s - first) and up_ptr[-1] == np.sum(s - top)
    # a full lower and upper band of width b: the count of Doolittle's multiply-adds
    n, b = 30, 3
    first = np.maximum(np.arange(n) - b, 0)
    work = ev.envelope_work(first, first.copy())
    brute = sum(
        i - max(first[i], first[k]) for k in range(n) for i in range(first[k], k)
    ) * 2 + sum(k - first[k] for k in range(n))
    assert work == brute


# --- Gauss-Seidel's residual rule, warm and cold, at discount 0.999 -------------------------


def test_residual_target_is_floored_at_rounding():
    assert ev.residual_target(0.9, 1e-6, 10.0, 1.0) == pytest.approx(1e-7)
    # discount 0.999, tol 1e-12, values near 1000: tol (1 - gamma) = 1e-15 is below rounding
    floor = ev.residual_target(0.999, 1e-12, 1000.0, 1.0)
    assert floor == pytest.approx(16 * EPS * 1001.0) and floor > 1e-15


@pytest.mark.parametrize("tol", [1e-6, 1e-10])
def test_warm_started_gauss_seidel_at_discount_0999_meets_its_residual(tol):
    world = grid(10, 0.999)
    mdp, m, rhs = world.mdp, world.mdp.arrays, world.mdp.features
    pi, pi2 = policies(mdp, seed=1)
    exact = reference(mdp, pi2, rhs)
    X_near = ev.evaluate_envelope(m, pi, rhs)  # the cached solution of the nearby policy
    cold, n_cold = ev.evaluate_iterative(m, pi2, rhs, tol, 10_000_000, np.zeros_like(exact))
    warm, n_warm = ev.evaluate_iterative(m, pi2, rhs, tol, 10_000_000, X_near)
    bound = max(tol, ev.residual_target(0.999, tol, np.abs(exact).max(), 1.0) / 1e-3)
    for X in (cold, warm):
        assert residual(mdp, pi2, rhs, X) <= tol * (1 - 0.999) + 64 * EPS * np.abs(exact).max()
        assert residual(mdp, pi2, rhs, X) <= tol
        assert np.max(np.abs(X - exact)) <= bound
    assert np.max(np.abs(cold - warm)) <= 2 * bound  # equal results, cold or warm
    assert n_warm < n_cold < 10_000_000  # the warm start saves sweeps; neither hit the cap


def test_the_kernel_residual_is_scipys():
    world = grid(5, 0.9)
    mdp = world.mdp
    pi, _ = policies(mdp, seed=2)
    X = np.random.default_rng(0).normal(size=(mdp.n_states, mdp.n_features))
    X[mdp.terminal] = 0.0
    assert ev.policy_residual(mdp.arrays, pi, mdp.features, X) == pytest.approx(
        residual(mdp, pi, mdp.features, X), rel=1e-12
    )


# --- the solver choice -----------------------------------------------------------------------


def test_choose_solver_follows_the_settings_and_the_cost_model():
    world = grid(12, 0.95)
    mdp, m, rhs = world.mdp, world.mdp.arrays, world.mdp.features
    pi = np.zeros(mdp.n_states, dtype=np.int64)
    st = SolverSettings(1_000, 1e-10, 100, 100)
    assert ev.choose_solver(m, pi, rhs, st) == ev.DENSE
    for solver in (ev.DIRECT, ev.GAUSS_SEIDEL):
        assert (
            ev.choose_solver(m, pi, rhs, st._replace(dense_max_states=1, solver=solver)) == solver
        )
    auto = st._replace(dense_max_states=1)
    first, top, lo_ptr, up_ptr = ev.envelope(m, pi)
    direct = ev.envelope_work(first, top) + 2.0 * (lo_ptr[-1] + up_ptr[-1]) * 3 + mdp.n_states
    gs = ev.gauss_seidel_work(m, pi, rhs, 1e-10)
    expect = ev.DIRECT if direct <= ev.GS_COST_RATIO * gs else ev.GAUSS_SEIDEL
    assert ev.choose_solver(m, pi, rhs, auto) == expect == ev.DIRECT
    # a loose tolerance at a small discount makes Gauss-Seidel's few sweeps the cheaper
    cheap = grid(12, 0.1).mdp
    assert ev.choose_solver(cheap.arrays, pi, cheap.features, auto._replace(tol=1e-2)) == (
        ev.GAUSS_SEIDEL
    )


# --- policy iteration at discount 0.999 ----------------------------------------------------


def assert_same_greedy_policy(policy, Q_ref, gap=1e-8):
    """``policy`` is greedy in ``Q_ref`` (within ``gap``) and is its argmax off near-ties.

    Slipping into a corner's two walls gives two actions the same outcomes, an exact tie
    that value iteration breaks by rounding and policy iteration by the lowest index.
    """
    rows = np.arange(Q_ref.shape[0])
    best = Q_ref.max(axis=1)
    assert np.all(Q_ref[rows, policy] >= best - gap)
    top2 = np.sort(Q_ref, axis=1)[:, -2:]
    clear = top2[:, 1] - top2[:, 0] > gap
    assert clear.mean() > 0.5
    np.testing.assert_array_equal(policy[clear], np.argmax(Q_ref, axis=1)[clear])


@pytest.mark.parametrize("solver", ["auto", "direct", "gauss_seidel"])
def test_policy_iteration_at_discount_0999_matches_value_iteration(solver):
    world = grid(9, 0.999)
    w = np.random.default_rng(4).normal(size=3)
    vi = planning.value_iteration(world, w, tol=1e-10)
    res = planning.policy_iteration(world, w, dense_max_states=1, solver=solver, tol=1e-10)
    assert_same_greedy_policy(res.policy, vi.Q)
    np.testing.assert_allclose(res.Q, vi.Q, rtol=0, atol=5e-8)
    # its Bellman residual: Q against R + gamma P max_a Q
    mdp = world.mdp
    S, A = mdp.n_states, mdp.n_actions
    P = sp.csr_array((mdp.probs, mdp.indices, mdp.indptr), shape=(S * A, S))
    backup = (mdp.features @ w).ravel() + mdp.discount * (P @ res.Q.max(axis=1))
    assert np.max(np.abs(res.Q.ravel() - backup)) <= 1e-10 * np.abs(w).sum()


def test_warm_start_equals_a_cold_solve_bitwise_with_the_direct_solve():
    """The envelope solve depends on the policy alone: where the solve started cannot show."""
    world = grid(12, 0.999)
    m = world.mdp.arrays
    st = SolverSettings(1, 1e-12, 1_000_000, 10_000, kernels.DIRECT)
    rng = np.random.default_rng(5)
    w0 = rng.normal(size=3)
    pi, psi, _, _ = kernels.policy_iteration(m, w0, np.zeros(144, np.int64), st)
    resolved = 0
    for _ in range(8):
        w = w0 + rng.normal(scale=0.3, size=3)
        wpi, wpsi, wQ, steps = kernels.warm_start(m, w, pi, psi, st)
        cpi, cpsi, cQ, _ = kernels.policy_iteration(m, w, np.zeros(144, np.int64), st)
        np.testing.assert_array_equal(wpi, cpi)
        np.testing.assert_array_equal(wpsi, cpsi)
        np.testing.assert_array_equal(wQ, cQ)
        resolved += steps > 0
        pi, psi = wpi, wpsi
    assert resolved >= 2


def test_warm_start_with_gauss_seidel_is_within_tol_of_a_cold_solve():
    world = grid(8, 0.999)
    m = world.mdp.arrays
    tol = 1e-9
    bound = max(tol, 16 * EPS * 1001.0 / (1 - 0.999))  # values at most 1 / (1 - gamma)
    st = SolverSettings(1, tol, 10_000_000, 10_000, kernels.GAUSS_SEIDEL)
    rng = np.random.default_rng(6)
    w0 = rng.normal(size=3)
    pi, psi, _, _ = kernels.policy_iteration(m, w0, np.zeros(64, np.int64), st)
    for _ in range(4):
        w = w0 + rng.normal(scale=0.3, size=3)
        wpi, wpsi, wQ, _ = kernels.warm_start(m, w, pi, psi, st)
        cpi, cpsi, cQ, _ = kernels.policy_iteration(m, w, np.zeros(64, np.int64), st)
        np.testing.assert_array_equal(wpi, cpi)
        np.testing.assert_allclose(wpsi, cpsi, rtol=0, atol=2 * bound)
        X = kernels.state_values(m, wpi, wpsi)
        assert kernels.policy_residual(m, wpi, world.mdp.features, X) <= tol
