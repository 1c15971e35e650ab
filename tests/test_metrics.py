"""Recovery metrics: EVD, normalized EVD, policy accuracy, centred cosine, posterior summaries."""

from types import SimpleNamespace

import numpy as np
import pytest
import xarray as xr

from pm_birl import metrics
from pm_birl.errors import ParameterError, WorldError
from pm_birl.fitting.result import FitResult, load
from pm_birl.mdp import CompiledMDP
from pm_birl.metrics import (
    centred_cosine,
    cosine_similarity,
    expected_value_difference,
    normalized_evd,
    policy_accuracy,
    posterior_metrics,
)
from pm_birl.testing import dense_optimal_q, dense_transitions, random_mdp


# --- worlds and an independent dense reference ----------------------------------------
def _replace(mdp: CompiledMDP, **kw) -> CompiledMDP:
    args = dict(
        indptr=mdp.indptr,
        indices=mdp.indices,
        probs=mdp.probs,
        features=mdp.features,
        discount=mdp.discount,
        action_mask=mdp.action_mask,
        terminal=mdp.terminal,
    )
    args.update(kw)
    return CompiledMDP(**args)


def _one_hot_state_action(mdp: CompiledMDP) -> CompiledMDP:
    S, A = mdp.n_states, mdp.n_actions
    return _replace(mdp, features=np.eye(S * A).reshape(S, A, S * A))


def _one_hot_state(mdp: CompiledMDP) -> CompiledMDP:
    S, A = mdp.n_states, mdp.n_actions
    return _replace(mdp, features=np.repeat(np.eye(S)[:, None, :], A, axis=1))


def _action_independent(n_states=10, n_actions=2, n_features=3, *, features=None, rng=0):
    """Every action of a state has the same successor distribution."""
    rng = np.random.default_rng(rng)
    S, A = n_states, n_actions
    indptr, indices, probs = [0], [], []
    for _ in range(S):
        nxt = np.sort(rng.choice(S, size=3, replace=False))
        p = rng.dirichlet(np.ones(3))
        for _ in range(A):
            indices.extend(nxt.tolist())
            probs.extend(p.tolist())
            indptr.append(len(indices))
    if features is None:
        features = rng.normal(size=(S, A, n_features))
    return CompiledMDP(
        indptr=np.array(indptr),
        indices=np.array(indices),
        probs=np.array(probs),
        features=features,
        discount=0.9,
    )


def _dense_value(mdp: CompiledMDP, pi: np.ndarray, w: np.ndarray) -> np.ndarray:
    S = mdp.n_states
    P = dense_transitions(mdp)[np.arange(S), pi]
    r = (mdp.features @ w)[np.arange(S), pi]
    P[mdp.terminal] = 0.0
    r[mdp.terminal] = 0.0
    return np.linalg.solve(np.eye(S) - mdp.discount * P, r)


def _dense_policy(mdp: CompiledMDP, w: np.ndarray) -> np.ndarray:
    return np.argmax(dense_optimal_q(mdp, w), axis=1)


WORLDS = {
    "plain": dict(n_states=12, n_actions=3, n_features=4, rng=0),
    "terminal+masked": dict(
        n_states=14, n_actions=4, n_features=5, n_terminal=2, drop_actions=True, rng=1
    ),
}


@pytest.fixture(params=list(WORLDS), scope="module")
def world(request):
    return random_mdp(**WORLDS[request.param])


@pytest.fixture(scope="module")
def w_true(world):
    return np.random.default_rng(42).normal(size=world.n_features)


def _estimates(world, n=12, seed=7):
    return np.random.default_rng(seed).normal(size=(n, world.n_features))


# --- EVD and normalized EVD -----------------------------------------------------------
def test_perfect_estimate(world, w_true):
    assert expected_value_difference(world, w_true, w_true) == 0.0
    assert normalized_evd(world, w_true, w_true) == 0.0
    assert policy_accuracy(world, w_true, w_true) == 1.0


def test_evd_matches_dense_reference(world, w_true):
    v_star = _dense_value(world, _dense_policy(world, w_true), w_true)
    for w_est in _estimates(world, n=6):
        v_est = _dense_value(world, _dense_policy(world, w_est), w_true)
        starts = world.start_states
        ref = np.mean(v_star[starts] - v_est[starts])
        assert expected_value_difference(world, w_true, w_est) == pytest.approx(ref, abs=1e-9)
        one = expected_value_difference(world, w_true, w_est, start_states=np.array([0]))
        assert one == pytest.approx(v_star[0] - v_est[0], abs=1e-9)
    # the normalizer is the EVD of the uniform random policy, by a dense solve
    S, A = world.n_states, world.n_actions
    P = dense_transitions(world)
    m = world.action_mask / world.action_mask.sum(axis=1, keepdims=True)
    P_u = np.einsum("sa,sat->st", m, P)
    r_u = (m * np.where(world.action_mask, world.features @ w_true, 0.0)).sum(axis=1)
    P_u[world.terminal] = 0.0
    r_u[world.terminal] = 0.0
    v_unif = np.linalg.solve(np.eye(S) - world.discount * P_u, r_u)
    denom = np.mean((v_star - v_unif)[world.start_states])
    assert A > 1 and denom > 0
    w_est = _estimates(world, n=1)[0]
    nevd = normalized_evd(world, w_true, w_est)
    evd = expected_value_difference(world, w_true, w_est)
    assert nevd == pytest.approx(evd / denom, rel=1e-9, abs=1e-12)


def test_evd_nonnegative_and_bounded_by_worst_policy(world, w_true):
    worst = normalized_evd(world, w_true, -w_true)
    assert worst > 0
    for w_est in _estimates(world, n=20, seed=3):
        assert expected_value_difference(world, w_true, w_est) >= 0.0
        nevd = normalized_evd(world, w_true, w_est)
        # -w_true's optimal policy minimises V under w_true in every state at once
        assert 0.0 <= nevd <= worst + 1e-9


def test_nevd_of_reversed_reward_is_two_when_transitions_ignore_the_action():
    # V^pi = (I - gamma P)^-1 r_pi with P independent of pi, so with two actions the
    # uniform policy's value is the mean of the best and the worst policy's values.
    mdp = _action_independent()
    w = np.array([1.0, -0.5, 2.0])
    assert normalized_evd(mdp, w, -w) == pytest.approx(2.0, rel=1e-9)


def test_scale_invariance(world, w_true):
    for w_est in _estimates(world, n=5, seed=11):
        nevd = normalized_evd(world, w_true, w_est)
        assert normalized_evd(world, w_true, 3.0 * w_est) == pytest.approx(nevd, abs=1e-12)
        assert normalized_evd(world, 2.5 * w_true, w_est) == pytest.approx(nevd, abs=1e-12)
        evd = expected_value_difference(world, w_true, w_est)
        assert expected_value_difference(world, 3.0 * w_true, w_est) == pytest.approx(3.0 * evd)
        acc = policy_accuracy(world, w_true, w_est)
        assert policy_accuracy(world, w_true, 3.0 * w_est) == acc


@pytest.mark.parametrize("one_hot", [_one_hot_state_action, _one_hot_state])
def test_constant_shift_with_one_hot_features_changes_nothing(one_hot):
    mdp = one_hot(random_mdp(8, 3, 2, rng=5))  # no terminal states
    w_true = np.random.default_rng(0).normal(size=mdp.n_features)
    for w_est in (w_true + 7.0, 2.0 * (w_true - 3.0)):
        assert normalized_evd(mdp, w_true, w_est) == pytest.approx(0.0, abs=1e-12)
        assert expected_value_difference(mdp, w_true, w_est) == pytest.approx(0.0, abs=1e-9)
        assert policy_accuracy(mdp, w_true, w_est) == 1.0
        assert centred_cosine(w_true, w_est) == pytest.approx(1.0, abs=1e-12)
        assert cosine_similarity(w_true, w_est, centre=False) < 0.999


def test_nevd_undefined_when_every_policy_is_equally_good(world):
    with pytest.raises(ParameterError, match="undefined"):
        normalized_evd(world, np.zeros(world.n_features), np.ones(world.n_features))
    # a single action per state: there is only one policy
    single = random_mdp(6, 1, 2, rng=0)
    with pytest.raises(ParameterError, match="undefined"):
        normalized_evd(single, np.array([1.0, -1.0]), np.array([0.5, 0.2]))
    assert expected_value_difference(single, np.array([1.0, -1.0]), np.array([0.5, 0.2])) == 0


def test_start_states(world, w_true):
    w_est = _estimates(world, n=1, seed=5)[0]
    default = expected_value_difference(world, w_true, w_est)
    explicit = expected_value_difference(world, w_true, w_est, start_states=world.start_states)
    assert explicit == default
    assert normalized_evd(world, w_true, w_est, start_states=[0, 1]) >= 0.0
    S = world.n_states
    for bad in ([-1], [S], np.array([0.0, 1.0]), [], [[0, 1]]):
        with pytest.raises(ParameterError, match="start_states"):
            expected_value_difference(world, w_true, w_est, start_states=bad)
        with pytest.raises(ParameterError, match="start_states"):
            normalized_evd(world, w_true, w_est, start_states=bad)


# --- policy accuracy ------------------------------------------------------------------
def test_policy_accuracy_matches_dense_reference(world, w_true):
    Q = dense_optimal_q(world, w_true)
    live = ~world.terminal
    accs = []
    for w_est in _estimates(world, n=8, seed=13):
        pi = _dense_policy(world, w_est)
        q_pi = Q[np.arange(world.n_states), pi]
        ref = np.mean((q_pi >= Q.max(axis=1) - 1e-9)[live])
        acc = policy_accuracy(world, w_true, w_est)
        assert acc == pytest.approx(ref)
        assert (acc * live.sum()) == pytest.approx(round(acc * live.sum()))
        accs.append(acc)
    # the estimates are partly right, at several accuracies (measured 0.08 to 0.75): the
    # comparison checks the counting, not only the all-right and all-wrong cases
    assert 0.0 < min(accs) and max(accs) < 1.0 and len(set(accs)) >= 4


@pytest.mark.parametrize(("eps", "expected"), [(1e-13, 1.0), (1e-3, 0.0)])
def test_policy_accuracy_counts_ties_as_correct(eps, expected):
    # action 1 beats action 0 by eps * w[0] in every state, and leads to the same place
    rng = np.random.default_rng(1)
    f = rng.normal(size=(10, 1, 2))
    features = np.concatenate([f, f + np.array([eps, 0.0])], axis=1)
    mdp = _action_independent(features=features)
    w = np.array([1.0, 0.3])
    assert policy_accuracy(mdp, w, w) == 1.0
    assert policy_accuracy(mdp, w, -w) == expected


# --- cosine ---------------------------------------------------------------------------
def test_cosine_values():
    a = np.array([1.0, 2.0, 4.0])
    assert centred_cosine(a, a) == pytest.approx(1.0)
    assert centred_cosine(a, -a) == pytest.approx(-1.0)
    assert centred_cosine(a, 5 * a + 3) == pytest.approx(1.0)
    b = np.array([0.5, -1.0, 2.0])
    ac, bc = a - a.mean(), b - b.mean()
    expected = ac @ bc / np.linalg.norm(ac) / np.linalg.norm(bc)
    assert centred_cosine(a, b) == pytest.approx(expected)
    assert cosine_similarity(a, b) == centred_cosine(a, b)
    assert cosine_similarity(a, b, centre=False) == pytest.approx(
        a @ b / np.linalg.norm(a) / np.linalg.norm(b)
    )
    # a constant vector has a direction when not centred
    assert cosine_similarity([2.0, 2.0], [1.0, 1.0], centre=False) == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("w_true", "w_est", "match"),
    [
        ([2.0, 2.0, 2.0], [1.0, 2.0, 3.0], "`w_true` has zero norm after subtracting its mean"),
        ([1.0, 2.0, 3.0], [0.0, 0.0, 0.0], "`w_est` has zero norm"),
        ([1.0], [2.0], "zero norm"),
        ([1.0, 2.0], [1.0, 2.0, 3.0], r"same shape .*\(2,\) and \(3,\)"),
        ([1.0, np.nan], [1.0, 2.0], "`w_true` must be finite"),
        ([[1.0, 2.0]], [1.0, 2.0], r"`w_true` must be a 1-D array, got shape \(1, 2\)"),
        ([], [], "must not be empty"),
    ],
)
def test_cosine_refuses(w_true, w_est, match):
    with pytest.raises(ParameterError, match=match):
        centred_cosine(w_true, w_est)


def test_uncentred_cosine_refuses_zero_vector():
    with pytest.raises(ParameterError, match="`w_est` has zero norm"):
        cosine_similarity([1.0, 2.0], [0.0, 0.0], centre=False)


# --- bad inputs -----------------------------------------------------------------------
@pytest.mark.parametrize(
    "fn", [expected_value_difference, normalized_evd, policy_accuracy], ids=lambda f: f.__name__
)
def test_metric_inputs_are_validated(fn, world, w_true):
    K = world.n_features
    w = np.ones(K)
    with pytest.raises(ParameterError, match=rf"`w_true` must have shape \({K},\).*\({K + 1},\)"):
        fn(world, np.ones(K + 1), w)
    with pytest.raises(ParameterError, match=rf"`w_est` must have shape \({K},\).*\({K - 1},\)"):
        fn(world, w, np.ones(K - 1))
    with pytest.raises(ParameterError, match="`w_est` must be finite"):
        fn(world, w, np.full(K, np.inf))
    with pytest.raises(ParameterError, match=r"`w_true` must be a 1-D array, got shape \(1, "):
        fn(world, w[None], w)
    with pytest.raises(TypeError, match="world"):
        fn("grid", w, w)
    # a world is anything with a compiled .mdp
    assert fn(SimpleNamespace(mdp=world), w_true, w_true) == fn(world, w_true, w_true)


# --- posterior summaries --------------------------------------------------------------
def _expected(world, w_true, w_hat):
    return {
        "nevd": normalized_evd(world, w_true, w_hat),
        "evd": expected_value_difference(world, w_true, w_hat),
        "policy_accuracy": policy_accuracy(world, w_true, w_hat),
        "cosine": centred_cosine(w_true, w_hat),
    }


def test_posterior_metrics_from_draws(world, w_true):
    draws = w_true + np.random.default_rng(0).normal(scale=0.5, size=(40, world.n_features))
    got = posterior_metrics(world, w_true, draws)
    assert set(got) == {"nevd", "evd", "policy_accuracy", "cosine"}
    assert all(isinstance(v, float) for v in got.values())
    assert got == pytest.approx(_expected(world, w_true, draws.mean(axis=0)))


def test_posterior_metrics_from_datatree(world, w_true):
    K = world.n_features
    rng = np.random.default_rng(1)
    x = w_true + rng.normal(scale=0.5, size=(2, 30, K))
    post = xr.Dataset(
        {"theta": (("chain", "draw", "feature"), x), "beta": (("chain", "draw"), x[..., 0])},
        coords={"feature": list(world.feature_names)},
    )
    idata = xr.DataTree.from_dict({"posterior": post})
    got = posterior_metrics(world, w_true, idata, var_name="theta")
    assert got == pytest.approx(_expected(world, w_true, x.reshape(-1, K).mean(axis=0)))
    # dims in another order give the same answer
    swapped = xr.DataTree.from_dict({"posterior": post.transpose("feature", "draw", "chain")})
    assert posterior_metrics(world, w_true, swapped, var_name="theta") == pytest.approx(got)

    with pytest.raises(ParameterError, match="'w' is not a posterior variable.*theta"):
        posterior_metrics(world, w_true, idata)
    with pytest.raises(ParameterError, match=r"dims \(chain, draw, feature\)"):
        posterior_metrics(world, w_true, idata, var_name="beta")
    with pytest.raises(ParameterError, match="no 'posterior' group"):
        posterior_metrics(world, w_true, xr.DataTree.from_dict({"prior": post}))
    with pytest.raises(ParameterError, match="Dataset"):
        posterior_metrics(world, w_true, post)
    bad_k = xr.DataTree.from_dict({"posterior": post.isel(feature=slice(0, K - 1))})
    with pytest.raises(ParameterError, match=rf"\(n_draws, {K}\).*\(60, {K - 1}\)"):
        posterior_metrics(world, w_true, bad_k, var_name="theta")


def _result_forms(world, w_true, tmp_path, seed=8):
    """The same posterior as every form a result comes in, and its flat draws."""
    K = world.n_features
    x = w_true + np.random.default_rng(seed).normal(scale=0.5, size=(2, 20, K))
    post = xr.Dataset(
        {"w": (("chain", "draw", "feature"), x)}, coords={"feature": list(world.feature_names)}
    )
    post.attrs["method"] = "nuts"
    tree = xr.DataTree.from_dict({"posterior": post})
    fresh = FitResult(tree, None, "nuts", 1.5)
    loaded = load(fresh.save(tmp_path / "result.nc"))
    holder = SimpleNamespace(idata=tree)  # e.g. a TrajectoryFit or an ExperimentResult
    forms = {"datatree": tree, "fit_result": fresh, "loaded": loaded, "holder": holder}
    return forms, x.reshape(-1, K)


@pytest.mark.parametrize("form", ["datatree", "fit_result", "loaded", "holder"])
def test_posterior_metrics_take_every_form_of_a_result(world, w_true, tmp_path, form):
    forms, flat = _result_forms(world, w_true, tmp_path)
    result = forms[form]
    assert posterior_metrics(world, w_true, result) == posterior_metrics(world, w_true, flat)
    pi = _dense_policy(world, w_true)
    risk, want = (
        metrics.policy_return_var(world, pi, result),
        metrics.policy_return_var(world, pi, flat),
    )
    np.testing.assert_array_equal(risk.returns, want.returns)
    evd = metrics.posterior_evd(world, w_true, result, n_draws=5)
    np.testing.assert_array_equal(
        evd.nevd, metrics.posterior_evd(world, w_true, flat, n_draws=5).nevd
    )


def test_posterior_metrics_refuse_a_non_result_by_its_type_in_one_short_line(world, w_true):
    class Opaque:
        def __repr__(self):
            return "x" * 5000

    with pytest.raises(ParameterError) as err:
        posterior_metrics(world, w_true, Opaque())
    assert "xxxx" not in str(err.value)  # the value's repr is never shown
    with pytest.raises(ParameterError, match=r"FitResult.*Dataset \(a single group") as err:
        metrics.posterior_evd(world, w_true, xr.Dataset())
    assert len(str(err.value)) < 500
    empty = FitResult(xr.DataTree(), None, "nuts", 1.0)
    with pytest.raises(ParameterError, match="`draws_or_idata` has no 'posterior' group"):
        posterior_metrics(world, w_true, empty)
    not_a_tree = SimpleNamespace(idata={"posterior": 1})
    with pytest.raises(ParameterError, match="`w_draws_or_idata` must be"):
        metrics.policy_return_var(world, _dense_policy(world, w_true), not_a_tree)


@pytest.mark.parametrize(
    ("draws", "match"),
    [
        (lambda K: np.ones(K), "must be a 2-D array"),
        (lambda K: np.ones((3, K + 1)), r"draws of shape \(3, "),
        (lambda K: np.zeros((0, K)), "no draws"),
        (lambda K: np.full((3, K), np.nan), "must be finite"),
    ],
)
def test_posterior_metrics_refuses_bad_draws(world, w_true, draws, match):
    with pytest.raises(ParameterError, match=match):
        posterior_metrics(world, w_true, draws(world.n_features))


def test_public_api():
    assert set(metrics.__all__) == {
        "expected_value_difference",
        "normalized_evd",
        "policy_accuracy",
        "centred_cosine",
        "cosine_similarity",
        "posterior_metrics",
        "PolicyRisk",
        "policy_return_var",
        "PosteriorEVD",
        "posterior_evd",
        "compare",
        "held_out_log_likelihood",
        "held_out_elpd",
        "HeldOutELPD",
    }


# --- policy_return_var (B-REX risk) ---------------------------------------------------
def _dense_feature_counts(mdp: CompiledMDP, probs: np.ndarray) -> np.ndarray:
    """``(I - gamma P_pi)^-1 phi_pi``, shape (S, K), by dense NumPy solves."""
    S = mdp.n_states
    P = np.einsum("sa,sat->st", probs, dense_transitions(mdp))
    phi = np.einsum("sa,sak->sk", probs, np.where(mdp.action_mask[..., None], mdp.features, 0))
    P[mdp.terminal] = 0.0
    phi[mdp.terminal] = 0.0
    return np.linalg.solve(np.eye(S) - mdp.discount * P, phi)


def _stochastic(mdp: CompiledMDP, seed: int) -> np.ndarray:
    x = np.random.default_rng(seed).random((mdp.n_states, mdp.n_actions))
    x = np.where(mdp.action_mask, x, 0.0)
    n = x.sum(axis=1, keepdims=True)
    return np.divide(x, n, out=np.zeros_like(x), where=n > 0)


def test_policy_return_var_matches_a_dense_reference(world, w_true):
    S, A, K = world.n_states, world.n_actions, world.n_features
    draws = w_true + np.random.default_rng(2).normal(scale=0.7, size=(500, K))
    pi = _dense_policy(world, w_true)
    det = np.zeros((S, A))
    det[np.arange(S), pi] = 1.0
    for policy, probs in ((pi, det), (_stochastic(world, 3), None)):
        probs = policy if probs is None else probs
        mu = _dense_feature_counts(world, probs)[world.start_states].mean(axis=0)
        risk = metrics.policy_return_var(world, policy, draws, alpha=0.1)
        assert isinstance(risk, metrics.PolicyRisk)
        np.testing.assert_allclose(risk.feature_counts, mu, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(risk.returns, draws @ mu, rtol=1e-9, atol=1e-12)
        assert risk.mean == pytest.approx(float(np.mean(draws @ mu)), rel=1e-9)
        assert risk.value_at_risk == pytest.approx(float(np.quantile(draws @ mu, 0.1)), rel=1e-9)
        tail = (draws @ mu)[draws @ mu <= risk.value_at_risk]
        assert risk.conditional_value_at_risk == pytest.approx(tail.mean(), rel=1e-9)
        assert risk.conditional_value_at_risk <= risk.value_at_risk <= risk.mean
        assert risk.alpha == 0.1 and risk.returns.shape == (500,)
    # the mean return of the optimal policy under the mean draw is the mean of V*
    risk = metrics.policy_return_var(world, pi, np.tile(w_true, (3, 1)))
    v = _dense_value(world, pi, w_true)[world.start_states].mean()
    assert risk.mean == pytest.approx(v, rel=1e-9) and risk.value_at_risk == pytest.approx(v)


def test_policy_return_var_ranks_the_optimal_policy_above_a_random_one(world, w_true):
    draws = w_true + np.random.default_rng(4).normal(scale=0.05, size=(200, world.n_features))
    best = metrics.policy_return_var(world, _dense_policy(world, w_true), draws)
    rand = metrics.policy_return_var(world, _stochastic(world, 5), draws)
    assert best.mean > rand.mean and best.value_at_risk > rand.value_at_risk


def test_policy_return_var_from_a_datatree_and_start_states(world, w_true):
    K = world.n_features
    x = w_true + np.random.default_rng(6).normal(scale=0.5, size=(2, 50, K))
    post = xr.Dataset(
        {"w": (("chain", "draw", "feature"), x)}, coords={"feature": list(world.feature_names)}
    )
    pi = _dense_policy(world, w_true)
    from_tree = metrics.policy_return_var(
        world, pi, xr.DataTree.from_dict({"posterior": post.transpose("feature", "chain", "draw")})
    )
    from_array = metrics.policy_return_var(world, pi, x.reshape(-1, K))
    np.testing.assert_allclose(from_tree.returns, from_array.returns, rtol=1e-14)
    assert from_tree.value_at_risk == from_array.value_at_risk
    live = np.flatnonzero(~world.terminal)[:2]
    one = metrics.policy_return_var(world, pi, x.reshape(-1, K), start_states=live)
    mu = _dense_feature_counts(world, np.eye(world.n_actions)[pi])[live].mean(axis=0)
    np.testing.assert_allclose(one.feature_counts, mu, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(
    ("draws", "kwargs", "error", "match"),
    [
        ("ok", dict(alpha=0.0), ParameterError, r"`alpha` must be a number in \(0, 1\)"),
        ("ok", dict(alpha=1.0), ParameterError, "`alpha`"),
        ("ok", dict(alpha=np.nan), ParameterError, "`alpha`"),
        ("ok", dict(alpha=True), ParameterError, "`alpha`"),
        ("ok", dict(alpha="0.05"), ParameterError, "`alpha`"),
        ("ok", dict(start_states=[]), ParameterError, "at least one state"),
        ("ok", dict(start_states=[99]), ParameterError, r"`start_states`\[0\] = 99"),
        (np.zeros((0, 4)), {}, ParameterError, "no draws"),
        (np.zeros((5, 3)), {}, ParameterError, r"shape \(n_draws, 4\)"),
        (np.zeros(4), {}, ParameterError, "2-D"),
        (np.full((2, 4), np.nan), {}, ParameterError, "finite"),
        ("no-posterior", {}, ParameterError, "no 'posterior' group"),
        ("no-w", {}, ParameterError, "no posterior variable 'w'"),
        ("dataset", {}, ParameterError, "DataTree.*single group"),
        ("bad-policy", {}, WorldError, "policy"),
    ],
)
def test_policy_return_var_refuses_bad_input(draws, kwargs, error, match):
    world = random_mdp(**WORLDS["plain"])
    pi = _dense_policy(world, np.ones(4))
    post = xr.Dataset({"theta": (("chain", "draw", "feature"), np.zeros((1, 3, 4)))})
    if isinstance(draws, str):
        draws = {
            "ok": np.zeros((3, 4)),
            "no-posterior": xr.DataTree.from_dict({"prior": post}),
            "no-w": xr.DataTree.from_dict({"posterior": post}),
            "dataset": post,
            "bad-policy": np.zeros((3, 4)),
        }[draws]
        if match == "policy":
            pi = np.full(world.n_states, world.n_actions)
    with pytest.raises(error, match=match):
        metrics.policy_return_var(world, pi, draws, **kwargs)


# --- posterior_evd ----------------------------------------------------------------------
def test_posterior_evd_scores_each_draw_like_normalized_evd(world, w_true):
    from pm_birl.metrics import posterior_evd

    draws = w_true + np.random.default_rng(3).normal(scale=0.8, size=(30, world.n_features))
    got = posterior_evd(world, w_true, draws, n_draws=None)
    want = [normalized_evd(world, w_true, d) for d in draws]
    np.testing.assert_allclose(got.nevd, want, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(
        got.evd, [expected_value_difference(world, w_true, d) for d in draws], rtol=1e-12
    )
    assert got.mean == pytest.approx(np.mean(want))
    assert got.quantile(0.5) == pytest.approx(np.median(want))
    np.testing.assert_array_equal(got.draws, np.arange(30))
    # the truth itself loses nothing
    assert posterior_evd(world, w_true, np.tile(w_true, (3, 1))).mean == 0.0


def test_posterior_evd_thins_evenly_and_reads_a_datatree(world, w_true):
    from pm_birl.metrics import posterior_evd

    x = w_true + np.random.default_rng(4).normal(scale=0.5, size=(2, 50, world.n_features))
    idata = xr.DataTree.from_dict(
        {"posterior": xr.Dataset({"w": (("chain", "draw", "feature"), x)})}
    )
    got = posterior_evd(world, w_true, idata, n_draws=10)
    assert got.draws.tolist() == np.linspace(0, 99, 10).round().astype(int).tolist()
    flat = x.reshape(-1, world.n_features)
    assert got.nevd[3] == pytest.approx(normalized_evd(world, w_true, flat[got.draws[3]]))
    for bad in (0, 2.5, True):
        with pytest.raises(ParameterError, match="`n_draws`"):
            posterior_evd(world, w_true, idata, n_draws=bad)
    with pytest.raises(ParameterError, match="no 'posterior' group"):
        posterior_evd(world, w_true, xr.DataTree.from_dict({"prior": idata["posterior"]}))
