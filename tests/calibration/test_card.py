"""Calibration cards: the shipped cards load, bad cards are named errors before any model."""

from __future__ import annotations

from pathlib import Path

import pytest

from pm_birl.calibration import VARIANTS, Calibration, load_calibration
from pm_birl.errors import CardError, ParameterError
from pm_birl.experiments.calibration.simulate import expand

MODELS = Path(__file__).resolve().parents[2] / "models"
CARDS = sorted(MODELS.glob("calibrate-*.toml"))


def test_the_four_cards_exist():
    names = {p.stem for p in CARDS}
    assert {"calibrate-boltzmann", "calibrate-preference", "calibrate-trajectory",
            "calibrate-policywalk"} <= names  # fmt: skip


@pytest.mark.parametrize("path", CARDS, ids=lambda p: p.stem)
def test_shipped_cards_load_and_round_trip(path, tmp_path):
    card = load_calibration(path)
    assert card.variant == "none" and card.simulations == 200
    again = tmp_path / "again.toml"
    again.write_text(card.to_toml())
    assert load_calibration(again) == card


def write(tmp_path, text: str) -> Path:
    path = tmp_path / "card.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("[model]\nlikelihood = 'boltzmann'\n[extra]\nx = 1\n", ["unknown table [extra]"]),
        ("[model]\nlikelihood = 'boltzmann'\nsigma = 1\n", ["model.sigma"]),
        ("[calibration]\nsimulations = 10\n", ["model.likelihood is missing"]),
        ("[model]\nlikelihood = 'gaussian'\n", ["model.likelihood", "gaussian"]),
        ("[model]\nlikelihood = 'boltzmann'\n[calibration]\nsimulations = 0\n",
         ["calibration.simulations", "integer >= 1"]),
        ("[model]\nlikelihood = 'boltzmann'\n[calibration]\nvariant = 'wrong'\n",
         ["calibration.variant", "double_beta"]),
        ("[model]\nlikelihood = 'preference'\nmethod = 'policy_walk'\n",
         ["method", "policy_walk", "preference"]),
        ("[model]\nlikelihood = 'preference'\n[calibration]\nvariant = 'wrong_discount'\n",
         ["variant", "wrong_discount", "preference"]),
        ("[model]\nlikelihood = 'trajectory'\n[calibration]\nvariant = 'drop_half'\n",
         ["calibration.variant", "drop_half", "trajectory", "one expert choice"]),
        ("[model]\nlikelihood = 'boltzmann'\nmethod = 'policy_walk'\n"
         "[calibration]\nvariant = 'no_likelihood'\n", ["no_likelihood", "nuts"]),
        ("[model]\nlikelihood = 'boltzmann'\n[calibration]\nfit_discount = 0.5\n",
         ["fit_discount", "wrong_discount"]),
        ("[model]\nlikelihood = 'boltzmann'\n[world]\ndiscount = 1.0\n",
         ["world.discount", "[0, 1)"]),
        ("not toml =", ["not a TOML file"]),
    ],
)  # fmt: skip
def test_bad_cards_name_file_and_key(tmp_path, text, words):
    path = write(tmp_path, text)
    with pytest.raises(CardError) as info:
        load_calibration(path)
    message = str(info.value)
    assert message.startswith(str(path))
    for word in words:
        assert word in message


def test_missing_card():
    with pytest.raises(CardError, match="no such calibration card"):
        load_calibration("/nonexistent/card.toml")


def test_keywords_are_checked():
    with pytest.raises(ParameterError, match="`beta`"):
        Calibration(likelihood="boltzmann", beta=-1.0)
    with pytest.raises(ParameterError, match="drop_half"):
        Calibration(likelihood="boltzmann", variant="drop_half", n_demos=1)


def test_variants_change_the_fit_only():
    base = Calibration(likelihood="boltzmann", discount=0.9)
    assert base.fit_beta == base.beta and base.fit_world_discount == 0.9
    assert base.replace(variant="double_beta").fit_beta == 2 * base.beta
    assert base.replace(variant="wrong_discount").fit_world_discount == 0.45
    assert base.replace(discount=0.0, variant="wrong_discount").fit_world_discount == 0.9
    assert base.replace(variant="drop_half").fit_size == base.n_demos // 2
    assert set(VARIANTS) == {"none", "double_beta", "wrong_discount", "drop_half",
                             "no_likelihood"}  # fmt: skip


def test_simulation_ids_ignore_n_and_name():
    """A larger N reuses the first simulations' records; a changed setting does not."""
    a = expand(Calibration(likelihood="boltzmann", simulations=3))
    b = expand(Calibration(likelihood="boltzmann", simulations=5, name="other"))
    c = expand(Calibration(likelihood="boltzmann", simulations=3, beta=3.0))
    assert [s.id for s in a] == [s.id for s in b[:3]]
    assert len({s.id for s in b}) == 5
    assert not {s.id for s in a} & {s.id for s in c}


def test_the_trajectory_card_buys_information_per_choice():
    """One expert choice per simulation carries at most log(n_trajectories) nats: the
    shipped card's 128 long candidates on a 5x5 world where the discount matters are what
    let the power check catch a wrong beta and a wrong discount at N = 200
    (docs/calibration.md); 8 short ones on a 3x3 world caught only the dropped likelihood."""
    card = load_calibration(MODELS / "calibrate-trajectory.toml")
    assert card.data_size == 1 and card.n_trajectories >= 100 and card.horizon >= 10
    assert (card.size, card.discount) == (5, 0.95)
    assert card.replace(variant="wrong_discount").fit_world_discount == 0.475
    with pytest.raises(ParameterError, match="one expert choice"):
        card.replace(variant="drop_half")
