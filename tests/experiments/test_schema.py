"""The one schema of configurations and cards: pydantic errors become pm_birl errors."""

import dataclasses

import numpy as np
import pytest

from pm_birl.errors import CardError, ParameterError
from pm_birl.experiments import GridworldExperiment, NavigationExperiment
from pm_birl.experiments.cards import dump_card, load_card
from pm_birl.experiments.schema import shown

CONFIGS = (GridworldExperiment, NavigationExperiment)


@pytest.mark.parametrize("cls", CONFIGS)
def test_unknown_and_positional_arguments_are_parameter_errors(cls):
    with pytest.raises(ParameterError, match=rf"{cls.__name__} has no setting `colour`.*got 3"):
        cls(colour=3)
    with pytest.raises(ParameterError, match="keyword arguments only"):
        cls(8)


@pytest.mark.parametrize("cls", CONFIGS)
def test_copies_are_validated(cls):
    exp = cls()
    assert exp.replace(seed=2).seed == 2 and exp.seed == 0
    assert exp.model_copy(update={"seed": 3}) == cls(seed=3)
    for copy in (exp.replace, lambda **kw: exp.model_copy(update=kw)):
        with pytest.raises(ParameterError, match=r"`seed` must be an integer >= 0, got -1"):
            copy(seed=-1)
    with pytest.raises(dataclasses.FrozenInstanceError, match="replace"):
        exp.seed = 1


def test_numpy_values_are_taken_as_python_values():
    exp = GridworldExperiment(seed=np.int64(3), beta=np.float64(2.0), w_true=np.ones(4))
    assert exp == GridworldExperiment(seed=3, beta=2.0, w_true=(1.0, 1.0, 1.0, 1.0))
    assert type(exp.seed) is int
    with pytest.raises(ParameterError, match="`size`"):
        GridworldExperiment(size=np.bool_(True))


def test_fit_options_cannot_set_what_the_experiment_sets():
    with pytest.raises(ParameterError, match=r"`fit_options` = \{'random_seed': 1\} names"):
        GridworldExperiment(fit_options={"random_seed": 1})


def test_navigation_card_written_reads_back(tmp_path):
    for exp in (NavigationExperiment(), NavigationExperiment(expert_beta=None, seed=4)):
        path = tmp_path / "nav.toml"
        path.write_text(dump_card(exp, png="nav.png"))
        assert load_card(path) == exp


def test_shown_writes_toml_values():
    assert [shown(v) for v in (1, 2.5, True, "a", [1, "b"], {"a": 1})] == [
        "1",
        "2.5",
        "true",
        '"a"',
        '[1, "b"]',
        "{...}",
    ]


def test_card_error_names_table_key_value_and_form(tmp_path):
    path = tmp_path / "card.toml"
    path.write_text('[world]\nkind = "gridworld"\n[model]\nlikelihood = "boltzmann"\n'
                    "[sampler]\ncores = 0\n")  # fmt: skip
    with pytest.raises(CardError) as info:
        load_card(path)
    assert str(info.value) == (
        f"{path}: sampler.cores = 0 (an integer) is not allowed: expected an integer >= 1 "
        "(or leave the key out: PyMC's default)"
    )
