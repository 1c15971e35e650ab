"""PolicyWalk: input checks, the compiled kernels, the PyMC step protocol, and the posterior.

The posterior is checked twice: against the exact lattice posterior of a 2-feature world,
enumerated point by point with the planner (fast), and against NUTS (nutpie, slow).
"""

from __future__ import annotations

import arviz as az
import numpy as np
import pymc as pm
import pytest
from scipy.special import logsumexp

import pm_birl
from pm_birl.errors import ParameterError
from pm_birl.fitting.policy_walk import PolicyWalk, PolicyWalkState
from pm_birl.fitting.policy_walk import kernels as pwk
from pm_birl.likelihoods.spec import model_spec


@pytest.fixture(scope="module")
def small():
    """4x4 grid, 2 features, half coverage, beta 1, uniform(-2, 2): a wide posterior."""
    world = pm_birl.GridWorld(size=4, n_features=2, slip=0.1, seed=0)
    demos = pm_birl.demonstrate(world, [1.0, -1.0], coverage=0.5, rng=0)
    model = pm_birl.boltzmann_model(world, demos, beta=1.0, prior="uniform", prior_scale=2.0)
    return world, demos, model


@pytest.fixture(scope="module")
def sharp():
    """4x4 grid, 2 features, full coverage, beta 5: large log ratios between neighbours."""
    world = pm_birl.GridWorld(size=4, n_features=2, slip=0.1, seed=1)
    demos = pm_birl.demonstrate(world, [1.0, -0.5], rng=0)
    model = pm_birl.boltzmann_model(world, demos, beta=5.0, prior="normal", prior_scale=1.0)
    return world, demos, model


def _boltzmann_logpost(mdp, demos, w, beta, scale):
    """Independent reference: uniform(-scale, scale) prior + Boltzmann loglik, in NumPy."""
    if np.any(np.abs(w) >= scale):
        return -np.inf
    Q = pm_birl.optimal_q(mdp, w)
    logits = np.where(mdp.action_mask, beta * Q, -np.inf)[demos.states]
    ll = logits[np.arange(len(demos)), demos.actions] - logsumexp(logits, axis=1)
    return ll.sum() - len(w) * np.log(2 * scale)


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"delta": 0.0}, "delta"),
        ({"delta": -0.1}, "delta"),
        ({"delta": 0.1, "rmax": 0.0}, "rmax"),
        ({"delta": 0.5, "rmax": 0.2}, "delta"),
        ({"delta": 0.1, "n_steps": 0}, "n_steps"),
    ],
)
def test_bad_parameters_raise(small, kwargs, match):
    _, _, model = small
    with model, pytest.raises(ParameterError, match=match):
        PolicyWalk(**kwargs)


def test_vars_must_be_w():
    world = pm_birl.GridWorld(size=3, n_features=2, seed=0)
    demos = pm_birl.demonstrate(world, [1.0, -1.0], rng=0)
    model = pm_birl.boltzmann_model(
        world, demos, beta=pm.Gamma.dist(alpha=2.0, beta=0.5), prior="normal"
    )
    with model:
        with pytest.raises(ParameterError, match="vars"):
            PolicyWalk([model["beta"]], delta=0.1, rmax=3.0)
        with pytest.raises(ParameterError, match="vars"):
            PolicyWalk([model["w"], model["beta"]], delta=0.1, rmax=3.0)


@pytest.mark.parametrize(
    ("prior", "scale", "rmax"),
    [("normal", 1.5, 7.5), ("laplace", 0.5, 7.5), ("uniform", 2.0, 2.0)],
)
def test_rmax_defaults_to_a_box_derived_from_the_prior(prior, scale, rmax):
    """5 scales of a normal prior, 15 of a Laplace one, a uniform prior's own box."""
    from pm_birl.fitting.policy_walk.step import RMAX_PRIOR_SCALES

    assert RMAX_PRIOR_SCALES == {"uniform": 1.0, "normal": 5.0, "laplace": 15.0}
    world = pm_birl.GridWorld(size=3, n_features=2, seed=0)
    demos = pm_birl.demonstrate(world, [1.0, -1.0], rng=0)
    model = pm_birl.boltzmann_model(world, demos, prior=prior, prior_scale=scale)
    with model:
        step = PolicyWalk(delta=0.1)
    assert step.rmax == pytest.approx(rmax)
    assert step.nmax == round(rmax / 0.1)
    with model:  # an explicit rmax still wins
        assert PolicyWalk(delta=0.1, rmax=1.0).nmax == 10


def test_custom_prior_and_foreign_model_raise():
    world = pm_birl.GridWorld(size=3, n_features=2, seed=0)
    demos = pm_birl.demonstrate(world, [1.0, -1.0], rng=0)
    model = pm_birl.boltzmann_model(world, demos, prior=pm.StudentT.dist(nu=3, shape=2))
    with model, pytest.raises(ParameterError, match="custom prior"):
        PolicyWalk(delta=0.1, rmax=2.0)
    with pm.Model() as plain:
        pm.Normal("w", shape=2)
    with plain, pytest.raises(ParameterError, match="model spec"):
        PolicyWalk(delta=0.1, rmax=2.0)


def test_logp_check_catches_an_extra_term():
    world = pm_birl.GridWorld(size=3, n_features=2, seed=0)
    demos = pm_birl.demonstrate(world, [1.0, -1.0], rng=0)
    model = pm_birl.boltzmann_model(world, demos, prior="uniform", prior_scale=1.0)
    with model:
        pm.Potential("extra", 3.0 * model["w"][0])
        with pytest.raises(ParameterError, match="does not match"):
            PolicyWalk(delta=0.1)


def test_initial_point_outside_the_box_raises(small):
    _, _, model = small
    with model:
        step = PolicyWalk(delta=0.1, rmax=1.0, check_logp=False)
    point = {"w_interval__": np.log(np.array([3.5, 2.0]) / np.array([0.5, 2.0]))}  # w = (1.5, 0)
    with pytest.raises(ParameterError, match="outside the lattice box"):
        step.step(point)


# --------------------------------------------------------------------------- kernels
def test_log_prior_kernels_match_pymc():
    w = np.array([0.3, -1.2, 0.05])
    b = np.float64(1.5)  # a Python 1.5 would become a float32 constant in PyTensor
    for name, dist in [
        ("normal", pm.Normal.dist(0.0, b)),
        ("laplace", pm.Laplace.dist(0.0, b)),
        ("uniform", pm.Uniform.dist(-b, b)),
    ]:
        ref = float(pm.logp(dist, w).sum().eval())
        assert pwk.log_prior(w, pwk.PRIOR_CODES[name], 1.5) == pytest.approx(ref, abs=1e-12)
    # the box is open: its boundary is outside the support
    assert pwk.log_prior(np.array([1.5, 0.0]), pwk.PRIOR_CODES["uniform"], 1.5) == -np.inf


# --------------------------------------------------------------------------- step protocol
def test_acceptance_is_exp_of_the_log_posterior_difference(sharp):
    """From a fixed point, each neighbour is reached with probability min(1, e^d) / (2K)."""
    world, _, model = sharp
    delta = 0.3
    with model:
        step = PolicyWalk(delta=delta, rmax=3.0, n_steps=1, rng=11)
    logp = model.compile_logp(jacobian=False)
    w0 = np.array([0.6, -0.3])
    start = {"w": w0.copy()}
    lp0 = float(logp(start))
    neighbours, probs = [], []
    for k in range(2):
        for s in (-1, 1):
            w1 = w0.copy()
            w1[k] += s * delta
            d = float(logp({"w": w1})) - lp0
            neighbours.append(w1)
            probs.append(min(1.0, np.exp(d)))
    probs = np.array(probs)
    assert probs.min() < 0.5  # the log ratio matters here
    n = 4000
    counts = np.zeros(4)
    accept_stats = np.empty(n)
    for i in range(n):
        new, [stats] = step.step(start)
        accept_stats[i] = stats["accept"]
        for j, w1 in enumerate(neighbours):
            if np.allclose(new["w"], w1):
                counts[j] += 1
        assert stats["accepted"] == (not np.allclose(new["w"], w0))
    # the recorded acceptance probability is one of min(1, exp(d)) of the neighbours
    assert np.all(np.min(np.abs(accept_stats[:, None] - probs[None, :]), axis=1) < 1e-9)
    expected = probs / 4
    se = np.sqrt(expected * (1 - expected) / n)
    np.testing.assert_array_less(np.abs(counts / n - expected), 4 * se + 1e-12)


@pytest.mark.parametrize("n_memo", [2, 64])
def test_the_walks_memo_changes_no_result(n_memo):
    """The walk through a memo of evaluated policies equals the walk without one, to the
    bit, also with a memo of 2 slots that evicts at nearly every solve (an accepted psi is
    copied out of the memo before its slot is reused)."""
    world = pm_birl.GridWorld(size=5, n_features=4, slip=0.1, seed=3)
    demos = pm_birl.demonstrate(world, [1.0, -0.5, 0.3, 0.8], coverage=0.6, rng=1)
    model = pm_birl.boltzmann_model(world, demos, beta=2.0, prior="uniform", prior_scale=2.0)
    with model:
        step = PolicyWalk(delta=0.2, rmax=2.0, n_steps=1, rng=0)
    S, A, K = world.mdp.features.shape
    rng = np.random.default_rng(4)
    n = 5_000
    moves = rng.integers(0, 2 * K, size=n)
    # half the proposals accepted whatever their ratio, so that the walk stays on and
    # leaves memoised policies often (without the copy, this walk parts from the plain one)
    log_u = np.where(rng.random(n) < 0.5, -np.inf, np.inf)
    target = step._target(2.0)
    runs = []
    for memo in ((np.zeros((0, 2 + S)), np.zeros((0, S, A, K))),
                 (np.zeros((n_memo, 2 + S)), np.zeros((n_memo, S, A, K)))):  # fmt: skip
        idx = np.zeros(K, dtype=np.int64)
        pi, psi, Q, lp = step._solve(idx, np.zeros(S, dtype=np.int64), 2.0)
        out = pwk.walk(
            step._world, step._settings, target, idx, pi, psi, Q, lp,
            step.delta, step.nmax, moves, log_u, *memo,
        )  # fmt: skip
        runs.append((idx, *out))
        if memo[0].shape[0]:
            assert (memo[0][:, 0] > 0).all()  # every slot was used
    plain, memoised = runs
    assert plain[6] > 100  # many re-solves: the memo was exercised
    for a, b in zip(plain, memoised, strict=True):
        np.testing.assert_array_equal(a, b)


def test_every_draw_is_returned_and_rejections_repeat(small, sample_kw):
    _, _, model = small
    with model:
        idata = pm.sample(
            300,
            tune=50,
            step=PolicyWalk(delta=0.05, n_steps=1),
            chains=2,
            cores=1,
            random_seed=5,
            **sample_kw,
        )
    w = idata.posterior["w"].values
    assert w.shape == (2, 300, 2)
    st = idata.sample_stats
    for name in ("accept", "accept_rate", "accepted", "policy_changed", "n_resolves", "logp"):
        assert name in st
    accepted = st["accepted"].values
    same = np.all(w[:, 1:] == w[:, :-1], axis=-1)
    np.testing.assert_array_equal(same, ~accepted[:, 1:])
    assert 0 < accepted.mean() < 1  # both kinds of draws occur
    # every draw is on the lattice
    np.testing.assert_allclose(w / 0.05, np.rint(w / 0.05), atol=1e-9)


def test_seeded_runs_reproduce_and_cores_agree(small, sample_kw):
    _, _, model = small

    def run(seed, cores):
        with model:
            return (
                pm.sample(
                    100,
                    tune=10,
                    step=PolicyWalk(delta=0.05, n_steps=5),
                    chains=2,
                    cores=cores,
                    random_seed=seed,
                    **sample_kw,
                )
                .posterior["w"]
                .values
            )

    a, b, c = run(7, 1), run(7, 1), run(8, 1)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    # two processes: the step pickles, and each chain gets the same stream as sequentially
    np.testing.assert_array_equal(run(7, 2), a)


def test_step_pickles_and_continues_identically(small):
    """PyMC's spawned workers cloudpickle the step: the copy must walk exactly as the original.

    (Plain ``pickle`` fails on the model itself, whose interval transform holds a local
    function; PyMC always uses cloudpickle.)
    """
    import cloudpickle

    _, _, model = small
    with model:
        step = PolicyWalk(delta=0.05, n_steps=50, rng=4)
    point = model.initial_point()
    point, _ = step.step(point)
    copy = cloudpickle.loads(cloudpickle.dumps(step))
    a, [sa] = step.step(point)
    b, [sb] = copy.step(point)
    np.testing.assert_array_equal(a["w_interval__"], b["w_interval__"])
    assert sa == sb


def test_sampling_state_declares_what_is_saved_and_restores_the_walk(small):
    _, _, model = small
    with model:
        step = PolicyWalk(delta=0.05, n_steps=10, rng=4)
        other = PolicyWalk(delta=0.05, n_steps=3, rng=99, check_logp=False)
        coarse = PolicyWalk(delta=0.1, check_logp=False)
    state = step.sampling_state
    assert isinstance(state, PolicyWalkState)
    assert (state.delta, state.nmax, state.n_steps, state.tune) == (0.05, 40, 10, True)
    assert state.var_names == ["w_interval__"]
    other.sampling_state = state  # n_steps and the generator come with the state
    point = model.initial_point()
    a, [sa] = step.step(point)
    b, [sb] = other.step(point)
    np.testing.assert_array_equal(a["w_interval__"], b["w_interval__"])
    assert sa == sb
    with pytest.raises(ValueError, match="delta"):  # the lattice is frozen
        coarse.sampling_state = state


def test_tune_stat_follows_the_chain(small):
    _, _, model = small
    with model:
        step = PolicyWalk(delta=0.05, n_steps=2, check_logp=False)
    point = model.initial_point()
    step.setup_chain(np.random.default_rng(0), tune=2, draws=3)
    _, [stats] = step.step(point)
    assert stats["tune"] is True
    step.stop_tuning()
    _, [stats] = step.step(point)
    assert stats["tune"] is False
    step.setup_chain(np.random.default_rng(0), tune=0, draws=3)
    assert step.step(point)[1][0]["tune"] is False


def test_a_point_changed_after_the_step_returned_it_is_read_again(small):
    """The step skips the transform and the snap only for the value it returned itself:
    a point another step (or the user) changed restarts the walk from the new value, and a
    bad one is still named."""
    _, _, model = small
    with model:
        step = PolicyWalk(delta=0.05, n_steps=1, check_logp=False)
    step.setup_chain(np.random.default_rng(0), tune=0, draws=10)
    new, _ = step.step(model.initial_point())
    far = dict(new)
    far["w_interval__"] = step._value_of_w(np.array([1.5, -1.5]))
    for _ in range(5):  # one lattice step at most from where it was told to start
        out, _ = step.step(far)
        w = step._w_of_value(out["w_interval__"])
        assert np.abs(w - np.array([1.5, -1.5])).max() <= 0.05 + 1e-9
    bad = dict(out)
    bad["w_interval__"] = np.array([np.nan, 0.0])
    with pytest.raises(ParameterError, match="finite"):
        step.step(bad)


def test_progress_bar_shows_acceptance_and_resolves(small):
    columns, stats = PolicyWalk._progressbar_config(n_chains=3)
    assert len(columns) == 2
    assert stats == {"accept_rate": [0.0] * 3, "n_resolves": [0] * 3}
    (update,) = PolicyWalk._make_progressbar_update_functions()
    step_stats = {"accept": 0.4, "accept_rate": 0.25, "n_resolves": 7, "logp": -3.0}
    assert update(step_stats) == {"accept_rate": 0.25, "n_resolves": 7}
    _, _, model = small
    with model:  # PyMC's progress bar takes the configuration
        idata = pm.sample(
            5,
            tune=2,
            step=PolicyWalk(delta=0.05, n_steps=2),
            chains=1,
            random_seed=1,
            progressbar=True,
            compute_convergence_checks=False,
        )
    assert idata.posterior["w"].shape == (1, 5, 2)


def test_the_transform_is_the_models(small, sample_kw):
    """Without the model's interval transform, the walk moves w itself: the same draws."""
    from pymc.model.transform.conditioning import remove_value_transforms

    _, _, model = small
    plain = remove_value_transforms(model)
    w_rv = model["w"]
    with model:
        step = PolicyWalk(delta=0.1, n_steps=5, check_logp=False)
    y = np.array([0.3, -1.2])
    backward = model.rvs_to_transforms[w_rv].backward(y, *w_rv.owner.inputs).eval()
    np.testing.assert_allclose(step._w_of_value(y), backward, rtol=1e-15)
    kw = dict(chains=1, tune=5, random_seed=3, **sample_kw)
    draws = []
    for m in (model, plain):
        with m:
            idata = pm.sample(20, step=PolicyWalk(delta=0.1, n_steps=5), **kw)
        draws.append(idata.posterior["w"].values)
    np.testing.assert_allclose(draws[0], draws[1], rtol=0, atol=1e-12)
    assert not np.all(draws[0] == draws[0][:, :1])  # the walk moved


def test_free_beta_is_read_from_the_point():
    world = pm_birl.GridWorld(size=3, n_features=2, seed=0)
    demos = pm_birl.demonstrate(world, [1.0, -1.0], rng=0)
    model = pm_birl.boltzmann_model(
        world, demos, beta=pm.Gamma.dist(alpha=4.0, beta=2.0), prior="laplace"
    )
    with model:
        step = PolicyWalk(delta=0.1, rmax=3.0, n_steps=1, rng=0)
    logp = model.compile_logp(jacobian=False)
    point = {"w": np.array([0.5, -0.5]), "beta_log__": np.log(np.array(3.0))}
    _, [stats] = step.step(point)
    # the cached log posterior of the start matches the model at beta = 3 up to beta's prior
    lp_model = float(logp(point))
    beta_prior = float(pm.logp(pm.Gamma.dist(alpha=4.0, beta=2.0), 3.0).eval())
    chain_lp = step._logpost(np.array([0.5, -0.5]), pm_birl.optimal_q(world, [0.5, -0.5]), 3.0)
    assert chain_lp == pytest.approx(lp_model - beta_prior, abs=1e-8)
    assert np.isfinite(stats["logp"])


# --------------------------------------------------------------------------- posterior
def _lattice_posterior(world, demos, *, delta, scale, beta):
    mdp = world.mdp
    n = int(np.floor(scale / delta + 1e-9))
    grid = np.arange(-n, n + 1) * delta
    lp = np.array([[_boltzmann_logpost(mdp, demos, np.array([a, b]), beta, scale) for b in grid]
                   for a in grid])  # fmt: skip
    p = np.exp(lp - lp.max())
    return grid, p / p.sum()


def _discrete_quantile(grid, pmf, q):
    return grid[np.searchsorted(np.cumsum(pmf), q)]


def test_posterior_matches_the_exact_lattice_posterior(small, sample_kw):
    world, demos, model = small
    delta = 0.1
    grid, p = _lattice_posterior(world, demos, delta=delta, scale=2.0, beta=1.0)
    with model:
        idata = pm.sample(
            1500,
            tune=100,
            step=PolicyWalk(delta=delta, n_steps=20),
            chains=4,
            cores=1,
            random_seed=3,
            **sample_kw,
        )
    w = idata.posterior["w"]
    marg = [p.sum(axis=1), p.sum(axis=0)]
    mcse_mean = az.mcse(idata, var_names=["w"], method="mean")["w"].values
    means = w.mean(("chain", "draw")).values
    for k in range(2):
        exact = float(np.dot(grid, marg[k]))
        assert abs(means[k] - exact) <= 4 * mcse_mean[k], (k, means[k], exact)
    for q in (0.05, 0.5, 0.95):
        mcse_q = az.mcse(idata, var_names=["w"], method="quantile", prob=q)["w"].values
        est = w.quantile(q, ("chain", "draw")).values
        for k in range(2):
            exact = _discrete_quantile(grid, marg[k], q)
            # a sample quantile of lattice draws can sit one lattice point off the exact one
            assert abs(est[k] - exact) <= 4 * mcse_q[k] + delta, (q, k, est[k], exact)


@pytest.mark.slow
def test_posterior_matches_nuts(small, sample_kw):
    _, _, model = small
    with model:
        nuts = pm.sample(
            1000, tune=1000, chains=4, nuts_sampler="nutpie", random_seed=2, **sample_kw
        )
        walk = pm.sample(
            4000,
            tune=200,
            step=PolicyWalk(delta=0.05, n_steps=100),
            chains=4,
            cores=1,
            random_seed=2,
            **sample_kw,
        )
    assert float(az.rhat(walk, var_names=["w"])["w"].max()) < 1.02

    def combined(method, **kw):
        a = az.mcse(nuts, var_names=["w"], method=method, **kw)["w"].values
        b = az.mcse(walk, var_names=["w"], method=method, **kw)["w"].values
        return np.sqrt(a**2 + b**2)

    diff = walk.posterior["w"].mean(("chain", "draw")) - nuts.posterior["w"].mean(
        ("chain", "draw")
    )
    np.testing.assert_array_less(np.abs(diff.values), 4 * combined("mean"))
    for q in (0.05, 0.5, 0.95):
        d = walk.posterior["w"].quantile(q, ("chain", "draw")) - nuts.posterior["w"].quantile(
            q, ("chain", "draw")
        )
        np.testing.assert_array_less(np.abs(d.values), 4 * combined("quantile", prob=q))


# --------------------------------------------------------------------------- trajectory model
@pytest.fixture(scope="module")
def trajectory_small():
    """4x4 grid, 2 one-hot features, 6 expert and 4 uniform-policy trajectories of 8 steps.

    With one-hot features only ``w[0] - w[1]`` is identified, so the posterior is a ridge
    along the diagonal of the ``uniform(-2, 2)`` box.
    """
    from pm_birl.fitting.trajectory import sample_trajectories
    from pm_birl.likelihoods.trajectory import trajectory_model
    from pm_birl.planning import uniform_policy

    world = pm_birl.GridWorld(size=4, n_features=2, slip=0.1, seed=0)
    expert = pm_birl.demonstrate(world, [1.0, -1.0], n_trajectories=6, horizon=8, rng=0)
    generated = sample_trajectories(
        world, uniform_policy(world), n_trajectories=4, horizon=8, rng=1
    )
    model = trajectory_model(world, expert, generated, beta=1.0, prior="uniform", prior_scale=2.0)
    return world, expert, generated, model


def test_boltzmann_kernel_counts_repeated_pairs_once():
    """The walk's Boltzmann log-likelihood over distinct pairs and their counts equals the
    per-pair sum, with pairs repeated many times, in any order."""
    world = pm_birl.GridWorld(size=4, n_features=3, slip=0.1, seed=0)
    mdp = world.mdp
    demos = pm_birl.demonstrate(world, [1.0, -0.5, 0.3], n_trajectories=40, horizon=12, rng=2)
    s, a = np.asarray(demos.states), np.asarray(demos.actions)
    order = np.random.default_rng(0).permutation(s.size)
    s, a = s[order], a[order]
    index, value = pwk.boltzmann_data(s, a, mdp.n_actions)
    flat = index[0] * mdp.n_actions + index[1]
    assert np.all(np.diff(flat) > 0)  # distinct, sorted by state then action
    assert value.sum() == s.size and value.shape[1] < s.size
    code = pwk.LIKELIHOOD_CODES["boltzmann"]
    rng = np.random.default_rng(3)
    for _ in range(10):
        w = rng.normal(scale=2.0, size=3)
        beta = float(rng.uniform(0.2, 8.0))
        Q = pm_birl.optimal_q(mdp, w)
        z = np.where(mdp.action_mask, beta * Q, -np.inf)
        logp = z - np.logaddexp.reduce(z, axis=1, keepdims=True)
        ref = logp[s, a].sum()
        ours = pwk.log_likelihood(code, Q, beta, index, value, mdp.action_mask)
        assert ours == pytest.approx(ref, rel=1e-12, abs=1e-9)


def test_trajectory_kernel_matches_the_numpy_likelihood(trajectory_small):
    from pm_birl.likelihoods.trajectory import trajectory_counts, trajectory_log_likelihood

    world, expert, generated, _ = trajectory_small
    mdp = world.mdp
    ce, _ = trajectory_counts(mdp, expert)
    cg, _ = trajectory_counts(mdp, generated)
    index, value = pwk.trajectory_data(ce, cg)
    assert index.shape == (2, 1 + value.shape[1])
    assert tuple(index[:, 0]) == (6, 4)
    assert value.shape[1] == np.count_nonzero(ce) + np.count_nonzero(cg)
    rng = np.random.default_rng(12)
    code = pwk.LIKELIHOOD_CODES["trajectory"]
    for _ in range(20):
        w = rng.normal(scale=2.0, size=2)
        beta = float(rng.uniform(0.2, 5.0))
        Q = pm_birl.optimal_q(mdp, w)  # -inf at unavailable pairs: never read by the kernel
        ours = pwk.log_likelihood(code, Q, beta, index, value, mdp.action_mask)
        ref = trajectory_log_likelihood(mdp, w, expert, generated, beta=beta).sum()
        assert ours == pytest.approx(ref, abs=1e-10, rel=0)
    # far in the tails, where a trajectory's probability underflows, it stays finite
    Q = pm_birl.optimal_q(mdp, np.array([40.0, -40.0]))
    ours = pwk.log_likelihood(code, Q, 50.0, index, value, mdp.action_mask)
    ref = trajectory_log_likelihood(mdp, [40.0, -40.0], expert, generated, beta=50.0).sum()
    assert np.isfinite(ours) and ours == pytest.approx(ref, rel=1e-12)


def test_trajectory_step_logp_matches_the_model(trajectory_small):
    """The walk's log posterior differs from model.compile_logp by a constant only."""
    _, _, _, model = trajectory_small
    with model:
        step = PolicyWalk(delta=0.1, n_steps=1, rng=0)  # runs the construction-time check
    logp = model.compile_logp(jacobian=False)
    rng = np.random.default_rng(4)
    ours, theirs = [], []
    for _ in range(6):
        w = rng.integers(-15, 16, size=2) * 0.1
        value = np.log(w + 2.0) - np.log(2.0 - w)
        ours.append(step._logpost(w, pm_birl.optimal_q(model_spec(model).world, w), 1.0))
        theirs.append(float(logp({"w_interval__": value})))
    d = np.asarray(ours) - np.asarray(theirs)
    np.testing.assert_allclose(d, d[0], atol=1e-9)


def test_trajectory_logp_check_catches_a_stale_generated_set(trajectory_small):
    """A step built before set_generated no longer matches; a fresh one does."""
    from pm_birl.fitting.trajectory import sample_trajectories
    from pm_birl.likelihoods.trajectory import set_generated, trajectory_model
    from pm_birl.planning import uniform_policy

    world, expert, generated, _ = trajectory_small
    model = trajectory_model(world, expert, generated, beta=1.0, prior="uniform", prior_scale=2.0)
    more = sample_trajectories(world, uniform_policy(world), n_trajectories=7, horizon=8, rng=9)
    with model:
        step = PolicyWalk(delta=0.1, n_steps=1)
        set_generated(model, more)
        with pytest.raises(ParameterError, match="does not match"):
            step._check_logp(model, model.initial_point())
        PolicyWalk(delta=0.1, n_steps=1)  # reads the new set: the check passes


def _trajectory_lattice_posterior(world, expert, generated, *, delta, scale, beta):
    from pm_birl.likelihoods.trajectory import trajectory_log_likelihood

    n = int(np.floor(scale / delta + 1e-9))
    grid = np.arange(-n, n + 1) * delta
    lp = np.full((grid.size, grid.size), -np.inf)
    for i, a in enumerate(grid):
        for j, b in enumerate(grid):
            if max(abs(a), abs(b)) < scale:
                w = [a, b]
                lp[i, j] = trajectory_log_likelihood(world, w, expert, generated, beta=beta).sum()
    p = np.exp(lp - lp.max())
    return grid, p / p.sum()


def test_trajectory_posterior_matches_the_exact_lattice_posterior(trajectory_small, sample_kw):
    world, expert, generated, model = trajectory_small
    delta = 0.1
    grid, p = _trajectory_lattice_posterior(
        world, expert, generated, delta=delta, scale=2.0, beta=1.0
    )
    with model:
        idata = pm.sample(
            1500,
            tune=100,
            step=PolicyWalk(delta=delta, n_steps=20),
            chains=4,
            cores=1,
            random_seed=3,
            **sample_kw,
        )
    post = idata["posterior"]
    w = post["w"]
    # the identified direction, d = w[0] - w[1], on the lattice d = m * delta
    post["d"] = w.isel(feature=0) - w.isel(feature=1)
    d_grid = np.arange(-(grid.size - 1), grid.size) * delta
    offsets = np.subtract.outer(np.arange(grid.size), np.arange(grid.size))
    d_pmf = np.bincount((offsets + grid.size - 1).ravel(), weights=p.ravel())
    marg = {"w0": p.sum(axis=1), "w1": p.sum(axis=0), "d": d_pmf}
    grids = {"w0": grid, "w1": grid, "d": d_grid}
    draws = {"w0": w.isel(feature=0), "w1": w.isel(feature=1), "d": post["d"]}
    mcse_mean = az.mcse(idata, var_names=["w", "d"], method="mean")
    mcse = {
        "w0": float(mcse_mean["w"].values[0]),
        "w1": float(mcse_mean["w"].values[1]),
        "d": float(mcse_mean["d"].values),
    }
    for key in ("w0", "w1", "d"):
        exact = float(np.dot(grids[key], marg[key]))
        mean = float(draws[key].mean())
        assert abs(mean - exact) <= 4 * mcse[key], (key, mean, exact, mcse[key])
    for q in (0.05, 0.5, 0.95):
        mcse_q = az.mcse(idata, var_names=["d"], method="quantile", prob=q)["d"].values
        est = float(draws["d"].quantile(q))
        exact = _discrete_quantile(d_grid, d_pmf, q)
        assert abs(est - exact) <= 4 * float(mcse_q) + delta, (q, est, exact)
    # the data identify d: its posterior (sd 0.134 exactly) is far narrower than under the
    # flat prior (sd 1.15), and the draws reproduce its width
    sd_exact = float(np.sqrt(np.dot(d_grid**2, d_pmf) - np.dot(d_grid, d_pmf) ** 2))
    assert sd_exact < 0.5 * np.sqrt(2 * 4.0 / 12.0), sd_exact
    assert float(draws["d"].std()) == pytest.approx(sd_exact, rel=0.15)


def test_a_preference_spec_is_refused():
    """Only the Boltzmann and trajectory likelihoods are functions of Q* the walk knows."""
    from pm_birl.data.preferences import rank_by_return, rollouts

    world = pm_birl.GridWorld(size=3, n_features=2, seed=0)
    w = np.array([1.0, -1.0])
    trajs = rollouts(world, w, n_trajectories=4, horizon=4, beta=[None, 0.5], rng=0)
    model = pm_birl.preference_model(world, rank_by_return(trajs, w, world), prior="uniform")
    with model, pytest.raises(ParameterError, match=r"'preference' likelihood.*'trajectory'"):
        PolicyWalk(delta=0.1)
