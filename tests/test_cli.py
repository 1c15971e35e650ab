"""The pm-birl command line: fit a tiny card, a short demo, a tiny study, and one-line errors
with status 2."""

import importlib.metadata
import json
import subprocess
import sys

import pytest

import pm_birl
from pm_birl.cli import main

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
KEYS = ("rhat_max", "ess_bulk_min", "ess_tail_min", "divergences", "nevd", "cosine", "seconds")

TINY_CARD = """
[world]
kind = "gridworld"
size = 4
n_features = 2
seed = 1

[model]
likelihood = "boltzmann"

[sampler]
draws = 100
tune = 100
chains = 2
cores = 1
nuts_sampler = "pymc"

[output]
png = "tiny.png"
"""


def _check_json(path):
    figures = json.loads(path.read_text())
    for key in KEYS:
        assert key in figures, key
    for key in ("rhat_max", "ess_bulk_min", "nevd", "cosine", "seconds"):
        assert isinstance(figures[key], float), key
    assert isinstance(figures["divergences"], int)
    return figures


def test_fit_card(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # the card's png is relative to the current directory
    card = tmp_path / "tiny.toml"
    card.write_text(TINY_CARD)
    out = tmp_path / "tiny.json"
    assert main(["fit", str(card), "--json", str(out)]) == 0
    figures = _check_json(out)
    assert figures["experiment"]["size"] == 4
    assert figures["experiment"]["nuts_sampler"] == "pymc"
    assert (tmp_path / "tiny.png").read_bytes()[:8] == PNG_SIGNATURE
    printed, err = capsys.readouterr()
    assert "━" not in printed + err  # stderr is not a terminal: no bar without --progress
    assert "w[f0]" in printed and "w[f1]" in printed  # the ArviZ summary
    assert "Diagnosis:" in printed
    assert "nevd" in printed and "cosine" in printed


def test_demo(tmp_path, capsys):
    out, png = tmp_path / "demo.json", tmp_path / "demo.png"
    argv = ["demo", "--draws", "50", "--tune", "50", "--chains", "2", "--json", str(out)]
    assert main([*argv, "--png", str(png)]) == 0
    figures = _check_json(out)
    exp = figures["experiment"]
    assert (exp["size"], exp["n_features"], exp["coverage"], exp["chains"]) == (8, 4, 0.5, 2)
    assert (exp["draws"], exp["tune"]) == (50, 50)
    assert png.read_bytes()[:8] == PNG_SIGNATURE
    printed = capsys.readouterr().out
    assert "w[f3]" in printed and "Diagnosis:" in printed


def test_demo_computes_no_log_likelihood(tmp_path, monkeypatch, capsys):
    # nothing the demo prints or writes reads the group: it is not computed (a compile)
    import pymc as pm

    def refuse(*args, **kwargs):
        raise AssertionError("pm-birl demo computed the log-likelihood group")

    monkeypatch.setattr(pm, "compute_log_likelihood", refuse)
    out, png = tmp_path / "demo.json", tmp_path / "demo.png"
    argv = ["demo", "--draws", "20", "--tune", "20", "--chains", "2", "--json", str(out)]
    assert main([*argv, "--png", str(png)]) == 0
    assert _check_json(out)["experiment"]["draws"] == 20
    assert png.read_bytes()[:8] == PNG_SIGNATURE
    assert "w[f3]" in capsys.readouterr().out


def _one_line_error(capsys, pattern):
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("pm-birl: error: ")
    assert "Traceback" not in err
    assert pattern in lines[0]
    return lines[0]


def test_bad_card_returns_2(tmp_path, capsys):
    card = tmp_path / "bad.toml"
    card.write_text(TINY_CARD.replace("size = 4", "size = 4\ncolour = 3"))
    assert main(["fit", str(card)]) == 2
    line = _one_line_error(capsys, "world.colour")
    assert str(card) in line


def test_missing_card_returns_2(tmp_path, capsys):
    assert main(["fit", str(tmp_path / "absent.toml")]) == 2
    _one_line_error(capsys, "no such model card file")


def test_bad_setting_returns_2(capsys):
    assert main(["demo", "--draws", "0"]) == 2
    _one_line_error(capsys, "`draws`")


def test_missing_output_directory_fails_before_the_fit(tmp_path, capsys):
    missing = tmp_path / "missing" / "out.json"
    assert main(["demo", "--json", str(missing)]) == 2
    _one_line_error(capsys, "does not exist")


def test_version(capsys):
    assert main(["--version"]) == 0
    printed = capsys.readouterr().out.strip()
    assert printed == f"pm-birl {importlib.metadata.version('pm_birl')}"
    assert printed == f"pm-birl {pm_birl.__version__}"  # the metadata and the package agree


#: What ``--help`` and ``--version`` must not import: the libraries that take seconds.
HEAVY = ("pymc", "pytensor", "numba", "nutpie", "arviz", "matplotlib", "xarray", "pandas",
         "distributed", "rich", "pm_birl.experiments", "pm_birl.fitting")  # fmt: skip


@pytest.mark.parametrize(
    "argv",
    [
        ["--help"],
        ["--version"],
        ["fit", "--help"],
        ["demo", "--help"],
        ["study", "--help"],
        ["calibrate", "--help"],
    ],  # fmt: skip
)
def test_help_and_version_import_no_pymc(argv):
    """In a fresh interpreter, as the ``pm-birl`` script runs it: the answer, status 0, and
    none of the heavy libraries in ``sys.modules`` (``benchmarks/bench_import.py`` times it)."""
    code = (
        "import json, sys\n"
        "from pm_birl.cli import main\n"
        f"status = main({argv!r})\n"
        "print(json.dumps({'status': status, 'modules': sorted(sys.modules)}))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    *printed, last = proc.stdout.strip().splitlines()
    report = json.loads(last)
    assert report["status"] == 0
    assert sorted(m for m in HEAVY if m in report["modules"]) == []
    text = "\n".join(printed)
    if argv == ["--version"]:
        assert text == f"pm-birl {importlib.metadata.version('pm_birl')}"
    elif argv == ["--help"]:
        assert text.startswith("usage: pm-birl") and "COMMAND" in text
    else:  # a command's help lists its options, the progress flags among them
        assert text.startswith(f"usage: pm-birl {argv[0]}") and "--no-progress" in text


def test_progress_flags_exclude_each_other(capsys):
    assert main(["demo", "--progress", "--no-progress"]) == 2
    assert "not allowed with argument" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [[], ["frobnicate"], ["demo", "--draws", "many"], ["fit"]])
def test_usage_errors_return_2(argv, capsys):
    assert main(argv) == 2
    assert "usage: pm-birl" in capsys.readouterr().err


NAV_CARD = """
[world]
kind = "navigation"
scene = "lobby"
seed = 0
max_vertices = 60
connection_radius = 2.2

[behaviour]
name = "rude"

[demonstrations]
n_demonstrations = 4

[model]
likelihood = "trajectory"

[fit]
iterations = 2

[output]
png = "nav.png"
"""


def test_fit_navigation_card(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    card = tmp_path / "nav.toml"
    card.write_text(NAV_CARD)
    out = tmp_path / "nav.json"
    # --progress: the bars are shown although stderr is not a terminal here (as text lines)
    assert main(["fit", str(card), "--json", str(out), "--progress"]) == 0
    figures = json.loads(out.read_text())
    for key in ("cosine", "n_vertices", "n_edges", "seconds"):
        assert isinstance(figures[key], int | float), key
    assert 3 <= figures["n_vertices"] <= 60 and figures["n_edges"] > 0
    # two rounds on 60 vertices learn the behaviour, not the weights: the learned policy
    # behaves as the rude one (distance 0.0; sociable 0.15, polite 0.93), while the weights'
    # cosine is low (0.19) and is not asserted on
    assert figures["closest"] == "rude" and figures["matches"] is True
    assert figures["distances"]["rude"] < 0.05
    assert figures["experiment"]["behaviour"] == "rude"
    assert (tmp_path / "nav.png").read_bytes()[:8] == PNG_SIGNATURE
    printed, err = capsys.readouterr()
    assert "NavigationExperiment(" in printed and "Behaviour metrics" in printed
    assert "goal_deviation" in printed
    # why NaN, and why no convergence check (each iteration's fit is a MAP point)
    assert "note: flow_alignment is NaN (all rows): the scene has no flow region" in printed
    assert "Diagnosis: not applicable -- method 'map'" in printed and "FAILED" not in printed
    # the steps, the graph and both fits (map_jacobian="best"), each to its end
    lines = [line for line in err.splitlines() if not line.startswith("pm-birl: ")]
    labels = ("rude on the lobby", "navigation graph", "trajectory fit (map)")
    assert all(line.startswith(labels) for line in lines), err
    last = {label: [line for line in lines if line.startswith(label)][-1] for label in labels}
    assert "4/5" not in last["rude on the lobby"] and "5/5" in last["rude on the lobby"]
    assert "/60 " in last["navigation graph"]  # vertices sampled of max_vertices
    assert (
        "2/2" in last["trajectory fit (map)"] and "log-likelihood" in last["trajectory fit (map)"]
    )
    assert "━" not in printed  # never in the command's output


def test_bad_navigation_card_is_one_line(tmp_path, capsys):
    card = tmp_path / "nav.toml"
    card.write_text(NAV_CARD.replace('name = "rude"', 'name = "shy"'))
    assert main(["fit", str(card)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("pm-birl: error: ") and "behaviour.name" in err and "shy" in err
    assert len(err.splitlines()) == 1


STUDY_CARD = """
[study]
name = "cli-tiny"
replicates = 2

[settings]
size = 3
n_features = 2

[axes]
method = ["avril"]
coverage = [1.0]
"""


def test_study_card(tmp_path, capsys):
    card = tmp_path / "study.toml"
    card.write_text(STUDY_CARD)
    out = tmp_path / "out"
    argv = ["study", str(card), "--out", str(out), "--workers", "1", "--no-progress"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "'cli-tiny', 2 tasks" in printed and "2 ok, 0 failed, 0 missing" in printed
    assert f"wrote {out / 'results.nc'}" in printed
    for name in ("study.toml", "manifest.json", "run.json", "results.nc", "results.csv"):
        assert (out / name).is_file(), name
    records = [json.loads(p.read_text()) for p in (out / "tasks").glob("*.json")]
    assert len(records) == 2 and {r["status"] for r in records} == {"ok"}
    assert json.loads((out / "run.json").read_text())["workers"] == 1
    # the same command again resumes: nothing left to run; --figures draws the results
    assert main([*argv, "--figures"]) == 0
    assert json.loads((out / "run.json").read_text())["ran"] == 0
    for name in ("distance", "heatmaps", "nevd"):
        assert (out / f"{name}.png").read_bytes()[:8] == PNG_SIGNATURE, name


def test_bad_study_card_returns_2(tmp_path, capsys):
    card = tmp_path / "study.toml"
    card.write_text(STUDY_CARD.replace('method = ["avril"]', 'method = ["avril", "brx"]'))
    assert main(["study", str(card), "--out", str(tmp_path / "out")]) == 2
    line = _one_line_error(capsys, '`axes.method[1]` = "brx" is not a method')
    assert line.startswith(f"pm-birl: error: {card}: ")
    assert not (tmp_path / "out").exists()  # refused before anything was written


def test_study_workers_with_scheduler_returns_2(tmp_path, capsys):
    card = tmp_path / "study.toml"
    card.write_text(STUDY_CARD)
    argv = ["study", str(card), "--scheduler", "tcp://127.0.0.1:1", "--workers", "2"]
    assert main(argv) == 2
    _one_line_error(capsys, "--workers 2 sizes a local cluster")


def test_study_unreachable_scheduler_returns_2(tmp_path, capsys):
    dask = pytest.importorskip("dask")
    card = tmp_path / "study.toml"
    card.write_text(STUDY_CARD)
    argv = ["study", str(card), "--out", str(tmp_path / "out"), "--scheduler", "tcp://127.0.0.1:1"]
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        assert main(argv) == 2
    _one_line_error(capsys, "--scheduler tcp://127.0.0.1:1: cannot connect to a dask scheduler")
