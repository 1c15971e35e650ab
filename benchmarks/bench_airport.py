"""The busy-airport card per seed against the issue's targets, and what narrows the
social-disturbance cost's interval.

``python benchmarks/bench_airport.py [--seeds 5] [--first-seed 0] [--card CARD]`` runs the
card's (default ``models/airport.toml``)
:class:`~pm_birl.experiments.airport.AirportExperiment` (all five behaviours) once per seed
(seeds ``first-seed`` on) and prints one row per behaviour and seed: whether its own
expert's closed-loop metrics are the nearest (``matched``), the closed-loop success rate of
the policies of posterior draws, the cosine of the posterior mean to the generating
weights, the posterior's diagnosis and the seconds; then per behaviour the targets (own
expert matched best on >= 4 of 5 seeds, >= 95% closed-loop success, median cosine >= 0.9)
and each seed's card wall time against 10 minutes, with the load average (2 shared cores:
read times with it).

``--references`` instead runs only the references of every compared behaviour (the card's
``n_expert_runs`` closed-loop runs of the generating weights, the same runs as the card's)
and prints per seed and behaviour the success rate, the runs that reached the goal, the
collisions of each run, the seconds of protective stops and the median duration against
the horizon. ``--no-safety`` and ``--margin M`` set the card's ``safety`` and
``safety_margin`` (the closed loop's safety layer) in either mode.

``--narrowing [--first-setting K]`` instead fits ``polite`` (social-disturbance cost 1.35)
with more demonstrations and in sparser and denser scenes and prints the width of the 90%
interval of the ``social`` weight (and its coverage of the generating one), the table of
``docs/behaviours.md`` ("Airport").

No timing is asserted anywhere: this prints.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from pm_birl.experiments.airport import (
    AIRPORT_BEHAVIOURS,
    airport_references,
    run_airport_experiment,
)
from pm_birl.experiments.cards import load_card

ROOT = Path(__file__).resolve().parents[1]


def _load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def _verdict(ok) -> str:
    return "n/a" if ok is None else ("ok" if ok else "FAIL")


def _card(args):
    exp = load_card(args.card)
    change = {}
    if args.no_safety:
        change["safety"] = False
    if args.margin is not None:
        change["safety_margin"] = args.margin
    return exp.replace(**change) if change else exp


def references(args) -> None:
    exp0 = _card(args)
    print(f"card {args.card}: safety {exp0.safety}, margin {exp0.safety_margin} m\n")
    print(
        f"{'behaviour':<10} {'seed':>4} {'success':>7} {'reached':>7} {'stopped s':>9} "
        f"{'T med':>6} {'horizon':>7}  collisions per run"
    )
    totals: dict[str, list] = {}
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        t = time.perf_counter()
        load_before = _load()
        timed, refs = airport_references(exp0.replace(seed=seed))
        for b, ref in refs.items():
            runs = ref.runs
            totals.setdefault(b, []).extend(runs)
            print(
                f"{b:<10} {seed:>4} {ref.metrics['success'].mean():>7.2f} "
                f"{sum(r.reached for r in runs):>3}/{len(runs):<3} "
                f"{np.median([r.stopped_seconds for r in runs]):>9.1f} "
                f"{np.median([r.duration for r in runs]):>6.1f} {timed.horizon:>7.0f}  "
                f"{[r.collisions for r in runs]}",
                flush=True,
            )
        print(
            f"  seed {seed}: {time.perf_counter() - t:.0f} s (load {load_before} before, "
            f"{_load()} after)",
            flush=True,
        )
    print("\nover the seeds: success (reached, no contact), reached, collisions per run")
    for b, runs in totals.items():
        ok = np.mean([r.reached and r.collisions == 0 for r in runs])
        print(
            f"{b:<10} {ok:>5.2f} {np.mean([r.reached for r in runs]):>5.2f} "
            f"{np.mean([r.collisions for r in runs]):>5.2f}"
        )


def targets(args) -> None:
    exp0 = _card(args)
    print(f"card {args.card}: {exp0!r}\n")
    print(
        f"{'behaviour':<10} {'seed':>4} {'matched':>7} {'closest':<10} {'success':>7} "
        f"{'collide':>7} {'cosine':>6} {'diag':>5} {'rhat':>6} {'ess':>6} {'fit s':>6} "
        f"{'post s':>6} {'runs s':>6}"
    )
    rows: dict[str, list] = {b: [] for b in exp0.behaviours}
    walls = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        load_before = _load()
        t = time.perf_counter()
        result = run_airport_experiment(exp0.replace(seed=seed), progressbar=False)
        wall = time.perf_counter() - t
        walls.append((seed, wall, load_before, _load(), result.graph.n_states))
        for b, o in result.outcomes.items():
            d = o.diagnosis
            print(
                f"{b:<10} {seed:>4} {'yes' if o.matched else 'no':>7} {o.closest!s:<10} "
                f"{o.success_rate:>7.2f} {int(o.collisions.sum()):>7} {o.cosine:>6.3f} "
                f"{_verdict(d.ok):>5} {d.rhat_max:>6.3f} "
                f"{min(d.ess_bulk_min, d.ess_tail_min):>6.0f} {o.seconds['map']:>6.1f} "
                f"{o.seconds['posterior']:>6.1f} {o.seconds['closed_loop']:>6.1f}",
                flush=True,
            )
            rows[b].append(o)
    print("\ntargets per behaviour (over the seeds run)")
    print(f"{'behaviour':<10} {'matched':>9} {'success':>8} {'median cos':>10} {'diag ok':>8}")
    for b, outs in rows.items():
        matched = sum(o.matched for o in outs)
        success = float(np.mean([o.success_rate for o in outs]))
        cos = float(np.median([o.cosine for o in outs]))
        ok = sum(o.diagnosis.ok is True for o in outs)
        need = max(1, int(np.ceil(0.8 * len(outs))))
        print(
            f"{b:<10} {matched:>3}/{len(outs)} {'ok' if matched >= need else 'MISS':>4} "
            f"{success:>6.2f} {'ok' if success >= 0.95 else 'MISS':>4} {cos:>6.3f} "
            f"{'ok' if cos >= 0.9 else 'MISS':>4} {ok:>4}/{len(outs)}"
        )
    print("\ncard wall time (target <= 600 s on 2 cores)")
    for seed, wall, before, after, nv in walls:
        print(
            f"  seed {seed}: {wall:.0f} s {'ok' if wall <= 600 else 'MISS'} ({nv} vertices; "
            f"load {before} before, {after} after)"
        )


def narrowing(args) -> None:
    exp0 = load_card(ROOT / "models" / "airport-polite.toml")
    k = None
    print(
        f"{'setting':<24} {'people':>6} {'demos':>5} {'social median':>13} {'90% interval':>18} "
        f"{'width':>6} {'covers':>6} {'cosine':>6} {'diag':>5} {'seconds':>7} load"
    )
    settings = [
        ("default", {}),
        ("2x demonstrations", {"n_demonstrations": 2 * exp0.n_demonstrations}),
        ("4x demonstrations", {"n_demonstrations": 4 * exp0.n_demonstrations}),
        ("sparser (18 people)", {"n_people": 18}),
        ("denser (30 people)", {"n_people": 30}),
    ]
    for name, change in settings[args.first_setting :]:
        if "n_people" in change:  # n_people replaces the four counts
            change = change | dict.fromkeys(("n_groups", "n_singles", "n_flow", "n_walkers"))
        widths = []
        for seed in range(args.seeds):
            exp = exp0.replace(seed=seed, **change)
            t = time.perf_counter()
            result = run_airport_experiment(exp, progressbar=False)
            o = result.outcomes["polite"]
            table = o.weight_table()
            k = "social"
            r = table.loc[k]
            width = r["upper"] - r["lower"]
            widths.append(width)
            print(
                f"{name:<24} {len(result.scene.people):>6} {exp.n_demonstrations:>5} "
                f"{r['median']:>13.3f} [{r['lower']:>7.3f}, {r['upper']:>7.3f}] {width:>6.3f} "
                f"{'yes' if r['covered'] else 'no':>6} {o.cosine:>6.3f} "
                f"{_verdict(o.diagnosis.ok):>5} {time.perf_counter() - t:>7.1f} "
                f"{_load()}",
                flush=True,
            )
        if args.seeds > 1:
            print(f"{'':<24} median width over {args.seeds} seeds: {np.median(widths):.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--first-seed", type=int, default=0, help="seeds from this one on")
    parser.add_argument("--card", type=Path, default=ROOT / "models" / "airport.toml")
    parser.add_argument(
        "--narrowing", action="store_true", help="the social cost's interval table instead"
    )
    parser.add_argument(
        "--first-setting", type=int, default=0, help="--narrowing: skip the settings before"
    )
    parser.add_argument(
        "--references", action="store_true", help="only the references' closed-loop runs"
    )
    parser.add_argument("--no-safety", action="store_true", help="the card with safety off")
    parser.add_argument("--margin", type=float, default=None, help="the safety margin (m)")
    args = parser.parse_args()
    print(f"behaviours {AIRPORT_BEHAVIOURS}; load average {_load()}")
    if args.references:
        references(args)
    else:
        (narrowing if args.narrowing else targets)(args)


if __name__ == "__main__":
    main()
