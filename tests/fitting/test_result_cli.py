"""``pm-birl fit CARD --save PATH``: the fit is written with its card, and loads back."""

from __future__ import annotations

import numpy as np
import pytest

import pm_birl
from pm_birl.cli import main

MAP_CARD = """
[world]
kind = "gridworld"
size = 3
n_features = 2
seed = 1

[model]
likelihood = "boltzmann"

[fit]
method = "map"
"""


def test_fit_save_writes_a_result_that_loads_with_its_card(tmp_path, capsys):
    card = tmp_path / "tiny.toml"
    card.write_text(MAP_CARD)
    out = tmp_path / "tiny.nc"
    assert main(["fit", str(card), "--save", str(out), "--json", str(tmp_path / "t.json")]) == 0
    printed = capsys.readouterr().out
    assert f"wrote {out}" in printed
    res = pm_birl.load(out)
    assert res.method == "map" and res.point_estimate and res.diagnosis is None
    assert res.version == pm_birl.__version__ and res.seconds > 0
    assert res.config["card"] == str(card)
    assert res.config["card_text"] == MAP_CARD
    experiment = res.config["experiment"]
    assert (experiment["size"], experiment["n_features"], experiment["seed"]) == (3, 2, 1)
    assert experiment["method"] == "map"
    assert {"posterior", "log_likelihood"} <= set(res.idata.children)
    # the saved posterior is the one the command scored
    import json

    figures = json.loads((tmp_path / "t.json").read_text())
    np.testing.assert_allclose(res.w_mean(), figures["w_mean"], rtol=1e-12)


@pytest.mark.parametrize("where", ["missing/dir/out.nc"])
def test_fit_save_to_a_missing_directory_fails_before_the_fit(tmp_path, capsys, where):
    card = tmp_path / "tiny.toml"
    card.write_text(MAP_CARD)
    assert main(["fit", str(card), "--save", str(tmp_path / where)]) == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and len(err.strip().splitlines()) == 1


def test_save_is_an_option_of_fit_only(capsys):
    assert main(["demo", "--save", "x.nc"]) == 2
    assert "unrecognized arguments: --save" in capsys.readouterr().err
