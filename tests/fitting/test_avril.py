"""AVRIL: TD-term construction, the loss gradient, the fit's output form, recovery, bad input."""

import time

import numpy as np
import pytensor.tensor as pt
import pytest
from pytensor.gradient import verify_grad

import pm_birl
from pm_birl.data.demonstrations import Demonstrations
from pm_birl.errors import DemonstrationError, ParameterError, WorldError
from pm_birl.fitting.avril import avril, avril_loss, loss_data, td_terms
from pm_birl.mdp import CompiledMDP
from pm_birl.metrics import normalized_evd


def _flat(s, a, A=4):
    return s * A + a


# --- TD terms on hand-made trajectories ---------------------------------------------------
@pytest.fixture
def tiny():
    # 2x2 deterministic grid: 0 (0,0), 1 (0,1), 2 (1,0), 3 (1,1); up, right, down, left
    return pm_birl.GridWorld(size=2, n_features=2, slip=0.0, seed=0)


def test_consecutive_pairs_of_a_trajectory_give_sampled_terms(tiny):
    # trajectory 0: 0 -right-> 1 -down-> 3 -left-> (2); trajectory 1: (2, up) alone
    demos = Demonstrations([0, 1, 3, 2], [1, 2, 3, 0], trajectory=[0, 0, 0, 1])
    terms = td_terms(tiny.mdp, demos, pairs="demonstrated")
    assert terms.pair.tolist() == [_flat(0, 1), _flat(1, 2), _flat(3, 3), _flat(2, 0)]
    assert terms.sampled.tolist() == [True, True, False, False]
    T = terms.target_matrix(16)
    expect = np.zeros((4, 16))
    expect[0, _flat(1, 2)] = 1.0  # the demonstrated successor (1, down)
    expect[1, _flat(3, 3)] = 1.0  # (3, left)
    expect[2, _flat(2, 0)] = 1.0  # last pair: 3 -left-> 2, where the demo takes "up"
    expect[3, _flat(0, 1)] = 1.0  # alone: 2 -up-> 0, where the demo takes "right"
    np.testing.assert_array_equal(T, expect)
    assert terms.n_demo_without == 0
    # "all" adds the 12 undemonstrated pairs, each with its expected successor
    every = td_terms(tiny.mdp, demos, pairs="all")
    assert every.n_terms == 16 and int((~every.demonstrated).sum()) == 12
    j = int(np.flatnonzero(every.pair == _flat(0, 3))[0])  # 0 -left-> wall -> 0
    assert every.target_matrix(16)[j].tolist() == [1.0 if q == _flat(0, 1) else 0.0 for q in
                                                   range(16)]  # fmt: skip


def test_trajectory_order_is_by_position_within_each_id(tiny):
    # interleaved ids: pairs 0 and 2 form trajectory 5, pairs 1 and 3 trajectory 7
    demos = Demonstrations([0, 2, 1, 0], [1, 0, 2, 1], trajectory=[5, 7, 5, 7])
    terms = td_terms(tiny.mdp, demos, pairs="demonstrated")
    T = terms.target_matrix(16)
    # pair 2, (1, down), leads to state 3, which has no demonstrated action: no term
    assert terms.pair.tolist() == [_flat(0, 1), _flat(2, 0), _flat(0, 1)]
    assert terms.sampled.tolist() == [True, True, False]
    assert terms.n_demo_without == 1
    assert T[0, _flat(1, 2)] == 1.0  # (0, right) -> (1, down)
    assert T[1, _flat(0, 1)] == 1.0  # (2, up) -> (0, right)
    assert T[2, _flat(1, 2)] == 1.0  # last pair (0, right): expected successor (1, down)


def test_impossible_successor_raises(tiny):
    demos = Demonstrations([0, 3], [1, 0], trajectory=[0, 0])  # 0 -right-> 1, not 3
    with pytest.raises(DemonstrationError, match=r"P\(s'=3 \| s=0, a=1\) = 0"):
        td_terms(tiny.mdp, demos)


def test_pairs_with_an_undemonstrated_successor_get_no_term_and_are_counted(tiny):
    demos = Demonstrations([0], [1])  # 0 -right-> 1, and state 1 has no demonstration
    terms = td_terms(tiny.mdp, demos, pairs="demonstrated")
    assert terms.n_terms == 0 and terms.n_demo_without == 1
    every = td_terms(tiny.mdp, demos, pairs="all")
    # only moves that land back in state 0 are defined: up and left from 0, left from 1,
    # up from 2
    assert sorted(every.pair.tolist()) == sorted(
        [_flat(0, 0), _flat(0, 3), _flat(1, 3), _flat(2, 0)]
    )
    assert every.n_demo_without == 1 and every.n_other_without == 16 - 1 - 4
    assert every.counts()["td_other_pairs_without"] == 11


def test_expected_terms_match_the_dense_transition_model():
    world = pm_birl.GridWorld(size=3, n_features=2, slip=0.3, seed=1, goals=[(2, 2)])
    mdp = world.mdp
    S, A = mdp.n_states, mdp.n_actions
    rng = np.random.default_rng(0)
    live = np.flatnonzero(~mdp.terminal)
    # two demonstrated actions in state 0, one elsewhere: pi_D(. | 0) = (1/2, 1/2)
    states = np.concatenate([[0], live])
    actions = np.concatenate([[2], rng.integers(0, A, size=live.size)])
    actions[1] = 1
    demos = Demonstrations(states, actions)
    terms = td_terms(mdp, demos, pairs="all")
    P = mdp.transition_matrix().toarray()  # (S * A, S)
    Pi = np.zeros((S, S * A))
    for s, a in zip(states, actions, strict=True):
        Pi[s, s * A + a] += 1.0
    Pi /= np.maximum(Pi.sum(axis=1, keepdims=True), 1.0)  # terminal rows stay 0
    np.testing.assert_allclose(terms.target_matrix(S * A), (P @ Pi)[terms.pair], atol=1e-15)
    assert not terms.sampled.any()
    assert terms.n_terms == int(mdp.action_mask[live].sum())  # every live pair: one term


# --- the loss -----------------------------------------------------------------------------
@pytest.mark.parametrize("reward", ["linear", "tabular"])
def test_loss_gradient_matches_finite_differences(reward):
    world = pm_birl.GridWorld(size=2, n_features=2, slip=0.2, seed=0, goals=[3])
    mdp = world.mdp
    demos = Demonstrations([0, 1, 2, 0], [1, 2, 3, 2], trajectory=[0, 0, 1, 2])
    terms = td_terms(mdp, demos, pairs="all")
    assert terms.sampled.any() and (~terms.sampled).any()
    data = loss_data(mdp, demos, terms)
    rng = np.random.default_rng(3)
    shape = (2,) if reward == "linear" else (4, 4)

    def loss(q, mu, ls):
        return avril_loss(
            q, mu, ls, data, reward=reward, beta=1.7, lam=0.8, prior_scale=1.3,
            discount=mdp.discount,
        )  # fmt: skip

    point = [rng.normal(size=(4, 4)), rng.normal(size=shape), 0.3 * rng.normal(size=shape)]
    verify_grad(loss, point, rng=np.random.default_rng(4), abs_tol=1e-6, rel_tol=1e-6)


def test_loss_value_matches_a_direct_numpy_evaluation():
    world = pm_birl.GridWorld(size=2, n_features=2, slip=0.2, seed=0, goals=[3])
    mdp = world.mdp
    demos = Demonstrations([0, 1, 2], [1, 2, 3], trajectory=[0, 0, 1])
    terms = td_terms(mdp, demos, pairs="all")
    rng = np.random.default_rng(5)
    q, mu, ls = rng.normal(size=(4, 4)), rng.normal(size=2), 0.2 * rng.normal(size=2)
    beta, lam, p, g = 2.0, 0.5, 1.5, mdp.discount
    value = avril_loss(
        pt.as_tensor(q), pt.as_tensor(mu), pt.as_tensor(ls), loss_data(mdp, demos, terms),
        beta=beta, lam=lam, prior_scale=p, discount=g,
    ).eval()  # fmt: skip
    bc = 0.0
    for s, a in zip(demos.states, demos.actions, strict=True):
        z = np.where(mdp.action_mask[s], beta * q[s], -np.inf)
        bc += z[a] - np.log(np.exp(z - z.max()).sum()) - z.max()
    sig = np.exp(ls)
    kl = np.sum(np.log(p / sig) + (sig**2 + mu**2) / (2 * p**2) - 0.5)
    phi = mdp.features.reshape(16, 2)[terms.pair]
    x = q.reshape(-1)[terms.pair] - g * terms.target_matrix(16) @ q.reshape(-1)
    m, v = phi @ mu, phi**2 @ sig**2
    td = np.sum(-0.5 * (x - m) ** 2 / v - 0.5 * np.log(2 * np.pi * v))
    assert value == pytest.approx(-bc + kl - lam * td, rel=1e-12)


# --- the fit ------------------------------------------------------------------------------
def _grid_task(seed: int, n_features: int = 4):
    world = pm_birl.GridWorld(size=8, n_features=n_features, slip=0.1, seed=seed)
    w = np.random.default_rng(seed).normal(size=n_features)
    return world, w, pm_birl.demonstrate(world, w, rng=seed)


def test_fit_returns_draws_in_the_posterior_form():
    world = pm_birl.GridWorld(size=3, n_features=2, slip=0.1, seed=0)
    demos = pm_birl.demonstrate(world, [1.0, -1.0], rng=0)
    res = avril(world, demos, n_steps=50, n_draws=30, random_seed=7)
    post = res.idata["posterior"]
    assert post["w"].dims == ("chain", "draw", "feature") and post["w"].shape == (1, 30, 2)
    assert list(post["feature"].values) == ["f0", "f1"]
    assert post.attrs["method"] == "avril" and post.attrs["point_estimate"] is False
    assert res.method == "avril" and res.diagnosis is None and res.seconds > 0
    assert res.idata["optimization"]["loss"].shape == (50,)
    assert res.idata["variational"]["q_table"].shape == (9, 4)
    # the path of the variational mean ends at the fitted mean, and moved on the way
    path = res.idata["optimization"]["w"]
    assert path.dims == ("step", "feature") and path.shape == (50, 2)
    np.testing.assert_array_equal(path.values[-1], res.idata["variational"]["mu"].values)
    assert not np.allclose(path.values[0], path.values[-1])
    again = avril(world, demos, n_steps=50, n_draws=30, random_seed=7)
    np.testing.assert_array_equal(post["w"].values, again.idata["posterior"]["w"].values)
    other = avril(world, demos, n_steps=50, n_draws=30, random_seed=8)
    assert not np.array_equal(post["w"].values, other.idata["posterior"]["w"].values)
    # the draws are N(mu, sigma^2) of the fitted q(w)
    var = res.idata["variational"]
    big = avril(world, demos, n_steps=50, n_draws=20000, random_seed=1).idata
    np.testing.assert_allclose(big["posterior"]["w"].std(("chain", "draw")), var["sigma"],
                               rtol=0.05)  # fmt: skip


def test_linear_avril_recovers_the_8x8_reward():
    world, w, demos = _grid_task(0)
    res = avril(world, demos, random_seed=0)
    loss = res.idata["optimization"]["loss"].values
    assert loss[-100:].mean() < loss[:100].mean()
    assert normalized_evd(world, w, res.w_mean()) <= 0.1


def test_tabular_avril_recovers_the_8x8_reward_through_the_projection():
    world, w, demos = _grid_task(1)
    res = avril(world, demos, reward="tabular", n_steps=2000, random_seed=1)
    post = res.idata["posterior"]
    assert post.attrs["projection_rank"] == 4 and post.attrs["projection_pairs"] == 256
    assert res.idata["variational"]["mu"].dims == ("state", "action")
    assert normalized_evd(world, w, res.w_mean()) <= 0.1


def test_demonstrated_only_td_terms_carry_no_reward_information_with_a_q_table():
    # With full state coverage, state-only features and the paper's TD terms, nothing ties
    # the Q values of undemonstrated actions to the reward: every Q(s, a_demo) rises alike,
    # the weights all move up together (each by its number of cells, not by its reward) and
    # the estimate's policy is worse than random.
    world, w, demos = _grid_task(0)
    res = avril(world, demos, td_pairs="demonstrated", random_seed=0)
    mu = res.idata["variational"]["mu"].values
    assert (mu > 0).all()
    assert normalized_evd(world, w, res.w_mean()) > 0.5


@pytest.mark.slow
@pytest.mark.parametrize("reward", ["linear", "tabular"])
def test_avril_recovery_over_10_seeds(reward, capsys):
    rows = []
    for seed in range(10):
        world, w, demos = _grid_task(seed)
        start = time.perf_counter()
        res = avril(world, demos, reward=reward, random_seed=seed)
        rows.append((seed, normalized_evd(world, w, res.w_mean()), time.perf_counter() - start))
    nevd = np.array([r[1] for r in rows])
    with capsys.disabled():
        print(f"\nAVRIL {reward}: seed nEVD seconds")
        for seed, n, s in rows:
            print(f"  {seed:>2}  {n:.4f}  {s:.2f}")
        print(f"  median nEVD {np.median(nevd):.4f}, max {nevd.max():.4f}")
    assert np.median(nevd) <= 0.1


# --- bad input ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"reward": "quadratic"}, r"`reward` must be one of \('linear', 'tabular'\)"),
        ({"td_pairs": "some"}, r"`td_pairs` must be one of"),
        ({"lam": -0.5}, r"`lam` must be a finite number >= 0, got -0.5"),
        ({"lam": float("nan")}, r"`lam`"),
        ({"n_steps": 0}, r"`n_steps` must be an int >= 1, got 0"),
        ({"n_steps": 2.5}, r"`n_steps`"),
        ({"learning_rate": 0.0}, r"`learning_rate`"),
        ({"n_draws": 0}, r"`n_draws` must be an int >= 1"),
        ({"beta": -1.0}, r"`beta`"),
        ({"prior_scale": 0}, r"`prior_scale`"),
        ({"random_seed": -3}, r"`random_seed`"),
        ({"random_seed": "x"}, r"`random_seed`"),
        ({"feature_coords": ["a"]}, r"`feature_coords` must hold 2 entries"),
    ],
)
def test_bad_parameters_raise_parameter_error(kwargs, match, tiny):
    demos = Demonstrations([0], [1])
    with pytest.raises(ParameterError, match=match):
        avril(tiny, demos, **kwargs)


def test_bad_world_and_demos_raise(tiny):
    with pytest.raises(WorldError, match="`world` must be a pm_birl world"):
        avril("grid", Demonstrations([0], [1]))
    with pytest.raises(DemonstrationError, match="must be pm_birl.Demonstrations"):
        avril(tiny, [(0, 1)])
    with pytest.raises(DemonstrationError, match="out of range"):
        avril(tiny, Demonstrations([9], [1]))


def test_linear_reward_refuses_zero_features_on_a_td_pair():
    # two states that swap: state 1's features are all 0
    mdp = CompiledMDP(
        indptr=np.array([0, 1, 2]), indices=np.array([1, 0]), probs=np.array([1.0, 1.0]),
        features=np.array([[[1.0, 0.0]], [[0.0, 0.0]]]), discount=0.9,
    )  # fmt: skip
    demos = Demonstrations([0, 1], [0, 0])
    with pytest.raises(WorldError, match=r"features\[s=1, a=0, :\] are all 0"):
        avril(mdp, demos)
    res = avril(mdp, demos, reward="tabular", n_steps=20, n_draws=5, random_seed=0)
    assert res.idata["posterior"]["w"].shape == (1, 5, 2)


# --- whether the result can be trusted ------------------------------------------------------
def _readme_task(coverage):
    world = pm_birl.GridWorld(size=8, n_features=4, slip=0.1, discount=0.95, seed=0)
    w_true = np.array([1.0, -1.0, 0.5, -0.5])
    return world, pm_birl.demonstrate(world, w_true, coverage=coverage, rng=1)


def _avril_log(caplog, world, demos):
    from pm_birl.fitting.avril.fit import td_rank

    with caplog.at_level("INFO", logger="pm_birl.fitting.avril.fit"):
        avril(world, demos, beta=5.0, n_steps=20, n_draws=10, random_seed=0)
    rank = td_rank(world.mdp, td_terms(world.mdp, demos))
    return rank, [(r.levelname, r.getMessage()) for r in caplog.records]


def test_td_terms_that_miss_reward_directions_say_the_result_cannot_be_trusted(caplog):
    """The README's 50% coverage: 2 of 32 demonstrated pairs have a TD term and the TD
    terms' features span 2 of 4 directions (normalised EVD 1.9 measured: worse than
    random); the warning says so."""
    rank, records = _avril_log(caplog, *_readme_task(0.5))
    assert rank == 2
    [(level, message)] = [r for r in records if r[0] == "WARNING"]
    assert "span 2 of the 4 reward directions" in message
    assert "cannot be trusted" in message and "30 of 32 demonstrated pairs" in message


def test_no_td_term_at_all_says_the_result_is_the_prior(caplog):
    rank, records = _avril_log(caplog, *_readme_task(0.25))
    assert rank == 0
    [(level, message)] = [r for r in records if r[0] == "WARNING"]
    assert "q(w) is the prior" in message and "cannot be trusted" in message


def test_td_terms_that_span_every_direction_do_not_warn(caplog):
    """75% coverage: 34 of 48 pairs lack a TD term, but the rest span all 4 directions
    (normalised EVD 0.008 measured): information, not a warning. Full coverage: silent."""
    rank, records = _avril_log(caplog, *_readme_task(0.75))
    assert rank == 4
    assert not [r for r in records if r[0] == "WARNING"]
    assert any("the result stands" in m and "34 of 48" in m for _, m in records)
    caplog.clear()
    rank, records = _avril_log(caplog, *_readme_task(1.0))
    assert rank == 4
    assert not [m for _, m in records if "TD term" in m and "no TD term" in m]
