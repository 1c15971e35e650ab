"""Run a calibration on the study engine: one task per simulation, compiled once per shape.

:func:`run_simulation` is what a worker runs for simulation ``i``: it takes this thread's
:class:`~pm_birl.experiments.study.worker.CompileCache` entries of the calibration's shape
-- the :class:`~pm_birl.experiments.calibration.simulate.Simulator` (the simulating model's
forward function and log-likelihood) and the fit target (a nutpie compiled model for NUTS,
a ``pm.Model`` for PolicyWalk) -- builds them on the first simulation of the shape and
swaps the simulated world and data into them for every further one
(:func:`pm_birl.swap_data`, nutpie's ``with_data``). It fits, thins the draws to about
their ESS (:func:`~pm_birl.experiments.calibration.ranks.thin`) and ranks the true value of
every quantity among them:

* ``w[k]``: each weight;
* ``w_centred[k]``: each centred weight ``w[k] - mean(w)`` (with one-hot features and
  no terminal states ``sum(w)`` is not identified, so raw ranks have little power);
* ``loglik``: the log-likelihood of the simulated data, by the simulating model, at the
  true ``w`` and at each draw;
* ``value``: the optimal value of the centred reward, averaged over the live states,
  ``mean_s max_a Q*(s, a; w - mean(w))`` -- a policy-level function of ``w`` through
  the planner.

(The value under the *true* reward of a draw's optimal policy, the EVD's ingredient, is
not an SBC quantity: it depends on the truth as well as on the draw, and the true
reward's own policy is its maximum, so its rank would always be ``L``.)

:func:`run_calibration` runs every simulation of a card not yet finished in ``out`` on
:func:`~pm_birl.experiments.study.engine.run_tasks` (dask, resumable, one atomic file per
record) and returns a :class:`CalibrationResult`.
"""

from __future__ import annotations

import logging
import os
import socket
import time
from typing import Any

import numpy as np
import pymc as pm

from pm_birl.diagnostics import diagnose
from pm_birl.errors import ParameterError
from pm_birl.experiments.calibration.card import Calibration, load_calibration
from pm_birl.experiments.calibration.ranks import pit, rank, thin
from pm_birl.experiments.calibration.simulate import (
    Simulation,
    Simulator,
    build_model,
    design,
    expand,
    layout_of,
    placeholder,
    put_data,
    world_of,
)
from pm_birl.experiments.study.engine import quiet_fits, run_tasks
from pm_birl.experiments.study.store import StudyStore
from pm_birl.experiments.study.worker import thread_cache
from pm_birl.fitting.compile_nutpie import compile_nutpie
from pm_birl.fitting.fit import fit
from pm_birl.ops import clear_cache
from pm_birl.planning import optimal_q
from pm_birl.priors import weight_prior

__all__ = ["quantity_names", "run_calibration", "run_simulation"]

logger = logging.getLogger(__name__)


def quantity_names(n_features: int) -> list[str]:
    """The ranked quantities of a calibration with ``n_features`` weights, in order."""
    K = n_features
    return [f"w[{k}]" for k in range(K)] + [f"w_centred[{k}]" for k in range(K)] + [
        "loglik", "value"
    ]  # fmt: skip


def centred_value(mdp, w: np.ndarray) -> float:
    """``mean_s max_a Q*(s, a; w - mean(w))`` over the live states (see the module notes)."""
    w = np.asarray(w, dtype=np.float64)
    Q = optimal_q(mdp, w - w.mean())
    usable = mdp.action_mask & ~mdp.terminal[:, None]
    live = usable.any(axis=1)
    return float(np.where(usable, Q, -np.inf).max(axis=1)[live].mean())


def _quantities(mdp, w: np.ndarray, loglik: np.ndarray) -> np.ndarray:
    """The quantities of each row of ``w`` ((L, K), loglik (L,)) -> (L, Q)."""
    centred = w - w.mean(axis=1, keepdims=True)
    value = np.array([centred_value(mdp, row) for row in w])
    return np.column_stack([w, centred, loglik, value])


def _shape(card: Calibration, mdp) -> tuple:
    return (card.likelihood, mdp.n_states, mdp.n_actions, mdp.n_features,
            int(mdp.indices.shape[0]), card.data_size, card.n_trajectories, card.beta,
            card.prior, card.prior_scale)  # fmt: skip


def _prior_model(card: Calibration, K: int) -> pm.Model:
    """The ``"no_likelihood"`` fit: the prior of ``w`` alone."""
    with pm.Model(coords={"feature": list(range(K))}) as model:
        weight_prior("w", card.prior, scale=card.prior_scale, n_features=K)
    return model


def _fit_target(card: Calibration, sim: Simulation, fit_world, data):
    """The fit's model (``pm.Model``) or nutpie compiled model, fresh."""
    if card.variant == "no_likelihood":
        model = _prior_model(card, card.n_features)
    else:
        data = _fit_data(card, fit_world, data)
        model = build_model(card, fit_world, data, beta=card.fit_beta)
    if card.method == "nuts":
        return compile_nutpie(model)
    return model


def _fit_data(card: Calibration, world, data):
    """The data the fit sees (the first half of them for ``"drop_half"``)."""
    if card.variant != "drop_half":
        return data
    n = card.fit_size
    if card.likelihood == "boltzmann":
        from pm_birl.data import Demonstrations

        return Demonstrations(data.states[:n], data.actions[:n])
    from pm_birl.data.preferences import Preferences

    return Preferences(world, list(data.trajectories), data.pairs[:n])


def _fit(card: Calibration, sim: Simulation, target, fresh: bool, fit_world, data):
    n = card.fit_size if card.variant == "drop_half" else None
    if not fresh and card.variant != "no_likelihood":
        target = put_data(target, card, fit_world, data, n=n)
    if card.method == "nuts":
        import nutpie

        return nutpie.sample(
            target, draws=card.draws, tune=card.tune, chains=card.chains, cores=1,
            seed=sim.fit_seed, progress_bar=False, save_warmup=False,
        )  # fmt: skip
    result = fit(
        target, method=card.method, random_seed=sim.fit_seed, log_likelihood=False,
        draws=card.draws, tune=card.tune, chains=card.chains, cores=1, **dict(card.options),
    )  # fmt: skip
    return result.idata


def run_simulation(sim: Simulation) -> dict[str, Any]:
    """Simulate, fit and rank simulation ``sim`` (see the module notes).

    Returns
    -------
    dict
        JSON-ready: ``id``, ``coords``, ``status`` (``"ok"`` or ``"failed"``), ``error``,
        ``quantities`` (names), ``true`` (Q), ``ranks`` (Q, in ``0..n_draws``), ``pit``
        (Q), ``n_draws`` (L), ``step`` (the thinning step), ``ess_bulk_min``,
        ``r_hat_max``, ``divergences``, ``w_true`` (K), ``compiled``,
        ``compile_seconds``, ``fit_seconds``, ``seconds``, ``worker``.
    """
    start = time.perf_counter()
    clear_cache()
    cache = thread_cache()
    built = cache.compilations
    card = sim.card
    record: dict[str, Any] = {"id": sim.id, "coords": sim.coords,
                              "worker": f"{socket.gethostname()}:{os.getpid()}"}  # fmt: skip
    try:
        d, _ = design(sim)
        mdp = d.world.mdp
        key = _shape(card, mdp)
        simulator, sim_s, _ = cache.get(
            ("calibration-simulator", *key),
            lambda: Simulator(card, build_model(card, d.world, placeholder(card, d))),
        )
        d, w_true, data = simulator.simulate(sim)
        fit_world = world_of(card, layout_of(sim), discount=card.fit_world_discount)
        fit_key = ("calibration-fit", *key, card.method, card.options, card.variant,
                   card.fit_beta, card.fit_world_discount, card.fit_size)  # fmt: skip
        target, fit_build_s, fresh = cache.get(
            fit_key, lambda: _fit_target(card, sim, fit_world, data)
        )
        t0 = time.perf_counter()
        idata = _fit(card, sim, target, fresh, fit_world, data)
        fit_s = time.perf_counter() - t0
        draws = idata["posterior"]["w"].values  # (C, D, K)
        diag = diagnose(idata, var_names=["w"])
        kept, step = thin(draws, float(diag.ess_bulk_min), max_draws=card.max_draws)
        rng = np.random.default_rng(sim.streams()[3])
        true = _quantities(mdp, w_true[None, :], simulator.log_likelihood(w_true))[0]
        q_draws = _quantities(mdp, kept, simulator.log_likelihood(kept))
        ranks = rank(true, q_draws, rng)
        L = int(kept.shape[0])
        record.update(
            status="ok",
            error="",
            quantities=quantity_names(card.n_features),
            true=true.tolist(),
            ranks=ranks.tolist(),
            pit=pit(ranks, L, rng).tolist(),
            n_draws=L,
            step=int(step),
            ess_bulk_min=float(diag.ess_bulk_min),
            r_hat_max=float(diag.rhat_max),
            divergences=float(diag.divergences) if diag.has_divergence_stat else float("nan"),
            w_true=w_true.tolist(),
            compiled=fresh,
            compile_seconds=sim_s + fit_build_s,
            fit_seconds=fit_s,
        )
    except Exception as exc:  # recorded: the other simulations go on
        logger.warning("simulation %d (%s) failed: %s: %s", sim.index, sim.id,
                       type(exc).__name__, exc)  # fmt: skip
        record.update(status="failed", error=f"{type(exc).__name__}: {exc}",
                      compiled=cache.compilations > built)  # fmt: skip
    record["seconds"] = time.perf_counter() - start
    return record


def _runner(sim: Simulation) -> dict[str, Any]:
    """What a worker runs (PyMC's and nutpie's per-fit messages kept quiet)."""
    with quiet_fits():
        return run_simulation(sim)


def _group(sim: Simulation) -> tuple:
    """Every simulation of a card shares one shape."""
    return (sim.card.likelihood, sim.card.method, sim.card.variant)


def run_calibration(
    card: Calibration | str | os.PathLike[str],
    client=None,
    *,
    out: str | os.PathLike[str] | None = None,
    workers: int | None = None,
    progressbar: bool = True,
    retry_failed: bool = False,
    alpha: float = 0.05,
):
    """Run every simulation of ``card`` not yet finished in ``out``; test the ranks.

    Parameters
    ----------
    card : Calibration or path
        A :class:`~pm_birl.experiments.calibration.card.Calibration` or a card's path.
    client : distributed.Client, optional
        Run on this client's cluster; None starts a ``LocalCluster`` of ``workers``
        single-threaded processes for this call.
    out : path, optional
        The calibration's directory (the study store's layout: ``study.toml`` holds the
        calibration card, ``tasks/ID.json`` one record per simulation); finished
        simulations there are skipped, and ``results.nc`` and ``uniformity.csv`` are
        written at the end. None keeps everything in memory.
    workers : int, optional
        Workers of the local cluster (default one per core); not allowed with ``client``.
    progressbar : bool, default True
    retry_failed : bool, default False
        Run again the simulations recorded as failed.
    alpha : float, default 0.05
        Level of the multiplicity-corrected verdict
        (:func:`~pm_birl.experiments.calibration.uniformity.uniformity`).

    Returns
    -------
    CalibrationResult

    Raises
    ------
    CardError
        For a bad calibration card.
    ParameterError
        For a bad ``workers`` (or one given with ``client``), ``progressbar``,
        ``retry_failed`` or ``alpha``, or ``out`` holding another calibration or study.
    """
    from pm_birl._validation import check_int
    from pm_birl.experiments.calibration.uniformity import CalibrationResult, check_alpha

    if not isinstance(card, Calibration):
        card = load_calibration(card)
    for name, flag in (("progressbar", progressbar), ("retry_failed", retry_failed)):
        if not isinstance(flag, bool):
            raise ParameterError(f"`{name}` must be True or False, got {flag!r}")
    alpha = check_alpha(alpha)
    if workers is not None:
        if client is not None:
            raise ParameterError(
                f"`workers` = {workers!r} sizes a local cluster: leave it None with `client`"
            )
        workers = check_int("workers", workers, lower=1)
    sims = expand(card)
    store = StudyStore(out, card, sims) if out is not None else None
    done, seconds, n_workers = run_tasks(
        sims, _runner, client=client, workers=workers, store=store, progressbar=progressbar,
        retry_failed=retry_failed, group=_group, name=card.name,
    )  # fmt: skip
    records = [done[s.id] for s in sims if s.id in done]
    result = CalibrationResult(card, records, seconds=seconds, workers=n_workers, alpha=alpha)
    if store is not None:
        result.save(store.out)
    logger.info("%r", result)
    return result
