"""Reward recovery on 8x8 grid worlds (slow): the posterior mean against the truth, convergence.

Ten seeds; each lays out a GridWorld (4 one-hot cell-type features, slip 0.1, discount 0.95),
draws ``w_true ~ N(0, 1)``, lets a Boltzmann expert (beta 5) act once in every state (100%
coverage) and samples the model with the same beta: 4 chains x (1000 tune + 1000 draws).

The one-hot features sum to 1 and the grid has no terminal state, so ``w -> w + c`` adds
``c / (1 - gamma)`` to every ``Q*`` and leaves the likelihood unchanged: along ``sum(w)``
the posterior is the prior (sd 2 here) while the contrasts are tight, and the weights are
correlated at 0.94-0.98. NUTS with nutpie's default diagonal mass matrix mixes slowly
along that ridge (seed 0: R-hat 1.03, bulk ESS 233 for ``sum(w)``, while the centred
weights have R-hat 1.000 and ESS > 2000); nutpie's low-rank mass-matrix adaptation
captures the correlation, so the check uses it.
"""

import time

import numpy as np
import pymc as pm
import pytest

import pm_birl
from pm_birl.metrics import centred_cosine, normalized_evd

SEEDS = range(10)
BETA = 5.0


def _fit(seed: int, sample_kw) -> dict:
    world = pm_birl.GridWorld(size=8, n_features=4, slip=0.1, discount=0.95, seed=seed)
    w_true = np.random.default_rng(seed).normal(size=4)
    demos = pm_birl.demonstrate(world, w_true, coverage=1.0, beta=BETA, rng=seed)
    assert len(demos) == world.n_states
    model = pm_birl.boltzmann_model(world, demos, beta=BETA)
    start = time.perf_counter()
    idata = pm.sample(
        draws=1000,
        tune=1000,
        chains=4,
        cores=2,
        random_seed=seed,
        nuts={"adaptation": "low_rank"},
        model=model,
        **sample_kw,
    )
    seconds = time.perf_counter() - start
    w_mean = idata["posterior"]["w"].mean(("chain", "draw")).values
    diag = pm_birl.diagnose(idata, var_names="w")
    return {
        "seed": seed,
        "cosine": centred_cosine(w_true, w_mean),
        "nevd": normalized_evd(world, w_true, w_mean),
        "rhat": diag.rhat_max,
        "ess_bulk": diag.ess_bulk_min,
        "ess_tail": diag.ess_tail_min,
        "divergences": diag.divergences,
        "seconds": seconds,
    }


@pytest.mark.slow
def test_posterior_mean_recovers_the_reward_on_8x8_gridworlds(capsys, sample_kw):
    start = time.perf_counter()
    rows = [_fit(seed, sample_kw) for seed in SEEDS]
    total = time.perf_counter() - start
    cos = np.median([r["cosine"] for r in rows])
    nevd = np.median([r["nevd"] for r in rows])
    with capsys.disabled():
        print("\nseed  cosine    nEVD      R-hat   ESS bulk  ESS tail  div  seconds")
        for r in rows:
            print(
                f"{r['seed']:>4}  {r['cosine']:.4f}  {r['nevd']:.2e}  {r['rhat']:.4f}  "
                f"{r['ess_bulk']:8.0f}  {r['ess_tail']:8.0f}  {r['divergences']:>3}  "
                f"{r['seconds']:7.1f}"
            )
        print(f"median cosine {cos:.4f}, median nEVD {nevd:.2e}, total {total:.0f} s")
    assert cos >= 0.95
    assert nevd <= 0.01
    for r in rows:
        assert r["rhat"] < 1.01, r
        assert r["ess_bulk"] >= 400, r
