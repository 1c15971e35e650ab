"""The busy-airport experiment: schema, cards, and (with the moving-crowd parts) a tiny run."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from pm_birl.errors import CardError, ParameterError
from pm_birl.experiments.airport import (
    AIRPORT_BEHAVIOURS,
    COMPARED,
    AirportExperiment,
    interval,
    metric_distances,
)
from pm_birl.experiments.cards import dump_card, load_card, read_card

ROOT = Path(__file__).resolve().parents[2]
AIRPORT_CARDS = sorted((ROOT / "models").glob("airport*.toml"))


# --- schema ---------------------------------------------------------------------------------
def test_defaults_and_round_trip():
    exp = AirportExperiment()
    assert exp.behaviours == AIRPORT_BEHAVIOURS
    assert set(AIRPORT_BEHAVIOURS) < set(COMPARED)
    assert AirportExperiment(**exp.to_dict()) == exp
    assert AirportExperiment.from_tables(exp.to_tables(), source="x.toml") == exp
    optimal = exp.replace(expert_beta=None)
    assert optimal.to_tables()["demonstrations"]["expert"] == "optimal"
    assert AirportExperiment.from_tables(optimal.to_tables(), source="x.toml") == optimal


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"behaviours": ["polite", "polite"]}, r"`behaviours` must be distinct"),
        ({"behaviours": ["no_merge"]}, r"`behaviours` must be .*no_merge"),
        ({"behaviours": []}, r"`behaviours` must be a non-empty list"),
        ({"slice": 0}, r"`slice` must be a finite number > 0, got 0"),
        ({"n_slices": 1}, r"`n_slices` must be None .* or an integer >= 2"),
        ({"n_people": 30, "n_flow": 4}, r"`n_people` = 30 sets every count.*n_flow"),
        ({"jacobian": 1}, r"`jacobian` must be true or false"),
        ({"n_policy_runs": 9, "draws": 2, "chains": 4}, r"`n_policy_runs` = 9 exceeds the 8"),
        ({"posterior_method": "map"}, r"`posterior_method` must be one of \['nuts'\]"),
        ({"wobble": 1}, r"AirportExperiment has no setting `wobble`"),
    ],
)
def test_bad_settings_name_the_field(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        AirportExperiment(**kwargs)


# --- cards ----------------------------------------------------------------------------------
def test_airport_cards_read_as_airport_experiments():
    stems = {p.stem for p in AIRPORT_CARDS}
    assert stems == {"airport"} | {f"airport-{b}" for b in AIRPORT_BEHAVIOURS}
    for path in AIRPORT_CARDS:
        card = read_card(path)
        exp = card.experiment
        assert isinstance(exp, AirportExperiment), path
        want = AIRPORT_BEHAVIOURS if path.stem == "airport" else (path.stem.split("-", 1)[1],)
        assert exp.behaviours == want
        assert card.png == Path(path.stem + ".png")
        assert load_card(path) == exp
        tables = tomllib.loads(dump_card(exp, png=card.png))
        assert AirportExperiment.from_tables(tables, source="x") == exp


def _card(tmp_path, text: str) -> Path:
    path = tmp_path / "card.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ('names = ["polite"]', 'names = ["polite", "x"]', r"behaviour\.names\[1\] = \"x\""),
        ("n_flow = 8", "n_flow = 1.5", r"scene\.n_flow = 1\.5 \(a float\)"),
        ("[closed_loop]", "[closed_loop]\nlaps = 2", r"unknown key closed_loop\.laps"),
        ('expert = "boltzmann"', 'expert = "optimal"', r"no expert_beta with expert"),
        ('method = "nuts"', 'method = "advi"', r"posterior\.method = \"advi\""),
        ('likelihood = "trajectory"', 'likelihood = "boltzmann"', r"model\.likelihood"),
        ("draws = 500", "draws = 2", r"n_policy_runs.*exceeds"),
    ],
)
def test_bad_cards_name_the_entry(tmp_path, old, new, match):
    text = (ROOT / "models" / "airport-polite.toml").read_text()
    assert old in text
    with pytest.raises(CardError, match=match):
        read_card(_card(tmp_path, text.replace(old, new, 1)))


def test_save_is_refused_for_an_airport_card(tmp_path, capsys):
    from pm_birl.cli import main

    card = ROOT / "models" / "airport-polite.toml"
    assert main(["fit", str(card), "--save", str(tmp_path / "x.nc")]) == 2
    assert "--save" in capsys.readouterr().err


# --- figures --------------------------------------------------------------------------------
def test_interval_is_the_median_and_central_90_percent():
    med, lo, hi = interval(list(range(101)) + [float("nan")])
    assert (med, lo, hi) == pytest.approx((50.0, 5.0, 95.0))
    assert all(v != v for v in interval([float("nan")]))


def test_metric_distances_scale_by_spread_and_skip_constant_metrics():
    import pandas as pd

    refs = pd.DataFrame(
        {"a": [0.0, 2.0, 4.0], "b": [1.0, 1.0, 1.0], "c": [0.0, 10.0, float("nan")]},
        index=["x", "y", "z"],
    )
    d = metric_distances({"a": 2.0, "b": 7.0, "c": 0.0}, refs)
    assert d == pytest.approx({"x": 0.5, "y": 0.0, "z": 0.5})
    assert metric_distances({"a": float("nan"), "b": 0, "c": 0}, refs)["y"] == float("inf")
    with pytest.raises(ParameterError, match="no metric differs"):
        metric_distances({"b": 1.0}, refs[["b"]])
