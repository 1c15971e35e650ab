"""NavigationExperiment: validation, cards, a run's result, and the behaviour recovery."""

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from pm_birl.errors import ParameterError
from pm_birl.experiments.behaviours import LEARNED_IN
from pm_birl.experiments.cards import CardError
from pm_birl.experiments.navigation import (
    NavigationExperiment,
    experiment_from_tables,
    run_navigation_experiment,
)
from pm_birl.testing import branching_graph

MODELS = Path(__file__).resolve().parents[2] / "models"
CASES = tuple(LEARNED_IN.items())


def test_defaults_and_to_dict_round_trip():
    exp = NavigationExperiment()
    assert exp.behaviour == "polite" and exp.scene == "lobby" and exp.crossing_pair is True
    assert NavigationExperiment(scene="corridor", behaviour="merge").crossing_pair is False
    d = exp.to_dict()
    json.dumps(d)
    assert NavigationExperiment(**d) == exp
    assert exp.compared_behaviours == ("polite", "sociable", "rude")
    np.testing.assert_allclose(exp.generating_weights, [-2.0, -1.35, -0.002, -0.1])


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("behaviour", "shy", "`behaviour` must be one of"),
        ("scene", "mall", "`scene` must be one of"),
        ("seed", -1, "`seed` must be an integer >= 0"),
        ("seed", 1.0, "`seed` must be an integer >= 0"),
        ("max_vertices", 301, r"`max_vertices` must be an integer in \[3, 300\]"),
        ("max_vertices", 2, r"`max_vertices` must be an integer in \[3, 300\]"),
        ("connection_radius", 0.0, "`connection_radius` must be a finite number > 0"),
        ("discount", 1.0, r"`discount` must be a number in \[0, 1\)"),
        ("n_demonstrations", 0, "`n_demonstrations` must be an integer >= 1"),
        ("expert_beta", -2.0, "`expert_beta` must be None"),
        ("beta", math.nan, "`beta` must be a finite number > 0"),
        ("prior", "flat", "`prior` must be one of"),
        ("iterations", 0, "`iterations` must be an integer >= 1"),
        ("method", "sgd", "`method` must be one of"),
        ("time_cost", -0.1, "`time_cost` must be a finite number >= 0"),
        ("crossing_pair", "yes", "`crossing_pair` must be None"),
        ("map_jacobian", "sometimes", "`map_jacobian` must be one of"),
    ],
)
def test_bad_fields_are_named(field, value, match):
    with pytest.raises(ParameterError, match=match) as info:
        NavigationExperiment(**{field: value})
    assert repr(value) in str(info.value)


def test_behaviour_must_fit_the_scene():
    with pytest.raises(ParameterError, match="weighs features the scene 'corridor' lacks"):
        NavigationExperiment(behaviour="polite", scene="corridor")
    with pytest.raises(ParameterError, match="`crossing_pair` = True needs scene 'lobby'"):
        NavigationExperiment(behaviour="merge", scene="corridor", crossing_pair=True)
    NavigationExperiment(behaviour="merge", scene="airport")
    with pytest.raises(ParameterError, match="weighs features the scene 'airport' lacks"):
        NavigationExperiment(behaviour="slipstream", scene="airport")
    street = NavigationExperiment(behaviour="slipstream", scene="street")
    assert street.crossing_pair is False
    assert street.compared_behaviours == ("slipstream", "direct")
    np.testing.assert_allclose(street.generating_weights, [-0.5, -2.0, -0.05, -0.1])


@pytest.mark.parametrize(("behaviour", "scene"), CASES)
def test_cards_map_onto_the_experiment(behaviour, scene):
    path = MODELS / f"nav-{behaviour}.toml"
    tables = tomllib.loads(path.read_text())
    exp = experiment_from_tables(tables, source=path.name)
    assert exp == NavigationExperiment(behaviour=behaviour, scene=scene)


def _tables():
    return tomllib.loads((MODELS / "nav-polite.toml").read_text())


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda t: t.update(sampler={"draws": 1}), r"\[sampler\]"),
        (lambda t: t["world"].update(size=8), "world.size = 8"),
        (lambda t: t["world"].update(kind="gridworld"), 'world.kind = "gridworld"'),
        (lambda t: t["world"].pop("kind"), "world.kind is missing"),
        (lambda t: t["model"].update(likelihood="boltzmann"), 'model.likelihood = "boltzmann"'),
        (lambda t: t["world"].update(max_vertices=1000), r"world.max_vertices = 1000.*\[3, 300\]"),
        (lambda t: t["behaviour"].update(name="shy"), 'behaviour.name = "shy"'),
        (lambda t: t["fit"].update(iterations=2.0), "fit.iterations = 2.0"),
        (lambda t: t["demonstrations"].update(expert="human"), 'demonstrations.expert = "human"'),
        (lambda t: t["demonstrations"].update(expert="optimal"), "demonstrations.expert_beta"),
        (lambda t: t["world"].update(scene="corridor"), 'behaviour.name = "polite"'),
    ],
)
def test_bad_cards_raise_card_error(edit, match):
    tables = _tables()
    edit(tables)
    with pytest.raises(CardError, match=match) as info:
        experiment_from_tables(tables, source="nav-polite.toml")
    assert "nav-polite.toml" in str(info.value)


def test_optimal_expert_card():
    tables = _tables()
    del tables["demonstrations"]["expert_beta"]
    tables["demonstrations"]["expert"] = "optimal"
    assert experiment_from_tables(tables, source="x.toml").expert_beta is None


def test_trajectory_map_jacobian_takes_the_unconstrained_mode():
    import pymc as pm

    import pm_birl
    from pm_birl.fitting.trajectory import fit_trajectory_birl

    world = branching_graph()
    expert = pm_birl.demonstrate(world, [-1.0, -0.2], n_trajectories=4, horizon=6, rng=3)

    def fit(**extra):
        prior = pm.Truncated.dist(pm.Normal.dist(0.0, 2.0), upper=0.0, shape=2)
        kw = dict(iterations=3, n_initial=3, beta=1.0, prior=prior, random_seed=4)
        return fit_trajectory_birl(world, expert, **(kw | extra))

    fits = {jac: fit(jacobian=jac) for jac in (False, True)}
    # without the Jacobian the mode of the posterior is on the bound w = 0 ...
    assert fits[False].w[1] > -1e-4
    # ... with it, the fit is the interior stationary point of logp + log|J| in x = log(-w)
    w = fits[True].w
    assert (w < -0.1).all()
    model = fits[True].model
    grad = model.compile_dlogp(jacobian=True)({"w_interval__": np.log(-w)})
    np.testing.assert_allclose(grad, 0.0, atol=1e-3)
    assert np.abs(model.compile_dlogp(jacobian=False)({"w_interval__": np.log(-w)})).max() > 0.5
    # the default is unchanged, and the option is checked
    np.testing.assert_allclose(fit().w, fits[False].w, atol=1e-6)
    with pytest.raises(ParameterError, match="`jacobian` must be True or False, got 'yes'"):
        fit(jacobian="yes")
    with pytest.raises(ParameterError, match="applies to method='map' only"):
        fit(jacobian=True, method="nuts", iterations=1)


def test_run_rejects_non_experiments():
    with pytest.raises(ParameterError, match="`exp` must be a NavigationExperiment"):
        run_navigation_experiment({"behaviour": "polite"})
    with pytest.raises(ParameterError, match="`progressbar` must be True, False or None"):
        run_navigation_experiment(NavigationExperiment(), progressbar=1)


@pytest.fixture(scope="module")
def small_result():
    exp = NavigationExperiment(
        behaviour="rude", seed=0, max_vertices=60, n_initial=30, iterations=3,
        n_demonstrations=4,
    )  # fmt: skip
    return run_navigation_experiment(exp)


def test_result_to_dict_and_plot(small_result, tmp_path):
    r = small_result
    d = r.to_dict()
    json.dumps(d)
    for key in ("cosine", "n_vertices", "n_edges", "seconds", "w_true", "w_learned", "metrics"):
        assert key in d
    assert d["n_vertices"] == r.graph.n_states <= 60
    assert set(d["metrics"]) == {"learned", "demonstrated", "polite", "sociable", "rude"}
    assert set(r.distances) == {"polite", "sociable", "rude"}
    # the fit recovers the rude weights (measured cosine 0.98; unrelated weights score ~0)
    assert r.cosine > 0.9
    assert r.seconds >= r.fit_seconds > 0
    assert r.fit.history.sizes["iteration"] == 3
    out = r.plot(tmp_path / "nav.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_same_seed_same_result(small_result, capsys):
    # with the progress bars asked for: the same result, and every step's bar to its end
    again = run_navigation_experiment(small_result.experiment, progressbar=True)
    np.testing.assert_allclose(again.w_learned, small_result.w_learned)
    lines = capsys.readouterr().err.splitlines()
    labels = ("rude on the lobby", "navigation graph", "trajectory fit (map)")
    assert all(line.startswith(labels) for line in lines)
    last = {label: [line for line in lines if line.startswith(label)][-1] for label in labels}
    assert "5/5" in last["rude on the lobby"]  # graph, demonstrations, two fits, scoring
    assert "3/3" in last["trajectory fit (map)"]
    other = run_navigation_experiment(small_result.experiment.replace(seed=1))
    assert other.graph.n_states != small_result.graph.n_states or not np.allclose(
        other.graph.poses, small_result.graph.poses
    )


# --- recovery: the behaviours learned are the demonstrated ones -----------------------------
@pytest.mark.parametrize(("behaviour", "scene"), CASES)
def test_behaviour_recovered_seed_0(behaviour, scene):
    """Seed 0 for every behaviour (no hand-picked seeds): goal reached, own expert matched."""
    r = run_navigation_experiment(NavigationExperiment(behaviour=behaviour, scene=scene))
    assert r.learned_path is not None, r.w_learned
    assert r.cosine >= 0.8, (r.w_true, r.w_learned)
    assert r.matches, r.distances
    assert r.to_dict()["jacobian"] == r.jacobian


@pytest.mark.slow
@pytest.mark.parametrize(("behaviour", "scene"), CASES)
def test_behaviour_recovered_over_5_seeds(behaviour, scene):
    runs = [
        run_navigation_experiment(NavigationExperiment(behaviour=behaviour, scene=scene, seed=s))
        for s in range(5)
    ]
    assert all(r.learned_path is not None for r in runs), [r.w_learned for r in runs]
    assert sum(r.matches for r in runs) >= 4, [r.distances for r in runs]
    assert sum(r.cosine >= 0.8 for r in runs) >= 4, [r.cosine for r in runs]
    assert np.median([r.cosine for r in runs]) >= 0.8, [r.cosine for r in runs]
    med = {b: np.median([r.distances[b] for r in runs]) for b in runs[0].distances}
    own = med.pop(behaviour)
    assert all(own < d for d in med.values()), (own, med)
