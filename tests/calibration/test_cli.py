"""``pm-birl calibrate``: one error line and exit 2 for bad input; a tiny run end to end."""

from __future__ import annotations

import json

import pytest

from pm_birl.cli import main

TINY = """
[calibration]
name = "cli-tiny"
simulations = 6
bins = 3
max_draws = 19

[model]
likelihood = "preference"

[world]
size = 3
n_features = 2

[data]
n_trajectories = 4
horizon = 3
n_pairs = 5

[sampler]
draws = 60
tune = 60
chains = 2
"""


@pytest.mark.parametrize(
    ("text", "args", "words"),
    [
        ("[model]\nlikelihood = 'nope'\n", [], "model.likelihood"),
        ("[model]\nlikelihood = 'boltzmann'\n[calibration]\nbins = 1\n", [], "calibration.bins"),
        ("[model]\nlikelihood = 'boltzmann'\n", ["--workers", "0"], "`workers`"),
        ("[model]\nlikelihood = 'boltzmann'\n", ["--workers", "1", "--scheduler", "x:1"],
         "--workers"),
    ],
)  # fmt: skip
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, text, args, words):
    card = tmp_path / "card.toml"
    card.write_text(text)
    assert main(["calibrate", str(card), "--out", str(tmp_path / "out"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pm-birl: error: ") and words in err[0]


def test_missing_card(tmp_path, capsys):
    assert main(["calibrate", str(tmp_path / "none.toml")]) == 2
    assert "no such calibration card" in capsys.readouterr().err


def test_a_tiny_calibration_runs(tmp_path, capsys):
    card = tmp_path / "card.toml"
    card.write_text(TINY)
    out = tmp_path / "out"
    assert main(["calibrate", str(card), "--out", str(out), "--workers", "1",
                 "--no-progress"]) == 0  # fmt: skip
    text = capsys.readouterr().out
    assert "verdict:" in text
    for name in ("results.nc", "uniformity.csv", "summary.json", "ranks.png", "ecdf.png"):
        assert (out / name).is_file()
    assert json.loads((out / "summary.json").read_text())["n_simulations"] == 6
