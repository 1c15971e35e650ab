"""Run one study task where it lands: compile once per shape, swap the data, fit, score.

Each process (a dask worker, or the caller's process) keeps its compiled models in a
per-thread cache keyed by :func:`shape_key`: the likelihood, the fitting method, the
world's array shapes and what is fixed in the graph (``beta``, the prior). The first task
of a key builds the model (and, for NUTS, compiles it with nutpie); every further task
swaps its world and data in with :func:`pm_birl.swap_data` -- ``compiled.with_data`` for
NUTS, ``pm.set_data`` for the methods that fit a ``pm.Model`` (PolicyWalk, MAP, ADVI,
AVRIL), whose PyTensor functions PyTensor's own cache rebuilds without recompiling C code.
The trajectory-sample fit builds its model inside each call (one per task).

Before each task the calling thread's policy cache is emptied
(:func:`pm_birl.ops.clear_cache`), and nutpie runs each fit's chains on fresh threads
whose caches start empty: the planner's warm starts never carry over from another task,
so a task gives the same draws whichever tasks ran before it on the same worker.

:func:`run_task` never raises for a task that fails: it returns a record with
``status = "failed"`` and the error, so the other tasks go on.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from typing import Any

import numpy as np

from pm_birl.diagnostics import diagnose
from pm_birl.experiments.study.tasks import Task, TaskData, make_data
from pm_birl.fitting.compile_nutpie import compile_nutpie
from pm_birl.fitting.fit import fit
from pm_birl.fitting.trajectory import fit_trajectory_birl
from pm_birl.likelihoods import boltzmann_model
from pm_birl.likelihoods.preferences import preference_model
from pm_birl.likelihoods.swap import swap_data
from pm_birl.metrics import posterior_metrics
from pm_birl.ops import clear_cache

__all__ = ["CompileCache", "run_task", "shape_key", "distance"]

logger = logging.getLogger(__name__)

#: Methods whose draws form Markov chains.
MCMC = ("nuts", "policy_walk")


def shape_key(task: Task, data: TaskData) -> tuple:
    """What one compiled model serves: the likelihood and method, ``(S, A, K)`` and the
    number of stored transitions of the world, and ``beta`` and the prior (fixed in the
    graph). The data's lengths (pairs, preferences) are swapped in."""
    mdp = data.world.mdp
    s = task.settings
    return (
        task.spec.likelihood,
        task.spec.method,
        mdp.n_states,
        mdp.n_actions,
        mdp.n_features,
        int(mdp.indices.shape[0]),
        s.beta,
        s.prior,
        s.prior_scale,
    )


class CompileCache:
    """The compiled models of one thread, by :func:`shape_key`.

    Attributes
    ----------
    compilations : int
        Models built (and, for NUTS, compiled) by this cache.
    """

    def __init__(self) -> None:
        self.models: dict[tuple, Any] = {}
        self.compilations = 0

    def get(self, key: tuple, build):
        """``(model, seconds, compiled)``: the cached model of ``key``, or ``build()``'s."""
        if key in self.models:
            return self.models[key], 0.0, False
        start = time.perf_counter()
        model = build()
        seconds = time.perf_counter() - start
        self.models[key] = model
        self.compilations += 1
        return model, seconds, True


_local = threading.local()


def thread_cache() -> CompileCache:
    """The calling thread's :class:`CompileCache`."""
    cache = getattr(_local, "cache", None)
    if cache is None:
        cache = _local.cache = CompileCache()
    return cache


# --- distances -----------------------------------------------------------------------
def distance(w_true: np.ndarray, w_est: np.ndarray) -> np.ndarray:
    """Distance between the directions of the centred weights, in ``[0, 2]``.

    ``|u(w_est) - u(w_true)|_2`` with ``u(w) = c(w) / |c(w)|`` and ``c(w) = w - mean(w)``:
    a constant added to every weight changes no policy, and the scale of ``w`` is
    confounded with the rationality (an optimal expert pushes the Boltzmann posterior's
    scale to the prior's edge, AVRIL's stays near 0), so only the direction is compared.
    0 is the true reward's direction, ``sqrt(2)`` an orthogonal one, 2 the opposite; an
    estimate with ``c(w) = 0`` (every policy optimal) is at ``sqrt(2)``.

    ``w_est`` has shape ``(..., K)``; the result has shape ``(...)``.
    """
    w_est = np.asarray(w_est, dtype=np.float64)
    c_true = w_true - w_true.mean()
    u_true = c_true / np.linalg.norm(c_true)
    c_est = w_est - w_est.mean(axis=-1, keepdims=True)
    norm = np.linalg.norm(c_est, axis=-1, keepdims=True)
    u_est = np.divide(c_est, norm, out=np.zeros_like(c_est), where=norm > 0)
    out = np.linalg.norm(u_est - u_true, axis=-1)
    return np.where(norm[..., 0] > 0, out, np.sqrt(2.0))


def _running_mean(draws: np.ndarray) -> np.ndarray:
    """Running posterior mean over draws (all chains), ``draws`` of shape (C, D, K) ->
    (D, K): entry ``t`` averages draws ``0..t`` of every chain."""
    pooled = draws.mean(axis=0)
    return np.cumsum(pooled, axis=0) / np.arange(1, pooled.shape[0] + 1)[:, None]


# --- fitting -------------------------------------------------------------------------
def _prior(task: Task) -> dict[str, Any]:
    s = task.settings
    return {"beta": s.beta, "prior": s.prior, "prior_scale": s.prior_scale}


def _mcmc_kwargs(task: Task) -> dict[str, Any]:
    s = task.settings
    out = {"draws": s.draws, "tune": s.tune, "chains": s.chains}
    if s.cores is not None:
        out["cores"] = s.cores
    return out


def _build(task: Task, data: TaskData):
    if task.spec.likelihood == "preference":
        return preference_model(data.world, data.data, **_prior(task))
    return boltzmann_model(data.world, data.data, **_prior(task))


def _swap(target, task: Task, data: TaskData):
    if task.spec.likelihood == "preference":
        return swap_data(target, preferences=data.data)
    return swap_data(target, world=data.world, demonstrations=data.data)


def _fit_nuts(task: Task, data: TaskData, cache: CompileCache):
    import nutpie

    def build():
        return compile_nutpie(_build(task, data))

    compiled, seconds, fresh = cache.get(shape_key(task, data), build)
    if not fresh:
        compiled = _swap(compiled, task, data)
    kw = _mcmc_kwargs(task)
    start = time.perf_counter()
    idata = nutpie.sample(
        compiled,
        **kw,
        seed=task.fit_seed,
        progress_bar=False,
        adaptation="low_rank",
        save_warmup=False,
    )
    return idata, seconds, fresh, time.perf_counter() - start


def _fit_model(task: Task, data: TaskData, cache: CompileCache):
    model, seconds, fresh = cache.get(shape_key(task, data), lambda: _build(task, data))
    if not fresh:
        _swap(model, task, data)
    kwargs = dict(task.spec.options)
    if task.spec.is_mcmc:
        kwargs |= _mcmc_kwargs(task)
    start = time.perf_counter()
    result = fit(
        model,
        method=task.spec.method,
        random_seed=task.fit_seed,
        log_likelihood=False,
        **kwargs,
    )
    return result.idata, seconds, fresh, time.perf_counter() - start


def _fit_trajectory(task: Task, data: TaskData, cache: CompileCache):
    kwargs = dict(task.spec.options)
    if task.spec.is_mcmc:
        kwargs |= _mcmc_kwargs(task)
    start = time.perf_counter()
    out = fit_trajectory_birl(
        data.world,
        data.data,
        iterations=task.spec.iterations,
        method=task.spec.method,
        random_seed=task.fit_seed,
        **_prior(task),
        **kwargs,
    )
    cache.compilations += 1  # the trajectory fit compiles its own model per call
    return out, 0.0, True, time.perf_counter() - start


def _trace(task: Task, data: TaskData, fitted) -> np.ndarray:
    """The distance to the true reward per iteration (see :func:`distance`)."""
    if task.spec.likelihood == "trajectory":
        return distance(data.w_true, fitted.history["w"].values)
    w = fitted["posterior"]["w"].values
    if task.spec.method in MCMC:
        return distance(data.w_true, _running_mean(w))
    if "optimization" in fitted.children and "w" in fitted["optimization"].data_vars:
        return distance(data.w_true, fitted["optimization"]["w"].values)
    return distance(data.w_true, w.reshape(-1, w.shape[-1]).mean(axis=0))[None]


def _state_reward(data: TaskData, w: np.ndarray) -> np.ndarray:
    """Mean reward over the available actions of each state, shape (S,)."""
    mdp = data.world.mdp
    r = mdp.features @ w
    mask = mdp.action_mask
    return np.where(mask, r, 0.0).sum(axis=1) / np.maximum(mask.sum(axis=1), 1)


def _diagnostics(task: Task, idata) -> dict[str, float]:
    nan = float("nan")
    out = {"r_hat_max": nan, "ess_bulk_min": nan, "ess_tail_min": nan, "divergences": nan}
    if task.spec.method not in MCMC or task.spec.likelihood == "trajectory":
        return out
    d = diagnose(idata, var_names=["w"])
    out.update(
        r_hat_max=float(d.rhat_max),
        ess_bulk_min=float(d.ess_bulk_min),
        ess_tail_min=float(d.ess_tail_min),
        divergences=float(d.divergences) if d.has_divergence_stat else nan,
    )
    return out


def run_task(task: Task) -> dict[str, Any]:
    """Make the data of ``task``, fit it (reusing this thread's compiled model of its
    shape) and score it.

    Returns
    -------
    dict
        JSON-ready: ``id``, ``coords``, ``status`` (``"ok"`` or ``"failed"``), ``error``
        (``"Type: message"`` or ``""``), ``w_true``, ``w_mean`` (K), ``reward_true``,
        ``reward_mean`` (S), ``distance`` (per iteration), the metrics ``centred_cosine``,
        ``nevd``, ``policy_accuracy``, the diagnostics ``r_hat_max``, ``ess_bulk_min``,
        ``ess_tail_min``, ``divergences`` (NaN where not MCMC), ``compiled``,
        ``compile_seconds``, ``fit_seconds``, ``seconds``, ``n_iterations``,
        ``n_demonstrations``, ``coverage_achieved``, ``worker``.
    """
    start = time.perf_counter()
    clear_cache()
    cache = thread_cache()
    built = cache.compilations
    record: dict[str, Any] = {
        "id": task.id,
        "coords": task.coords,
        "worker": f"{socket.gethostname()}:{os.getpid()}",
    }
    try:
        data = make_data(task)
        if task.spec.likelihood == "trajectory":
            fitted, compile_s, fresh, fit_s = _fit_trajectory(task, data, cache)
            idata = fitted.idata
        elif task.spec.method == "nuts":
            idata, compile_s, fresh, fit_s = _fit_nuts(task, data, cache)
            fitted = idata
        else:
            idata, compile_s, fresh, fit_s = _fit_model(task, data, cache)
            fitted = idata
        w_draws = idata["posterior"]["w"].values
        w_mean = w_draws.reshape(-1, w_draws.shape[-1]).mean(axis=0)
        metrics = posterior_metrics(data.world, data.w_true, idata)
        trace = _trace(task, data, fitted)
        record.update(
            status="ok",
            error="",
            w_true=data.w_true.tolist(),
            w_mean=w_mean.tolist(),
            reward_true=_state_reward(data, data.w_true).tolist(),
            reward_mean=_state_reward(data, w_mean).tolist(),
            distance=trace.tolist(),
            centred_cosine=metrics["cosine"],
            nevd=metrics["nevd"],
            policy_accuracy=metrics["policy_accuracy"],
            **_diagnostics(task, idata),
            compiled=fresh,
            compile_seconds=compile_s,
            fit_seconds=fit_s,
            n_iterations=int(trace.shape[0]),
            n_demonstrations=data.n_demonstrations,
            coverage_achieved=data.coverage_achieved,
        )
    except Exception as exc:  # recorded: the other tasks go on
        logger.warning("task %s %s failed: %s: %s", task.id, task.coords, type(exc).__name__, exc)
        # a model built before the fit failed is cached and counted: say so
        record.update(status="failed", error=f"{type(exc).__name__}: {exc}",
                      compiled=cache.compilations > built)  # fmt: skip
    record["seconds"] = time.perf_counter() - start
    return record
