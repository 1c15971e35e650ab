"""Model cards: the shipped card, round trips, and a named error for every bad entry."""

import re
from pathlib import Path

import pytest

from pm_birl.errors import ParameterError, PMBirlError
from pm_birl.experiments import GridworldExperiment
from pm_birl.experiments.cards import Card, CardError, dump_card, load_card, read_card

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "models" / "gridworld-boltzmann.toml"

SMALL = """
[world]
kind = "gridworld"
size = 4
n_features = 2
slip = 0
discount = 0.9
seed = 3

[demonstrations]
coverage = 0.75
expert_beta = 2

[model]
likelihood = "boltzmann"
beta = 4.0
prior = "laplace"
prior_scale = 2.0

[truth]
weights = [1, -0.5]

[sampler]
draws = 100
tune = 50
chains = 2
cores = 1
nuts_sampler = "pymc"
random_seed = 3

[output]
png = "out/small.png"
"""


def _write(tmp_path, text, name="card.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _replace(text, old, new):
    assert old in text
    return text.replace(old, new, 1)


# --- good cards -------------------------------------------------------------------------
def test_shipped_card_is_the_standard_experiment():
    card = read_card(SHIPPED)
    assert isinstance(card, Card)
    assert card.experiment == GridworldExperiment(
        size=8,
        n_features=4,
        slip=0.1,
        discount=0.95,
        coverage=0.5,
        expert_beta=None,
        beta=5.0,
        prior="normal",
        prior_scale=1.0,
        w_true=None,
        draws=1000,
        tune=1000,
        chains=4,
        seed=0,
    )
    assert card.experiment == GridworldExperiment()  # the defaults, as documented
    assert card.png == Path("gridworld-boltzmann.png")
    assert load_card(str(SHIPPED)) == card.experiment


def test_shipped_card_documents_every_key():
    text = SHIPPED.read_text()
    header = "\n".join(line for line in text.splitlines() if line.startswith("#"))
    for table, keys in {
        "world": ["kind", "size", "n_features", "slip", "discount", "seed"],
        "demonstrations": ["coverage", "n_trajectories", "horizon", "expert_beta"],
        "model": ["likelihood", "beta", "prior", "prior_scale"],
        "truth": ["weights"],
        "sampler": ["draws", "tune", "chains", "cores", "nuts_sampler", "random_seed"],
        "output": ["png"],
    }.items():
        assert f"# [{table}]" in header, table
        for key in keys:
            assert re.search(rf"^#   {key}\b", header, flags=re.MULTILINE), f"{table}.{key}"


def test_small_card_round_trips(tmp_path):
    card = read_card(_write(tmp_path, SMALL))
    exp = card.experiment
    assert exp == GridworldExperiment(
        size=4,
        n_features=2,
        slip=0.0,
        discount=0.9,
        coverage=0.75,
        expert_beta=2.0,
        beta=4.0,
        prior="laplace",
        prior_scale=2.0,
        w_true=(1.0, -0.5),
        draws=100,
        tune=50,
        chains=2,
        cores=1,
        nuts_sampler="pymc",
        seed=3,
    )
    assert card.png == Path("out/small.png")
    again = read_card(_write(tmp_path, dump_card(exp, png=card.png), name="again.toml"))
    assert again.experiment == exp
    assert again.png == card.png


def test_trajectory_card_round_trips(tmp_path):
    text = _replace(SMALL, "coverage = 0.75", "n_trajectories = 5\nhorizon = 12")
    exp = load_card(_write(tmp_path, text))
    assert (exp.coverage, exp.n_trajectories, exp.horizon) == (None, 5, 12)
    assert load_card(_write(tmp_path, dump_card(exp), name="again.toml")) == exp


def test_minimal_card_takes_the_defaults(tmp_path):
    text = '[world]\nkind = "gridworld"\n[model]\nlikelihood = "boltzmann"\n'
    card = read_card(_write(tmp_path, text))
    assert card.experiment == GridworldExperiment()
    assert card.png is None


def test_either_seed_sets_the_seed(tmp_path):
    text = _replace(SMALL, "seed = 3\n", "")  # world.seed: only sampler.random_seed is left
    assert load_card(_write(tmp_path, text)).seed == 3


# --- bad cards --------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("old", "new", "pattern"),
    [
        # unknown keys and tables
        ("size = 4", "size = 4\nsizes = 5", r"unknown key world\.sizes = 5.*size, n_features"),
        ("[truth]", "[prior]\nsigma = 1\n[truth]", r"unknown table \[prior\].*\[world\]"),
        ("[world]", 'title = "x"\n[world]', r'unknown top-level key title = "x"'),
        ("size = 4", "size = 4\n[world.extra]\na = 1", r"unknown key world\.extra = a table"),
        # wrong types
        ("size = 4", 'size = "4"', r'world\.size = "4" \(a string\).*expected an integer >= 2'),
        ("size = 4", "size = 4.0", r"world\.size = 4\.0 \(a float\).*expected an integer >= 2"),
        ("slip = 0", "slip = true", r"world\.slip = true \(a boolean\).*\[0, 1\)"),
        ("draws = 100", "draws = [100]", r"sampler\.draws = \[100\] \(an array\)"),
        ("weights = [1, -0.5]", 'weights = [1, "a"]', r'truth\.weights\[1\] = "a"'),
        ("weights = [1, -0.5]", "weights = 1.0", r"truth\.weights = 1\.0 \(a float\)"),
        ('png = "out/small.png"', "png = 3", r"output\.png = 3 \(an integer\).*string"),
        # out of range
        ("slip = 0", "slip = 1.5", r"world\.slip = 1\.5.*expected a number in \[0, 1\)"),
        ("coverage = 0.75", "coverage = 0", r"demonstrations\.coverage = 0 .*\(0, 1\]"),
        ("beta = 4.0", "beta = -1.0", r"model\.beta = -1\.0.*> 0"),
        ("beta = 4.0", "beta = nan", r"model\.beta = nan.*finite"),
        ("chains = 2", "chains = 0", r"sampler\.chains = 0.*integer >= 1"),
        # unsupported choices
        (
            'kind = "gridworld"',
            'kind = "maze"',
            r'world\.kind = "maze" .*expected one of .*gridworld',
        ),
        (
            'kind = "gridworld"',
            "kind = 1",
            r"world\.kind = 1 .*\['gridworld', 'navigation', 'airport'\]",
        ),
        (
            'likelihood = "boltzmann"',
            'likelihood = "maxent"',
            r'model\.likelihood = "maxent" .*expected one of .*boltzmann',
        ),
        (
            'prior = "laplace"',
            'prior = "Cauchy"',
            r'model\.prior = "Cauchy" .*normal.*laplace.*uniform',
        ),
        ('nuts_sampler = "pymc"', 'nuts_sampler = "stan"', r'sampler\.nuts_sampler = "stan"'),
        # missing and inconsistent keys
        ('kind = "gridworld"\n', "", r"world\.kind is missing"),
        ('likelihood = "boltzmann"\n', "", r"model\.likelihood is missing"),
        (
            "coverage = 0.75",
            "coverage = 0.75\nn_trajectories = 2\nhorizon = 3",
            r"coverage.*n_traj",
        ),
        ("coverage = 0.75", "n_trajectories = 2", r"n_trajectories = 2.*needs .*horizon"),
        ("coverage = 0.75", "coverage = 0.5\nhorizon = 3", r"demonstrations\.horizon = 3"),
        ("random_seed = 3", "random_seed = 4", r"sampler\.random_seed = 4 differs from world"),
        ("weights = [1, -0.5]", "weights = [1, -0.5, 2]", r"truth\.weights.*n_features = 2"),
        # issue 9: this card loaded, then died in a MemoryError
        ("size = 4", "size = 1000000000", r"would need about .* GiB .* above the limit of 4 GiB"),
    ],
)
def test_bad_entry_raises_card_error(tmp_path, old, new, pattern):
    path = _write(tmp_path, _replace(SMALL, old, new))
    with pytest.raises(CardError, match=pattern) as info:
        read_card(path)
    assert str(info.value).startswith(f"{path}: ")  # the message names the file


def test_card_error_is_a_pm_birl_error():
    assert issubclass(CardError, PMBirlError)
    assert issubclass(CardError, ValueError)
    assert not issubclass(CardError, ParameterError)


def test_not_toml(tmp_path):
    path = _write(tmp_path, "[world\nkind = ")
    with pytest.raises(CardError, match=r"not valid TOML"):
        load_card(path)


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(CardError, match=r"no such model card file"):
        load_card(tmp_path / "absent.toml")
    with pytest.raises(CardError, match=r"is a directory"):
        load_card(tmp_path)


def test_known_table_as_a_value(tmp_path):
    path = _write(tmp_path, 'world = "gridworld"\n')
    with pytest.raises(CardError, match=r'world = "gridworld" \(a string\).*table \[world\]'):
        load_card(path)


# --- the other likelihoods and methods --------------------------------------------------
GRIDWORLD_CARDS = sorted((ROOT / "models").glob("gridworld-*.toml"))


def test_every_shipped_gridworld_card_reads(tmp_path):
    assert {p.stem for p in GRIDWORLD_CARDS} >= {
        "gridworld-boltzmann",
        "gridworld-preference",
        "gridworld-avril",
        "gridworld-policywalk",
    }
    for path in GRIDWORLD_CARDS:
        card = read_card(path)
        assert card.png is not None, path
        again = read_card(_write(tmp_path, dump_card(card.experiment, png=card.png), path.name))
        assert again.experiment == card.experiment, path


def test_method_and_options_are_read(tmp_path):
    text = SMALL + '\n[fit]\nmethod = "policy_walk"\noptions = {delta = 0.05, n_steps = 10}\n'
    text = _replace(text, 'nuts_sampler = "pymc"\n', "")
    exp = load_card(_write(tmp_path, text))
    assert exp.method == "policy_walk" and exp.fit_method == "policy_walk"
    assert exp.fit_options == (("delta", 0.05), ("n_steps", 10))
    kwargs = exp.fit_kwargs
    assert kwargs["delta"] == 0.05 and kwargs["draws"] == 100 and "nuts" not in kwargs
    assert load_card(_write(tmp_path, dump_card(exp), name="again.toml")) == exp


def test_preference_card_reads_its_design(tmp_path):
    text = _replace(SMALL, "coverage = 0.75", "n_trajectories = 6\nhorizon = 5\nn_pairs = 9")
    text = _replace(
        text, 'likelihood = "boltzmann"', 'likelihood = "preference"\nnormalize = "unit"'
    )
    exp = load_card(_write(tmp_path, text))
    assert (exp.likelihood, exp.n_pairs, exp.normalize) == ("preference", 9, "unit")
    assert exp.fit_method == "nuts"


@pytest.mark.parametrize(
    ("extra", "pattern"),
    [
        ('[fit]\nmethod = "gibbs"\n', r"fit\.method = \"gibbs\".*one of \['nuts'"),
        ("[fit]\niterations = 0\n", r"fit\.iterations = 0 .*integer >= 1"),
        ("[fit]\noptions = {delta = [1, 2]}\n", r"fit\.options = \{\.\.\.\} \(a table\)"),
        ("[fit]\nmystery = 1\n", r"unknown key fit\.mystery"),
    ],
)
def test_bad_fit_entry_raises_card_error(tmp_path, extra, pattern):
    with pytest.raises(CardError, match=pattern):
        read_card(_write(tmp_path, SMALL + "\n" + extra))


def test_method_of_another_likelihood_is_refused(tmp_path):
    text = _replace(SMALL, "coverage = 0.75", "n_trajectories = 6\nhorizon = 5")
    text = _replace(text, 'likelihood = "boltzmann"', 'likelihood = "preference"')
    with pytest.raises(CardError, match="`method` = 'avril' does not fit"):
        read_card(_write(tmp_path, text + '\n[fit]\nmethod = "avril"\n'))


# --- navigation cards -------------------------------------------------------------------
NAV_CARDS = sorted((ROOT / "models").glob("nav-*.toml"))


def test_navigation_cards_read_as_navigation_experiments():
    from pm_birl.experiments.navigation import NavigationExperiment

    assert {p.stem for p in NAV_CARDS} >= {"nav-polite", "nav-sociable", "nav-rude", "nav-merge"}
    for path in NAV_CARDS:
        card = read_card(path)
        assert isinstance(card.experiment, NavigationExperiment), path
        assert card.experiment.behaviour == path.stem.removeprefix("nav-").replace("-", "_")
        assert load_card(path) == card.experiment


def test_navigation_card_output_table(tmp_path):
    base = NAV_CARDS[0].read_text()
    assert read_card(NAV_CARDS[0]).png == Path(NAV_CARDS[0].stem + ".png")
    head = base[: base.index("[output]")]
    assert read_card(_write(tmp_path, head)).png is None
    assert read_card(_write(tmp_path, head + '[output]\npng = "out/nav.png"\n')).png == Path(
        "out/nav.png"
    )
    with pytest.raises(CardError, match=r"unknown key output\.jpg"):
        read_card(_write(tmp_path, head + '[output]\njpg = "a"\n'))
    with pytest.raises(CardError, match=r"output\.png = 3"):
        read_card(_write(tmp_path, head + "[output]\npng = 3\n"))
