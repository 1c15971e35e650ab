"""Benchmarks of the timed graph and closed-loop replanning in a moving airport.

Run from the repository root::

    python benchmarks/bench_closed_loop.py              # replanning (a minute or two)
    python benchmarks/bench_closed_loop.py --fidelity   # slice width: states vs fidelity
    python benchmarks/bench_closed_loop.py --runs 10    # also closed-loop runs
    python benchmarks/bench_closed_loop.py --scene busy # presets.busy_airport(n_people=30)

The scene is ``presets.airport(rng=seed, n_groups=4, n_flow=14, n_singles=8)`` (30
moving people: 4 standing pairs, a flow of 14, 8 strollers; the paper's seven features)
or, with ``--scene busy``, ``presets.busy_airport(rng=seed, n_people=30)`` (groups,
singles, a flow and walkers toward the goal; eight features), with its 150-vertex
controller graph (``build_navigation_graph(scene, rng=seed, n_initial=80)``).

**Replanning.** The target of issue 14 is >= 10 Hz (<= 100 ms per replan) on a
150-vertex graph with 30 moving people. Each replan is what a closed-loop decision costs
(:meth:`pm_birl.worlds.navigation.timed.Replanner.q`): predict the crowd from its observed
state, re-score the controllers the robot can reach within the window, solve the window
by backward induction, then (the safety layer of the closed loop, on by default) check
the decision's controllers against the prediction (``predicted_clearance``; the
replanner then also carries the standing people's lethal cost, made once per graph). The
observed states are the scene's own crowd at the decision
times of the polite policy's path and of random vertices at random times; each window is
timed on them after a warm-up, reporting the median and 90th percentile of the total and
of its parts, the controllers re-scored, and the Hz of the median.

**Fidelity** (``--fidelity``): for slice widths 0.5, 1 and 2 s, the timed graph's states
and build time, and along the timed optimal path of each behaviour the largest lag
between the slice time at which a controller is scored and the time the robot really
starts it, and the relative difference of the path's people features (relation, social,
density, flow heading) between the two, for durations rounded to the nearest slice (the
timed graph) and rounded up.

**Closed-loop runs** (``--runs N``): ``N`` runs of each behaviour's optimal policy
(:func:`pm_birl.experiments.closed_loop.run_closed_loop`, default settings: people
reacting, the timed horizon as time-out), with the wall time per run and per simulated
second, the replans' median, the success rate, collisions with people, contacts with
obstacles and the runs' durations.

Times are wall-clock seconds on this machine, which is shared (2 cores): the load
average is printed with every table.
"""

from __future__ import annotations

import argparse
import logging
import os
import platform
import time

import numpy as np

from pm_birl.experiments.behaviours import behaviour_weights
from pm_birl.experiments.closed_loop import (
    DEFAULT_SAFETY_HORIZON,
    make_replanner,
    predicted_clearance,
    run_closed_loop,
)
from pm_birl.planning import optimal_q
from pm_birl.worlds.navigation import presets
from pm_birl.worlds.navigation.builder import build_navigation_graph
from pm_birl.worlds.navigation.timed import build_timed_graph

BEHAVIOURS = ("polite", "sociable", "rude", "merge", "no_merge")


def _load() -> str:
    return "load {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


SCENE = {"kind": "airport"}


def _scene(seed: int):
    if SCENE["kind"] == "busy":
        return presets.busy_airport(rng=seed, n_people=30)
    return presets.airport(rng=seed, n_groups=4, n_flow=14, n_singles=8)


def _weights(behaviour: str, names):
    if SCENE["kind"] == "busy":
        from pm_birl.experiments.behaviours import airport_weights

        return airport_weights(behaviour, names)
    return behaviour_weights(behaviour, names)


def _graph(seed: int):
    scene = _scene(seed)
    t0 = time.perf_counter()
    nav = build_navigation_graph(scene, rng=seed, n_initial=80, progressbar=False)
    return scene, nav, time.perf_counter() - t0


def _decisions(timed, w, rng, n_random: int):
    """(vertex, time) of the optimal path's decisions and of random vertex-time pairs."""
    Q = timed.q_values(w)
    s, out = timed.start_state, []
    while not timed.mdp.terminal[s] and len(out) < 60:
        a = int(np.argmax(Q[s]))
        out.append((timed.vertex_of(s), timed.time_of(s) + rng.uniform(0, timed.slice)))
        s = timed.successor(s, a)
    live = np.flatnonzero(~timed.nav.mdp.terminal)
    for _ in range(n_random):
        out.append((int(rng.choice(live)), float(rng.uniform(0, 0.8 * timed.horizon))))
    return out


def bench_replan(seed: int, windows, n_random: int) -> None:
    scene, nav, t_nav = _graph(seed)
    t0 = time.perf_counter()
    timed = build_timed_graph(nav)
    t_timed = time.perf_counter() - t0
    kind = SCENE["kind"]
    print(f"\n{kind} seed {seed}: {len(scene.people)} people, {nav} built in {t_nav:.1f} s")
    print(f"{timed} built in {t_timed:.1f} s ({_load()})")
    w = _weights("polite", nav.feature_names)
    t0 = time.perf_counter()
    optimal_q(timed, w)
    t_opt = time.perf_counter() - t0
    t0 = time.perf_counter()
    timed.q_values(w)
    t_bi = time.perf_counter() - t0
    print(
        f"whole graph Q*: optimal_q {t_opt * 1e3:.0f} ms, backward induction {t_bi * 1e3:.0f} ms"
    )
    rng = np.random.default_rng(seed)
    decisions = _decisions(timed, w, rng, n_random)
    states = {t: scene.at_time(t).people for _, t in decisions}
    t0 = time.perf_counter()
    make_replanner(timed, w)
    print(f"replanner with the safety layer's lethal mask: {time.perf_counter() - t0:.2f} s")
    print(
        f"{'window':>7} {'safety':>6} {'total ms':>9} {'p90':>6} {'predict':>8} {'score':>6} "
        f"{'solve':>6} {'mask':>5} {'pairs':>6} {'Hz':>6}  load"
    )
    for window in windows:
        for safety in (False, True):
            rp = make_replanner(timed, w, window=window, safety=safety)
            v, t = decisions[0]
            rp.q(v, t, states[t].positions, states[t].velocities)  # warm-up
            rows = []
            for v, t in decisions:
                p = states[t]
                q = rp.q(v, t, p.positions, p.velocities, headings=p.headings)
                row = dict(rp.timings, mask=0.0)
                if safety and rp.prediction is not None:
                    tic = time.perf_counter()
                    avail = np.flatnonzero(np.isfinite(q))
                    predicted_clearance(
                        timed, v, avail, rp.prediction, horizon=DEFAULT_SAFETY_HORIZON
                    )
                    row["mask"] = time.perf_counter() - tic
                row["total"] += row["mask"]
                rows.append(row)
            tot = np.array([r["total"] for r in rows]) * 1e3
            med = {k: np.median([r[k] for r in rows]) for k in ("predict", "score", "solve")}
            mask = np.median([r["mask"] for r in rows])
            pairs = np.median([r["n_pairs"] for r in rows])
            print(
                f"{window:>6.0f}s {'on' if safety else 'off':>6} {np.median(tot):>9.1f} "
                f"{np.percentile(tot, 90):>6.1f} {med['predict'] * 1e3:>8.1f} "
                f"{med['score'] * 1e3:>6.1f} {med['solve'] * 1e3:>6.1f} {mask * 1e3:>5.1f} "
                f"{pairs:>6.0f} {1e3 / np.median(tot):>6.1f}  {_load()}"
            )


def bench_fidelity(seed: int) -> None:
    scene, nav, _ = _graph(seed)
    names = nav.feature_names
    people = [names.index(n) for n in ("relation", "social", "density", "flow_heading")]
    print(f"\nfidelity, airport seed {seed}, {nav} ({_load()})")
    print(f"{'slice':>6} {'states':>7} {'build s':>8} {'behaviour':>10} {'T s':>6} {'waits':>6} "
          f"{'err round':>10} {'err ceil':>9} {'lag round':>10} {'lag ceil':>9}")  # fmt: skip
    for width in (0.5, 1.0, 2.0):
        t0 = time.perf_counter()
        timed = build_timed_graph(nav, slice=width)
        build = time.perf_counter() - t0
        for beh in BEHAVIOURS:
            Q = timed.q_values(_weights(beh, names))
            s, pairs = timed.start_state, []
            while not timed.mdp.terminal[s] and len(pairs) < 200:
                a = int(np.argmax(Q[s]))
                pairs.append((timed.vertex_of(s), a))
                s = timed.successor(s, a)
            res = {}
            for mode, rnd in (("round", np.rint), ("ceil", np.ceil)):
                t_true = tau = lag = 0.0
                true = graph = 0.0
                for v, a in pairs:
                    tr = timed.trajectory(v, a)
                    d = width if a == timed.wait_action else (tr.shape[0] - 1) * nav.dt
                    n = 1 if a == timed.wait_action else max(1, rnd(d / width - 1e-9))
                    true = true + scene.path_features(tr, nav.dt, t0=t_true)
                    graph = graph + scene.path_features(tr, nav.dt, t0=min(tau, timed.horizon))
                    t_true += d
                    tau += n * width
                    lag = max(lag, abs(tau - t_true))
                err = np.abs(true[people] - graph[people]).sum() / max(
                    1e-9, np.abs(true[people]).sum()
                )
                res[mode] = (err, lag, t_true)
            waits = sum(a == timed.wait_action for _, a in pairs)
            print(
                f"{width:>6.1f} {timed.n_states:>7} {build:>8.1f} {beh:>10} "
                f"{res['round'][2]:>6.1f} {waits:>6} {100 * res['round'][0]:>9.1f}% "
                f"{100 * res['ceil'][0]:>8.1f}% {res['round'][1]:>10.1f} {res['ceil'][1]:>9.1f}"
            )


def bench_runs(seed: int, n_runs: int) -> None:
    scene, nav, _ = _graph(seed)
    timed = build_timed_graph(nav)
    print(f"\nclosed-loop runs, {SCENE['kind']} seed {seed}, {len(scene.people)} people, {timed}")
    print(
        f"{'behaviour':>10} {'runs':>5} {'reached':>8} {'collisions':>11} {'obstacle':>9} "
        f"{'T s (med)':>10} "
        f"{'wall s/run':>11} {'wall/sim s':>11} {'replan ms':>10} {'stopped s':>9}  load"
    )
    behaviours = BEHAVIOURS if SCENE["kind"] == "airport" else (*BEHAVIOURS, "slipstream")
    for beh in behaviours:
        w = _weights(beh, nav.feature_names)
        rp = make_replanner(timed, w)
        rng = np.random.default_rng(seed)
        runs, walls = [], []
        for _ in range(n_runs):
            t0 = time.perf_counter()
            runs.append(run_closed_loop(timed, w, rng=rng, replanner=rp))
            walls.append(time.perf_counter() - t0)
        sim = sum(r.duration for r in runs)
        replan = np.concatenate([r.replan_seconds for r in runs])
        print(
            f"{beh:>10} {n_runs:>5} {np.mean([r.reached for r in runs]):>8.0%} "
            f"{sum(r.collisions for r in runs):>11} {sum(r.obstacle_contacts for r in runs):>9} "
            f"{np.median([r.duration for r in runs]):>10.1f} {np.mean(walls):>11.2f} "
            f"{sum(walls) / sim:>11.3f} {1e3 * np.median(replan):>10.1f} "
            f"{np.median([r.stopped_seconds for r in runs]):>9.1f}  {_load()}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--windows", type=float, nargs="+", default=[4.0, 6.0, 8.0])
    parser.add_argument("--random", type=int, default=30, help="random decisions per window")
    parser.add_argument("--fidelity", action="store_true", help="the slice-width table")
    parser.add_argument("--runs", type=int, default=0, help="closed-loop runs per behaviour")
    parser.add_argument("--scene", choices=("airport", "busy"), default="airport")
    args = parser.parse_args()
    SCENE["kind"] = args.scene
    logging.basicConfig(level=logging.WARNING)
    print(f"{platform.platform()}, {os.cpu_count()} CPUs, {_load()}")
    if args.fidelity:
        bench_fidelity(args.seed)
        return
    bench_replan(args.seed, args.windows, args.random)
    if args.runs:
        bench_runs(args.seed, args.runs)


if __name__ == "__main__":
    main()
