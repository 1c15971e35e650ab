"""The ``pm-birl`` command line.

::

    pm-birl [-v] demo [--seed N] [--draws N] [--tune N] [--chains N]
                      [--json PATH] [--png PATH] [--progress | --no-progress]
    pm-birl [-v] fit CARD [--json PATH] [--png PATH] [--save PATH] [--progress | --no-progress]
    pm-birl [-v] study CARD [--out DIR] [--scheduler ADDRESS] [--workers N]
                            [--retry-failed] [--progress | --no-progress] [--figures]
    pm-birl [-v] calibrate CARD [--out DIR] [--scheduler ADDRESS] [--workers N]
                                [--retry-failed] [--progress | --no-progress]
    pm-birl --version

``demo`` runs the standard experiment (the defaults of
:class:`~pm_birl.experiments.GridworldExperiment`, the same as
``models/gridworld-boltzmann.toml``: an 8x8 grid world with 4 features, 50% state
coverage by an optimal expert, ``beta = 5``, 4 chains of 1000 + 1000); ``fit`` runs a
model card (:mod:`pm_birl.experiments.cards`). Both print the ArviZ summary of ``w``, the
convergence :class:`~pm_birl.Diagnosis` and the recovery metrics, write the reward
heatmap PNG (``demo``: ``pm-birl-demo.png`` in the current directory; ``fit``: the
card's ``[output] png``, if any; ``--png`` overrides both) and, with ``--json``, the
figures of :meth:`~pm_birl.experiments.ExperimentResult.to_dict`; ``fit --save PATH``
writes the fitted result (:meth:`~pm_birl.FitResult.save`: the posterior, log likelihood
and every other group, the diagnosis, method, seconds, the card and pm_birl's version) for
:func:`pm_birl.load`; a grid-world fit computes its log-likelihood group only then (nothing
that ``demo`` or ``fit`` prints or writes otherwise reads it). A navigation card
(``models/nav-*.toml``) builds the scene's controller graph, learns the behaviour with the
trajectory-sample likelihood and prints the generating and learned weights, the behaviour
metrics and the cosine; its ``--json`` holds
:meth:`~pm_birl.experiments.navigation.NavigationResult.to_dict` (``cosine``,
``n_vertices``, ``n_edges``, ``seconds``, ...) and its PNG the scene, the graph and the
paths. An airport card (``models/airport*.toml``) learns behaviours in the moving busy
airport and runs the policies of posterior draws closed-loop; it prints, per behaviour, the
per-feature weight recovery with 90% intervals, the closed-loop success rate, collisions
and every metric's median and 90% interval, the distances to each behaviour's expert and
the posterior's diagnosis; its ``--json`` holds
:meth:`~pm_birl.experiments.airport.AirportResult.to_dict` and its PNG the
normativeness-against-functionality figure (``--save`` does not apply: it holds one fit per
behaviour). ``-v`` logs pm_birl's progress to stderr; convergence failures are logged as a
warning either way.

**Progress bars** (:mod:`pm_birl._progress`, on stderr): every command shows them when
stderr is a terminal -- the sampler's, a navigation card's steps (the controller graph,
each fit of the iterative trajectory BIRL), a study's or calibration's tasks -- and is
silent when it is not (a pipe, a log file, CI); ``--progress`` shows them anyway (as text
lines where stderr is not a terminal), ``--no-progress`` never.

``pm-birl --help``, ``pm-birl COMMAND --help`` and ``--version`` import nothing but this
module, argparse and pm_birl's errors (the version comes from the installed package's
metadata), so they answer at once; PyMC and the rest load when a command runs.

``study`` runs a study card (:mod:`pm_birl.experiments.study.card`, e.g.
``models/survey.toml``) on dask.distributed: a local cluster of ``--workers`` processes
(default: one per core) or the cluster whose scheduler is at ``--scheduler``. Each task is
written to ``--out`` (default ``study-<name>``) as it finishes; rerunning the same command
resumes, skipping the finished tasks. At the end it writes ``results.nc`` and
``results.csv`` there (with ``--figures`` also the survey's figures as PNGs) and prints the
time table.

``calibrate`` runs a calibration card (:mod:`pm_birl.calibration`, e.g.
``models/calibrate-boltzmann.toml``): simulation-based calibration on the same engine,
one task per simulation, written to ``--out`` (default ``calibrate-<name>``) as it finishes
and resumed on a rerun. At the end it writes ``results.nc``, ``uniformity.csv``,
``summary.json``, ``ranks.png`` and ``ecdf.png`` there and prints the tests and the
verdict (the exit status is 0 whether the ranks pass or fail: read the verdict).

Exit status: 0 after a run (whether or not the convergence checks passed: read the
diagnosis), 2 for bad input -- a usage error, or a :class:`~pm_birl.PMBirlError` such as
a bad card, reported as one line ``pm-birl: error: ...`` on stderr.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

from pm_birl.errors import PMBirlError

__all__ = ["main"]

_DEMO_PNG = "pm-birl-demo.png"


def _version() -> str:
    """The installed package's version (its metadata: no import of the package's code)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("pm_birl")
    except PackageNotFoundError:  # run from a source tree that is not installed
        from pm_birl import __version__

        return __version__


def _add_progress(p: argparse.ArgumentParser) -> None:
    """``--progress`` / ``--no-progress``: ``args.progress`` is True, False or None."""
    group = p.add_mutually_exclusive_group()
    group.add_argument(
        "--progress",
        dest="progress",
        action="store_true",
        default=None,
        help="show progress bars even when stderr is not a terminal (default: in a terminal)",
    )
    group.add_argument(
        "--no-progress", dest="progress", action="store_false", help="no progress bars"
    )


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pm-birl",
        description="Bayesian inverse reinforcement learning as PyMC models.",
    )
    parser.add_argument("--version", action="version", version=f"pm-birl {_version()}")
    parser.add_argument(
        "-v", "--verbose", action="store_true", help="log progress (INFO) to stderr"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    def outputs(p: argparse.ArgumentParser, png_help: str) -> None:
        p.add_argument("--json", metavar="PATH", type=Path, help="write the figures as JSON")
        p.add_argument("--png", metavar="PATH", type=Path, help=png_help)
        _add_progress(p)

    demo = sub.add_parser(
        "demo",
        help="run the standard 8x8 grid-world experiment",
        description=(
            "Run the standard experiment: 8x8 grid world, 4 features, slip 0.1, discount "
            "0.95, 50%% state coverage by an optimal expert, Boltzmann likelihood with "
            "beta 5 and a N(0, 1) prior, 4 chains x (1000 tune + 1000 draws)."
        ),
    )
    demo.add_argument("--seed", type=int, default=0, metavar="N", help="seed (default 0)")
    demo.add_argument("--draws", type=int, default=1000, metavar="N", help="draws per chain")
    demo.add_argument("--tune", type=int, default=1000, metavar="N", help="tuning steps")
    demo.add_argument("--chains", type=int, default=4, metavar="N", help="number of chains")
    outputs(demo, f"write the reward heatmap here (default {_DEMO_PNG})")

    fit = sub.add_parser(
        "fit",
        help="run a model card",
        description=(
            "Run the experiment of a model card (a TOML file, see pm_birl.experiments.cards)."
        ),
    )
    fit.add_argument("card", type=Path, metavar="CARD", help="model card (.toml)")
    outputs(fit, "write the reward heatmap here (default: the card's [output] png)")
    fit.add_argument(
        "--save",
        metavar="PATH",
        type=Path,
        help="write the fitted result as netCDF (read it back with pm_birl.load)",
    )

    study = sub.add_parser(
        "study",
        help="run a study card on dask.distributed (resumable)",
        description=(
            "Run every task of a study card (a TOML file, see "
            "pm_birl.experiments.study.card) not yet finished in --out, on a local dask "
            "cluster or an existing one."
        ),
    )
    study.add_argument("card", type=Path, metavar="CARD", help="study card (.toml)")
    study.add_argument(
        "--out", type=Path, metavar="DIR", help="the study's directory (default study-NAME)"
    )
    study.add_argument(
        "--scheduler", metavar="ADDRESS", help="run on this dask scheduler (tcp://host:port)"
    )
    study.add_argument(
        "--workers", type=int, metavar="N", help="local cluster workers (default: one per core)"
    )
    study.add_argument("--retry-failed", action="store_true", help="run the failed tasks again")
    _add_progress(study)
    study.add_argument(
        "--figures", action="store_true", help="also write the survey's figures as PNGs"
    )
    calibrate = sub.add_parser(
        "calibrate",
        help="simulation-based calibration of a likelihood and sampler (resumable)",
        description=(
            "Run every simulation of a calibration card (a TOML file, see "
            "pm_birl.calibration) not yet finished in --out, on a local dask cluster or an "
            "existing one, and test the ranks for uniformity."
        ),
    )
    calibrate.add_argument("card", type=Path, metavar="CARD", help="calibration card (.toml)")
    calibrate.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="the calibration's directory (default calibrate-NAME)",
    )
    calibrate.add_argument(
        "--scheduler", metavar="ADDRESS", help="run on this dask scheduler (tcp://host:port)"
    )
    calibrate.add_argument(
        "--workers", type=int, metavar="N", help="local cluster workers (default: one per core)"
    )
    calibrate.add_argument(
        "--retry-failed", action="store_true", help="run the failed simulations again"
    )
    _add_progress(calibrate)
    return parser


def _client(args: argparse.Namespace):
    """The client of ``--scheduler`` (None without it); refuses ``--workers`` with it."""
    if args.scheduler is None:
        return None
    if args.workers is not None:
        from pm_birl.errors import ParameterError

        raise ParameterError(
            f"--workers {args.workers} sizes a local cluster: leave it out with --scheduler"
        )
    from distributed import Client

    try:
        return Client(args.scheduler)
    except OSError as exc:  # refused, timed out
        raise OSError(
            f"--scheduler {args.scheduler}: cannot connect to a dask scheduler there ({exc})"
        ) from None


def _run_calibrate(args: argparse.Namespace) -> int:
    import matplotlib.pyplot as plt

    from pm_birl._progress import resolve
    from pm_birl.calibration import (
        ecdf_differences,
        load_calibration,
        rank_histograms,
        run_calibration,
    )

    card = load_calibration(args.card)
    out = args.out if args.out is not None else Path(f"calibrate-{card.name}")
    client = _client(args)
    print(
        f"pm-birl calibrate: {card.name!r}, {card.likelihood} / {card.method}, variant "
        f"{card.variant!r}, N = {card.simulations} -> {out}",
        flush=True,
    )
    try:
        result = run_calibration(
            card,
            client,
            out=out,
            workers=args.workers,
            progressbar=resolve(args.progress),
            retry_failed=args.retry_failed,
        )
    finally:
        if client is not None:
            client.close()
    print(repr(result))
    print()
    print(result.table().to_string(float_format=lambda x: f"{x:.3g}"))
    for name, draw in (("ranks", rank_histograms), ("ecdf", ecdf_differences)):
        fig = draw(result)
        fig.savefig(out / f"{name}.png", dpi=110)
        plt.close(fig)
    print(f"verdict: {result.verdict}")
    print(f"wrote {out / 'results.nc'}, {out / 'uniformity.csv'}, ranks.png and ecdf.png")
    return 0


def _report(result, *, json_path: Path | None, png_path: Path | None) -> None:
    print("Posterior of w:")
    print(result.summary())
    print()
    if result.diagnosis is None:
        print(
            f"Convergence checks: not applicable to method {result.experiment.fit_method!r} "
            "(a point estimate or independent draws from a fitted approximation)"
        )
    else:
        print(repr(result.diagnosis))
    print()
    print("Recovery metrics (posterior mean of w):")
    for key, value in result.metrics.items():
        print(f"  {key:<16} {value:.4f}")
    sample = "n/a" if result.sample_seconds is None else f"{result.sample_seconds:.1f} s"
    print(f"  {'seconds':<16} {result.seconds:.1f} (sampling {sample})")
    if png_path is not None:
        print(f"wrote {result.plot(png_path)}")
    if json_path is not None:
        json_path.write_text(json.dumps(result.to_dict(), indent=2) + "\n")
        print(f"wrote {json_path}")


def _report_navigation(result, *, json_path: Path | None, png_path: Path | None) -> None:
    exp = result.experiment
    print(f"Learned {exp.behaviour!r} on the {exp.scene} scene:")
    names = list(exp.feature_names)
    width = max(len(n) for n in names)
    print(f"  {'feature':<{width}}  {'generating':>10}  {'learned':>10}")
    for name, a, b in zip(names, result.w_true, result.w_learned, strict=True):
        print(f"  {name:<{width}}  {a:>10.4f}  {b:>10.4f}")
    print()
    from pm_birl.diagnostics import diagnose
    from pm_birl.experiments.behaviour_metrics import undefined_notes

    print("Behaviour metrics (learned policy, its expert, and each behaviour's expert):")
    print(result.metrics.to_string(float_format=lambda x: f"{x:.3f}"))
    for note in undefined_notes(result.metrics):
        print(f"  note: {note}")
    print()
    print(repr(diagnose(result.fit, var_names="w")))  # "not applicable" for a MAP fit
    print()
    distances = ", ".join(f"{b} {d:.3f}" for b, d in result.distances.items())
    print(f"  {'cosine':<16} {result.cosine:.4f}")
    print(f"  {'closest expert':<16} {result.closest} (distances: {distances})")
    print(f"  {'graph':<16} {result.n_vertices} vertices, {result.n_edges} edges")
    print(
        f"  {'seconds':<16} {result.seconds:.1f} (graph {result.build_seconds:.1f}, "
        f"fit {result.fit_seconds:.1f})"
    )
    if png_path is not None:
        print(f"wrote {result.plot(png_path)}")
    if json_path is not None:
        json_path.write_text(json.dumps(result.to_dict(), indent=2) + "\n")
        print(f"wrote {json_path}")


def _report_airport(result, *, json_path: Path | None, png_path: Path | None) -> None:
    import numpy as np

    exp = result.experiment
    g = result.to_dict()["graph"]
    print(
        f"Busy airport (seed {exp.seed}): {g['n_vertices']} vertices, {g['n_edges']} edges, "
        f"{g['n_slices']} slices of {exp.slice:g} s ({g['n_timed_states']} timed states)"
    )
    fmt = {"float_format": lambda x: f"{x:.3f}"}
    for b, o in result.outcomes.items():
        print()
        print(f"== {b} ==")
        print("Weights (generating, last MAP, posterior median and 90% interval):")
        print(o.weight_table().to_string(**fmt))
        print(
            f"  cosine of the posterior mean {o.cosine:.4f}; per draw median "
            f"{np.median(o.cosines):.4f}"
        )
        print(
            f"Closed loop ({len(o.runs)} runs of posterior draws' policies): success rate "
            f"{o.success_rate:.2f}, collisions {int(o.collisions.sum())} in "
            f"{int((o.collisions > 0).sum())} runs"
        )
        table = o.summary.copy()
        table["expert"] = result.references[b].medians.reindex(table.index)
        print(table.to_string(**fmt))
        distances = ", ".join(f"{k} {d:.3f}" for k, d in o.distances.items())
        print(f"  closest expert {o.closest} (matched: {o.matched}; distances: {distances})")
        print(repr(o.diagnosis))
    print()
    print(
        f"matched {sum(o.matched for o in result.outcomes.values())} of {len(result.outcomes)}"
        f"; seconds {result.seconds:.1f} (graphs {result.build_seconds:.1f}, references "
        f"{result.reference_seconds:.1f})"
    )
    if png_path is not None:
        print(f"wrote {result.plot(png_path)}")
    if json_path is not None:
        json_path.write_text(json.dumps(result.to_dict(), indent=2) + "\n")
        print(f"wrote {json_path}")


def _run_study(args: argparse.Namespace) -> int:
    from pm_birl.experiments.study import load_study, run_study
    from pm_birl.experiments.study.figures import time_table

    study = load_study(args.card)
    out = args.out if args.out is not None else Path(f"study-{study.name}")
    if args.scheduler is not None and args.workers is not None:
        from pm_birl.errors import ParameterError

        raise ParameterError(
            f"--workers {args.workers} sizes a local cluster: leave it out with --scheduler"
        )
    print(f"pm-birl study: {study.name!r}, {study.n_tasks} tasks -> {out}", flush=True)
    client = None
    if args.scheduler is not None:
        from distributed import Client

        try:
            client = Client(args.scheduler)
        except OSError as exc:  # refused, timed out
            raise OSError(
                f"--scheduler {args.scheduler}: cannot connect to a dask scheduler there ({exc})"
            ) from None
    try:
        result = run_study(
            study,
            client,
            out=out,
            workers=args.workers,
            progressbar=args.progress,
            retry_failed=args.retry_failed,
        )
    finally:
        if client is not None:
            client.close()
    print(repr(result))
    print()
    print(time_table(result.dataset).to_string(float_format=lambda x: f"{x:.3g}"))
    if args.figures:
        for path in _study_figures(result, out):
            print(f"wrote {path}")
    print(f"wrote {out / 'results.nc'} and {out / 'results.csv'}")
    return 0


def _study_figures(result, out: Path) -> list[Path]:
    from pm_birl.experiments.study import figures

    ds = result.dataset
    paths = []
    for name, draw in (
        ("distance", figures.plot_distance),
        ("heatmaps", figures.plot_reward_heatmaps),
        ("nevd", figures.plot_nevd_coverage),
    ):
        path = out / f"{name}.png"
        try:
            fig = draw(ds)
        except PMBirlError as exc:  # e.g. an axis the figure cannot show: say so, go on
            logging.getLogger("pm_birl").warning("no %s figure: %s", name, exc)
            continue
        fig.savefig(path, dpi=110)
        paths.append(path)
    return paths


def _save_result(result, path: Path, *, card: Path) -> Path:
    """Save the fit of an experiment's result with the card that produced it."""
    from pm_birl.fitting.result import FitResult

    fit = getattr(result, "fit", None)  # a navigation result holds its TrajectoryFit
    idata = result.idata if fit is None else fit.idata
    method = result.experiment.fit_method if fit is None else fit.method
    config = {
        "card": str(card),
        "card_text": card.read_text(),
        "experiment": result.experiment.to_dict(),
    }
    diagnosis = getattr(result, "diagnosis", None)
    if fit is not None and "sample_stats" in idata.children:  # as run_experiment does
        from pm_birl.diagnostics import diagnose

        diagnosis = diagnose(idata, var_names="w")
    return FitResult(idata, diagnosis, method, result.seconds, config=config).save(path)


def _run(args: argparse.Namespace) -> int:
    # ArviZ first, while the stack is shallow and few modules are loaded: arviz_base's
    # NumPyro converter lazy-loads jax and numpyro, and lazy_loader.load calls
    # inspect.stack() for a module that is not installed, whose cost is (frames on the
    # stack) x (modules loaded): 0.5-0.6 s when PyMC's and pm_birl's imports reach it
    # deep down, a fraction of that here. Every command imports it anyway.
    import arviz_stats  # noqa: F401
    import matplotlib

    matplotlib.use("Agg")
    if args.command == "study":
        return _run_study(args)
    if args.command == "calibrate":
        return _run_calibrate(args)

    from pm_birl._progress import resolve
    from pm_birl.experiments.airport import AirportExperiment, run_airport_experiment
    from pm_birl.experiments.cards import read_card
    from pm_birl.experiments.gridworld import GridworldExperiment, run_experiment
    from pm_birl.experiments.navigation import (
        NavigationExperiment,
        run_navigation_experiment,
    )

    if args.command == "demo":
        exp = GridworldExperiment(
            seed=args.seed, draws=args.draws, tune=args.tune, chains=args.chains
        )
        png = args.png if args.png is not None else Path(_DEMO_PNG)
    else:
        card = read_card(args.card)
        exp = card.experiment
        png = args.png if args.png is not None else card.png
    save = getattr(args, "save", None)  # fit only
    if save is not None and isinstance(exp, AirportExperiment):
        from pm_birl.errors import ParameterError

        raise ParameterError(
            f"--save {str(save)!r} writes one fit, but an airport card ({args.card}) fits "
            "one posterior per behaviour: leave --save out (--json holds the figures)"
        )
    for path in (args.json, png, save):  # fail before the fit, not after it
        if path is not None and not path.parent.is_dir():
            raise OSError(
                f"cannot write {str(path)!r}: directory {str(path.parent)!r} does not exist"
            )
    shown = ", ".join(
        f"{name}={value!r}"
        for name, value in exp.settings().items()
        if value != type(exp).model_fields[name].default
    )
    print(f"pm-birl {args.command}: {type(exp).__name__}({shown})", flush=True)
    if isinstance(exp, AirportExperiment):
        result = run_airport_experiment(exp, progressbar=args.progress)
        _report_airport(result, json_path=args.json, png_path=png)
    elif isinstance(exp, NavigationExperiment):
        result = run_navigation_experiment(exp, progressbar=args.progress)
        _report_navigation(result, json_path=args.json, png_path=png)
    else:
        # the log-likelihood group only where it is kept (--save): nothing printed or
        # written otherwise reads it, and it costs a compile (seconds on a cold cache)
        result = run_experiment(
            exp, progressbar=resolve(args.progress), log_likelihood=save is not None
        )
        _report(result, json_path=args.json, png_path=png)
    if save is not None:
        print(f"wrote {_save_result(result, save, card=args.card)}")
    return 0


class _StderrHandler(logging.StreamHandler):
    """A stream handler on whatever ``sys.stderr`` is when a record is written."""

    def __init__(self) -> None:
        super().__init__()

    @property
    def stream(self):  # the live progress display swaps sys.stderr for its own proxy
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:  # StreamHandler.__init__ sets it: sys.stderr is used
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``pm-birl`` command line.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name; ``sys.argv[1:]`` by default.

    Returns
    -------
    int
        Exit status: 0 on success, 2 for a usage error or a :class:`~pm_birl.PMBirlError`
        (printed as ``pm-birl: error: <message>`` on stderr, without a traceback) or an
        output file that cannot be written.
    """
    parser = _parser()
    try:
        args = parser.parse_args(None if argv is None else list(argv))
    except SystemExit as exc:  # --help, --version and usage errors
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    # pm_birl's own log records (PyMC logs through its own handler) go to stderr for the
    # duration of the command: the sys.stderr of the moment, so that a record written while
    # a progress bar is drawn goes above the bar
    handler = _StderrHandler()
    handler.setFormatter(logging.Formatter("pm-birl: %(levelname)s: %(message)s"))
    handler.setLevel(logging.INFO if args.verbose else logging.WARNING)
    package_logger = logging.getLogger("pm_birl")
    old_level = package_logger.level
    package_logger.addHandler(handler)
    if args.verbose:
        package_logger.setLevel(logging.INFO)
    try:
        return _run(args)
    except (PMBirlError, OSError) as exc:
        print(f"pm-birl: error: {exc}", file=sys.stderr)
        return 2
    finally:
        package_logger.removeHandler(handler)
        package_logger.setLevel(old_level)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
