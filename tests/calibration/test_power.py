"""The power check at N = 200 (``--run-slow``): the right cards pass, every broken one fails.

The same test (chi-square and simultaneous ECDF per quantity, Holm over the quantities,
alpha = 0.05) at the same N on the shipped cards: each deliberately wrong fit -- twice the
simulating beta, a wrong discount, half the data silently dropped, the likelihood dropped
-- must be rejected, and the right fit must not be. Every shipped card must pass. The
trajectory card has one expert choice per simulation (the model shares its generated set),
so it buys the information with 128 candidates of 12 steps on a 5x5 world of discount 0.95
(docs/calibration.md); its ``drop_half`` does not apply (no half of one choice to drop).
"""

from __future__ import annotations

from pathlib import Path

import distributed
import pytest

from pm_birl.calibration import load_calibration, run_calibration

MODELS = Path(__file__).resolve().parents[2] / "models"
CARDS = {
    name: load_calibration(MODELS / f"calibrate-{name}.toml")
    for name in ("boltzmann", "preference", "trajectory", "policywalk")
}
VARIANTS = (
    [("boltzmann", v) for v in ("double_beta", "wrong_discount", "drop_half", "no_likelihood")]
    + [("preference", v) for v in ("double_beta", "drop_half", "no_likelihood")]
    + [("trajectory", v) for v in ("double_beta", "wrong_discount", "no_likelihood")]
    + [("policywalk", v) for v in ("double_beta", "wrong_discount", "drop_half")]
)


@pytest.fixture(scope="module")
def client():
    with distributed.Client(
        processes=False, n_workers=1, threads_per_worker=1, dashboard_address=":0"
    ) as cl:
        yield cl


@pytest.mark.slow
@pytest.mark.parametrize("likelihood", list(CARDS))
def test_the_right_card_passes_at_n_200(client, likelihood):
    result = run_calibration(CARDS[likelihood], client, progressbar=False)
    assert result.dataset.sizes["simulation"] == 200 and not result.failed
    assert result.passed, result.table()


@pytest.mark.slow
@pytest.mark.parametrize(("likelihood", "variant"), VARIANTS, ids=lambda v: str(v))
def test_each_broken_variant_is_caught_at_n_200(client, likelihood, variant):
    card = CARDS[likelihood].replace(variant=variant, name=f"{likelihood}-{variant}")
    result = run_calibration(card, client, progressbar=False)
    assert result.dataset.sizes["simulation"] == 200 and not result.failed
    assert not result.passed, result.table()
