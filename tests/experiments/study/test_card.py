"""Study cards: every named error comes before any fit, and a card round-trips.

Each bad study is refused while the study is built (keyword construction:
:class:`~pm_birl.errors.ParameterError`; a card file: :class:`~pm_birl.errors.CardError`
whose message starts with the file's path), with nothing compiled (the ``no_compilation``
fixture fails a test that compiles).
"""

from pathlib import Path

import numpy as np
import pytest

from pm_birl.errors import CardError, ParameterError
from pm_birl.experiments.study import METHOD_PRESETS, Study, load_study
from pm_birl.experiments.study.card import AXES, TaskSettings
from pm_birl.experiments.study.tasks import expand

MODELS = Path(__file__).resolve().parents[3] / "models"

GOOD = {"method": ["birl", "avril"], "coverage": [0.5, 1.0]}


def study(**kw):
    return Study(**({"name": "card", "axes": GOOD} | kw))


# --- keyword construction -------------------------------------------------------------
BAD_STUDIES = {
    "unknown axis": (
        {"axes": {"method": ["birl"], "colour": [1, 2]}},
        "unknown axis `axes.colour`",
    ),
    "replicate is not an axis": (
        {"axes": {"method": ["birl"], "replicate": [0, 1]}},
        "unknown axis `axes.replicate`",
    ),
    "cores is not an axis": ({"axes": {"method": ["birl"], "cores": [1, 2]}}, "`axes.cores`"),
    "empty axis": ({"axes": {"method": ["birl"], "coverage": []}}, "`axes.coverage` is empty"),
    "empty method axis": ({"axes": {"method": []}}, "`axes.method` is empty"),
    "axis not a list": ({"axes": {"method": "birl"}}, "`axes.method` must be a non-empty list"),
    "repeated value": (
        {"axes": {"method": ["birl", "avril", "birl"]}},
        '`axes.method[2]` = "birl" repeats',
    ),
    "no method axis": ({"axes": {"coverage": [0.5]}}, "`axes.method` is missing"),
    "no axes": ({"axes": None}, "`axes` is missing"),
    "axes not a mapping": ({"axes": [1, 2]}, "Study `axes` must be a mapping"),
    "bad coverage value": (
        {"axes": {"method": ["birl"], "coverage": [0.5, 1.5]}},
        "`axes.coverage[1]` = 1.5",
    ),
    "bad size type": ({"axes": {"method": ["birl"], "size": [3, "big"]}}, "`axes.size[1]`"),
    "bad rollout betas": (
        {"axes": {"method": ["brex"], "rollout_betas": [[1.0], [0.5, -1.0]]}},
        "`axes.rollout_betas[1]` = [0.5, -1.0]",
    ),
    "None as an axis value": (
        {"axes": {"method": ["birl"], "expert_beta": [None, 2.0]}},
        "`axes.expert_beta[0]` = None: an axis value cannot be None",
    ),
    "fixed coverage None without n_trajectories": (
        {"fixed": {"coverage": None}, "axes": {"method": ["birl"]}},
        "`coverage` (got None) or `n_trajectories` (got None)",
    ),
    "unknown method": (
        {"axes": {"method": ["birl", "bogus"]}},
        '`axes.method[1]` = "bogus" is not a method',
    ),
    "method not a string": ({"axes": {"method": [3]}}, "`axes.method[0]` = 3 is not a method"),
    "impossible combination": (
        {
            "axes": {"method": ["x"]},
            "methods": {"x": {"likelihood": "preference", "method": "avril"}},
        },
        "`methods.x`: `method` = 'avril' cannot fit the 'preference' likelihood",
    ),
    "impossible override of a preset": (
        {"axes": {"method": ["brex"]}, "methods": {"brex": {"method": "policy_walk"}}},
        "`methods.brex`: `method` = 'policy_walk' cannot fit",
    ),
    "trajectory fit by avril": (
        {
            "axes": {"method": ["t"]},
            "methods": {"t": {"likelihood": "trajectory", "method": "avril"}},
        },
        "`methods.t`: `method` = 'avril' cannot fit the 'trajectory' likelihood",
    ),
    "new method without likelihood": (
        {"axes": {"method": ["x"]}, "methods": {"x": {"method": "map"}}},
        "`methods.x` needs `likelihood`",
    ),
    "unknown method setting": (
        {
            "axes": {"method": ["x"]},
            "methods": {"x": {"likelihood": "boltzmann", "method": "map", "colour": 1}},
        },
        "`methods.x`: MethodSpec has no setting `colour`",
    ),
    "method not a table": (
        {"axes": {"method": ["x"]}, "methods": {"x": 3}},
        "`methods.x` must be",
    ),
    "policy walk without rmax": (
        {"axes": {"method": ["policy_walk"]}, "methods": {"policy_walk": {"prior": "normal"}}},
        "needs `rmax`",
    ),
    "coverage with n_trajectories (fixed)": (
        {"axes": {"method": ["birl"], "n_trajectories": [2, 4]}, "fixed": {"coverage": 0.5}},
        "both `settings.coverage` and `axes.n_trajectories`",
    ),
    "coverage with n_trajectories (axes)": (
        {"axes": {"method": ["birl"], "coverage": [0.5], "n_trajectories": [2]}},
        "both `axes.coverage` and `axes.n_trajectories`",
    ),
    "n_trajectories with the pairs design": (
        {"axes": {"method": ["birl"], "n_trajectories": [2]}, "fixed": {"design": "pairs"}},
        "`axes.n_trajectories[0]` = 2: `n_trajectories` = 2 counts trajectories",
    ),
    "n_trajectories with a pairs design value": (
        {"axes": {"method": ["birl"], "n_trajectories": [3], "design": ["trajectories", "pairs"]}},
        'the combination method = "birl", n_trajectories = 3, design = "pairs"',
    ),
    "a combination too large": (
        {"axes": {"method": ["birl"], "size": [5, 2000], "n_features": [2, 64]}},
        'the combination method = "birl", size = 2000, n_features = 64 cannot run',
    ),
    "fixed setting also an axis": (
        {"axes": {"method": ["birl"], "coverage": [0.5]}, "fixed": {"coverage": 0.5}},
        "`coverage` is both a fixed setting (`settings.coverage` = 0.5) and an axis",
    ),
    "unknown fixed setting": ({"fixed": {"colour": 3}}, "TaskSettings has no setting `colour`"),
    "bad fixed setting": ({"fixed": {"size": 1}}, "`settings` (the fixed settings)"),
    "fixed not a mapping": ({"fixed": [1]}, "Study `fixed` must be a mapping"),
    "no replicates": ({"replicates": 0}, "Study `replicates` must be an integer >= 1"),
    "negative seed": ({"seed": -1}, "Study `seed` must be an integer >= 0"),
    "name with a slash": ({"name": "a/b"}, "`name` must be a non-empty string without '/'"),
    "name not a string": ({"name": 3}, "Study `name` must be a non-empty string"),
}


@pytest.mark.parametrize("kw, match", BAD_STUDIES.values(), ids=BAD_STUDIES)
def test_bad_study_is_a_named_error_before_any_fit(kw, match, no_compilation):
    if kw.get("axes", GOOD) is None:
        kw = {"name": "card"}  # `axes` left out
    else:
        kw = {"name": "card", "axes": GOOD} | kw
    with pytest.raises(ParameterError) as info:
        Study(**kw)
    assert match in str(info.value)


def test_good_study(no_compilation):
    s = study(replicates=3, fixed={"size": 4})
    assert s.n_tasks == 2 * 2 * 3 == len(expand(s))
    assert s.axis_names == ("method", "coverage", "replicate")
    assert s.coords == {
        "method": ("birl", "avril"),
        "coverage": (0.5, 1.0),
        "replicate": (0, 1, 2),
    }
    assert {c["method"] for c in s.configurations()} == {"birl", "avril"}


def test_numpy_values_and_none_defaults(tmp_path):
    """Axes from NumPy (e.g. np.linspace) are taken as Python values; a fixed None that
    means the default is left out, as a card leaves the key out."""
    s = Study(
        axes={"method": ["birl"], "coverage": np.linspace(0.5, 1.0, 2), "size": np.array([3, 4])},
        fixed={"expert_beta": None, "n_pairs": None, "slip": np.float64(0.2)},
    )
    assert s.coords["coverage"] == (0.5, 1.0) and s.coords["size"] == (3, 4)
    assert all(type(v) is int for v in s.coords["size"])
    assert s.fixed == (("slip", 0.2),)
    by_trajectories = Study(
        axes={"method": ["birl"], "n_trajectories": [2]},
        fixed={"coverage": None, "design": "trajectories"},
    )
    assert by_trajectories.fixed == (("design", "trajectories"),)
    for original in (s, by_trajectories):
        path = tmp_path / "again.toml"
        path.write_text(original.to_toml())
        assert load_study(path) == original


def test_n_tasks_is_the_product_of_the_axes():
    s = Study(
        axes={"coverage": [0.25, 0.5, 1.0], "method": ["birl", "map"], "n_features": [2, 3]},
        replicates=5,
    )
    assert s.n_tasks == 3 * 2 * 2 * 5 == len(expand(s))


def test_method_overrides_reach_the_task_settings():
    s = study(
        fixed={"draws": 100, "tune": 100},
        methods={
            "avril": {"draws": 7, "prior_scale": 3.0},
            "mine": {"likelihood": "preference", "method": "map"},
        },
        axes={"method": ["birl", "avril", "mine"]},
    )
    by_method = {t.label: t.settings for t in expand(s)}
    assert (by_method["birl"].draws, by_method["birl"].prior_scale) == (100, 1.0)
    assert (by_method["avril"].draws, by_method["avril"].prior_scale) == (7, 3.0)
    assert s.method_specs["avril"].options == (("reward", "linear"),)  # the preset's, kept
    assert s.method_specs["mine"].likelihood == "preference"


def test_every_preset_is_a_valid_method():
    s = Study(axes={"method": list(METHOD_PRESETS)}, fixed={"size": 3, "design": "trajectories"})
    assert s.n_tasks == len(METHOD_PRESETS)
    assert set(AXES) == {"method"} | set(TaskSettings.model_fields) - {"cores"}


# --- card files -----------------------------------------------------------------------
CARD = """
[study]
name = "tiny"
replicates = 2
seed = 3

[settings]
size = 3
draws = 20

[axes]
method = ["birl", "bad"]
coverage = [0.5, 1.0]

[methods.bad]
likelihood = "boltzmann"
method = "map"
options = {bogus = 1}
"""

BAD_CARDS = {
    "unknown table": (CARD + "\n[extra]\na = 1\n", "unknown table [extra]"),
    "unknown study key": (
        CARD.replace("seed = 3", 'seed = 3\ncolour = "red"'),
        'unknown key study.colour = "red"',
    ),
    "unknown settings key": (
        CARD.replace("draws = 20", "draws = 20\ncolour = 1"),
        "no setting `colour`",
    ),
    "a table given as a value": (
        'study = 1\n[axes]\nmethod = ["birl"]\n',
        "study = 1 must be the table [study]",
    ),
    "no axes": ('[study]\nname = "x"\n', "the table [axes] is missing"),
    "not TOML": ("this is = = not toml", "not a TOML file"),
    "not UTF-8": (b"\xff\xfe[axes]\n", "not a TOML file"),
    "unknown axis": (CARD.replace("coverage = [", "colour = ["), "unknown axis `axes.colour`"),
    "bad axis value": (CARD.replace("[0.5, 1.0]", "[0.5, 2.0]"), "`axes.coverage[1]` = 2.0"),
    "unknown method": (CARD.replace('"birl", "bad"', '"birl", "brx"'), '`axes.method[1]` = "brx"'),
    "impossible combination": (
        CARD.replace('likelihood = "boltzmann"', 'likelihood = "preference"').replace(
            'method = "map"', 'method = "avril"'
        ),
        "`methods.bad`: `method` = 'avril' cannot fit the 'preference' likelihood",
    ),
}


@pytest.mark.parametrize("text, match", BAD_CARDS.values(), ids=BAD_CARDS)
def test_bad_card_is_a_card_error_naming_the_file(tmp_path, text, match, no_compilation):
    path = tmp_path / "bad-study.toml"
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    with pytest.raises(CardError) as info:
        load_study(path)
    message = str(info.value)
    assert message.startswith(f"{path}: "), message
    assert match in message


def test_missing_card_and_directory(tmp_path):
    with pytest.raises(CardError, match="no such study card") as info:
        load_study(tmp_path / "absent.toml")
    assert str(info.value).startswith(str(tmp_path / "absent.toml"))
    with pytest.raises(CardError, match="is a directory"):
        load_study(tmp_path)


def test_card_reads_its_tables(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(CARD)
    s = load_study(path)
    assert (s.name, s.replicates, s.seed) == ("tiny", 2, 3)
    assert dict(s.fixed) == {"size": 3, "draws": 20}
    assert s.axis_names == ("method", "coverage", "replicate")
    assert s.method_specs["bad"].options == (("bogus", 1),)  # checked by the method, later
    assert s.n_tasks == 8


# --- round trip -----------------------------------------------------------------------
ROUND_TRIP = Study(
    name="round-trip",
    replicates=3,
    seed=7,
    axes={
        "method": ["birl", "policy_walk", "bad", "brex", "avril"],
        "rollout_betas": [[0.5, 5.0], [1.0]],
        "n_trajectories": [2, 4],
    },
    fixed={"size": 4, "design": "trajectories", "draws": 40, "expert_beta": 3.0},
    methods={
        "bad": {"likelihood": "boltzmann", "method": "map", "options": {"bogus": 1, "x": "y"}},
        "policy_walk": {"draws": 2000},
        "brex": {"iterations": 3, "prior_scale": 2.0},
        "avril": {"options": {}},  # clears the preset's options
    },
)


@pytest.mark.parametrize(
    "original",
    [
        ROUND_TRIP,
        study(),
        load_study(MODELS / "survey.toml"),
        load_study(MODELS / "survey-small.toml"),
    ],
    ids=["rich", "plain", "survey", "survey-small"],
)
def test_to_toml_round_trip(tmp_path, original):
    path = tmp_path / "again.toml"
    path.write_text(original.to_toml())
    again = load_study(path)
    assert again == original
    assert again.method_specs == original.method_specs
    assert [t.id for t in expand(again)] == [t.id for t in expand(original)]


def test_round_trip_keeps_cleared_options():
    assert ROUND_TRIP.method_specs["avril"].options == ()
    assert ROUND_TRIP.method_specs["policy_walk"].options == (("delta", 0.05), ("n_steps", 50))


# --- the shipped cards ----------------------------------------------------------------
def test_survey_cards():
    survey = load_study(MODELS / "survey.toml")
    assert survey.n_tasks == 600 == len(expand(survey))
    assert survey.axis_names == ("method", "n_features", "coverage", "replicate")
    assert survey.coords["method"] == ("birl", "policy_walk", "brex", "avril", "trajectory")
    assert survey.coords["n_features"] == (2, 4, 8)
    assert survey.coords["coverage"] == (0.25, 0.5, 0.75, 1.0)
    assert dict(survey.fixed)["size"] == 8 and dict(survey.fixed)["design"] == "trajectories"
    small = load_study(MODELS / "survey-small.toml")
    assert small.n_tasks == 24 == len(expand(small))
    assert small.coords["method"] == ("birl", "brex", "avril")
