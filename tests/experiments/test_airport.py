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
        (
            {"posterior_method": "nuts", "n_policy_runs": 9, "draws": 2, "chains": 4},
            r"`n_policy_runs` = 9 exceeds the 8",
        ),
        ({"n_policy_runs": 9, "draws": 8}, r"`n_policy_runs` = 9 exceeds the 8"),
        ({"posterior_method": "map"}, r"`posterior_method` must be one of \['nuts', 'advi'\]"),
        ({"posterior_method": "advi", "tune": 10}, r"`tune` = 10 does not apply to .*advi"),
        (
            {"posterior_method": "nuts", "advi_steps": 10},
            r"`advi_steps` = 10 does not apply to .*nuts",
        ),
        ({"wobble": 1}, r"AirportExperiment has no setting `wobble`"),
        ({"safety": 1}, r"`safety` must be true or false"),
        ({"safety_margin": -0.1}, r"`safety_margin` must be a finite number >= 0"),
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
        ('method = "advi"', 'method = "map"', r"posterior\.method = \"map\""),
        ('likelihood = "trajectory"', 'likelihood = "boltzmann"', r"model\.likelihood"),
        ("draws = 1000", "draws = 2", r"n_policy_runs.*exceeds"),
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
    with pytest.raises(ParameterError, match="metric differs between"):
        metric_distances({"b": 1.0}, refs[["b"]])


# --- a tiny airport, end to end through the command line -------------------------------------
TINY = """
[world]
kind = "airport"
seed = 0
max_vertices = 50
n_initial = 30
max_rounds = 60
n_slices = 12

[scene]
n_groups = 2
n_flow = 2
n_walkers = 1
n_singles = 1

[behaviour]
names = ["rude"]

[demonstrations]
n_demonstrations = 3

[model]
likelihood = "trajectory"

[fit]
iterations = 2
n_uniform = 2
jacobian = true

[posterior]
method = "advi"
advi_steps = 300
draws = 60

[closed_loop]
n_expert_runs = 1
n_policy_runs = 3

[output]
png = "tiny.png"
"""


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """``pm-birl fit`` of a tiny airport card: its exit status, output, JSON and PNG."""
    import json
    import os

    from pm_birl.cli import main

    folder = tmp_path_factory.mktemp("airport")
    card = folder / "tiny.toml"
    card.write_text(TINY)
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        import contextlib
        import io

        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            status = main(["fit", str(card), "--json", "tiny.json", "--no-progress"])
    finally:
        os.chdir(cwd)
    data = json.loads((folder / "tiny.json").read_text()) if status == 0 else None
    return status, out.getvalue(), data, folder


def test_tiny_card_writes_the_closed_loop_figures(tiny_run):
    from pm_birl.experiments.crowd_metrics import CLOSED_LOOP_METRIC_NAMES

    status, out, data, folder = tiny_run
    assert status == 0, out
    assert (folder / "tiny.png").stat().st_size > 1000
    assert set(data["references"]) == set(COMPARED)
    assert list(data["behaviours"]) == ["rude"]
    rude = data["behaviours"]["rude"]
    assert rude["n_runs"] == 3
    assert 0 <= rude["timed_out"] <= 3 and rude["stopped_seconds"]["total"] >= 0.0
    assert data["references"]["direct"]["collisions"] >= 0
    # the share of the 3 runs that succeeded: a whole number of runs
    assert rude["success_rate"] * 3 == pytest.approx(round(rude["success_rate"] * 3))
    assert set(rude["metrics"]) == set(CLOSED_LOOP_METRIC_NAMES)
    for m, row in rude["metrics"].items():
        assert set(row) == {"median", "lower", "upper", "n_defined"}, m
        assert isinstance(row["n_defined"], int) and 0 <= row["n_defined"] <= 3, m
        if row["median"] is not None:
            assert row["lower"] <= row["median"] <= row["upper"], m
    assert list(rude["weights"]) == data["feature_names"]
    for f, row in rude["weights"].items():
        assert row["lower"] <= row["median"] <= row["upper"] <= 0.0, f  # the cost prior
        assert row["covered"] == (row["lower"] <= row["true"] <= row["upper"]), f
    cos = rude["cosine"]
    assert cos["lower"] <= cos["median"] <= cos["upper"]
    assert set(rude["distances"]) == set(COMPARED)
    assert rude["matched"] == (
        rude["closest"] == "rude"
        and all(d > rude["distances"]["rude"] for b, d in rude["distances"].items() if b != "rude")
    )
    assert rude["diagnosis"]["ok"] is None  # ADVI: not applicable (no chains)
    assert data["diagnoses_ok"] is None
    assert data["graph"]["n_timed_states"] == 12 * data["graph"]["n_vertices"]
    # the report: the weights with intervals, the closed loop, the diagnosis
    for text in ("== rude ==", "Weights (generating", "Closed loop (3 runs", "Diagnosis"):
        assert text in out


def test_bad_input_is_refused_before_any_work():
    from pm_birl.experiments.airport import run_airport_experiment

    with pytest.raises(ParameterError, match="`exp` must be an AirportExperiment"):
        run_airport_experiment({"behaviours": ["rude"]})
    with pytest.raises(ParameterError, match="`progressbar`"):
        run_airport_experiment(AirportExperiment(), progressbar="yes")


# --- recovery over seeds (slow: about 4 min a seed on 2 cores) -------------------------------
@pytest.mark.slow
def test_airport_card_over_five_seeds():
    """The measured floor of ``models/airport.toml`` over seeds 0-4 (docs/behaviours.md,
    "Airport"): the weights of polite and sociable are recovered in direction (median
    cosine of the posterior mean: measured 0.83 and 0.87), every posterior-predictive
    interval is ordered, and a one-behaviour rerun of a seed gives the same figures. The
    issue's targets (own expert nearest on 4 of 5, 95% success, median cosine 0.9 for all
    five) are not met there: see the docs."""
    import numpy as np

    from pm_birl.experiments.airport import run_airport_experiment

    card = load_card(ROOT / "models" / "airport.toml")
    cosines: dict[str, list[float]] = {b: [] for b in card.behaviours}
    for seed in range(5):
        result = run_airport_experiment(card.replace(seed=seed), progressbar=False)
        for b, o in result.outcomes.items():
            cosines[b].append(o.cosine)
            s = o.summary.dropna()
            assert (s["lower"] <= s["median"]).all() and (s["median"] <= s["upper"]).all(), b
        if seed == 0:
            again = run_airport_experiment(card.replace(seed=0, behaviours=["merge"]))
            assert (
                again.outcomes["merge"].to_dict()["metrics"]
                == (result.outcomes["merge"].to_dict()["metrics"])
            )
    assert np.median(cosines["polite"]) >= 0.75, cosines["polite"]
    assert np.median(cosines["sociable"]) >= 0.75, cosines["sociable"]
