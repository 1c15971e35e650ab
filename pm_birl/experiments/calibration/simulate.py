"""The simulations of a calibration: their seeds, their design and the model's own simulator.

Simulation ``i`` of a :class:`~pm_birl.experiments.calibration.card.Calibration` draws
every random number from ``numpy.random.SeedSequence(card.seed, spawn_key=(i,))``,
spawned into four streams: the **world** layout, the **simulation** (the design, then
``w`` and the data), the **fit** (``random_seed``) and the **ranks** (ties and the PIT
jitter). Its result depends on nothing else: not on the worker, the order or the other
simulations.

What is simulated, and how
--------------------------
``w`` and the data come from the model itself: a :class:`Simulator` compiles, once per
shape and worker, the forward graph of the pm_birl model -- the prior of ``w`` and the
observed variable's own ``random`` (the ``pm.CustomDist`` of the Boltzmann and trajectory
likelihoods, the ``pm.Bernoulli`` of the preference likelihood) -- into one PyTensor
function, and reseeds its random generators per simulation. Only the **design**, what
the observations are conditioned on, is drawn outside the model, independently of ``w``:

* **boltzmann**: ``n_demos`` states, uniform over the live states; the simulator draws
  each pair's action from ``Categorical(logit_p = beta Q*(s, .; w))``;
* **preference**: ``n_trajectories`` uniformly random rollouts of ``horizon`` steps and
  ``n_pairs`` random pairs of distinct ones; the simulator draws each outcome from
  ``Bernoulli(sigmoid(beta (Phi_j - Phi_i) . w))``, and a pair whose outcome is 0 is stored
  the other way round (the model observes "the second one won");
* **trajectory**: ``n_trajectories`` random rollouts as the candidates; the simulator draws
  which one the expert chose, ``Categorical(beta zeta(xi; w))`` -- the chosen one becomes
  the expert trajectory, the others the generated ones. One expert trajectory per
  simulation: the model shares its generated set ``G`` between expert trajectories, and
  each row observes that its expert trajectory beat the whole of ``G``; a second expert
  choosing among its own ``{xi_e} + G`` picks a member of ``G`` with positive probability,
  and "a generated one won" is no row of this model, so a second choice could not be
  stored exactly. A simulation thus carries at most ``log(n_trajectories)`` nats; the
  shipped card buys its power with many long candidates (docs/calibration.md).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any

import numpy as np
import pymc as pm
import pytensor.tensor as pt
from pymc.pytensorf import compile as compile_pymc
from pymc.pytensorf import reseed_rngs
from pytensor.graph.replace import graph_replace

from pm_birl.data import Demonstrations, rollouts
from pm_birl.data.preferences import Preferences
from pm_birl.experiments.calibration.card import Calibration
from pm_birl.likelihoods import boltzmann_model
from pm_birl.likelihoods.preferences import preference_model
from pm_birl.likelihoods.swap import swap_data
from pm_birl.likelihoods.trajectory import trajectory_counts, trajectory_model
from pm_birl.worlds import GridWorld

__all__ = ["Design", "Simulation", "Simulator", "expand", "observed_name"]

#: Settings that do not change a simulation's record (so a larger N reuses the first ones).
_NOT_IN_ID = ("name", "simulations", "bins")


@dataclasses.dataclass(frozen=True)
class Simulation:
    """Simulation ``index`` of ``card`` (a task of the study engine).

    Attributes
    ----------
    index : int
    card : Calibration
    """

    index: int
    card: Calibration

    @property
    def coords(self) -> dict[str, int]:
        """``{"simulation": index}``."""
        return {"simulation": self.index}

    def description(self) -> dict[str, Any]:
        """Everything that makes this simulation's record, JSON-ready."""
        settings = {
            k: (dict(v) if k == "options" else v)
            for k, v in self.card.settings().items()
            if k not in _NOT_IN_ID
        }
        return {"calibration": settings, "simulation": self.index}

    @property
    def id(self) -> str:
        """A content hash (16 hex digits), the name of the record's file."""
        text = json.dumps(self.description(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def streams(self) -> tuple[np.random.SeedSequence, ...]:
        """The world, simulation, fit and rank streams (see the module notes)."""
        seq = np.random.SeedSequence(self.card.seed, spawn_key=(self.index,))
        return tuple(seq.spawn(4))

    @property
    def fit_seed(self) -> int:
        """The fit's ``random_seed``."""
        return int(self.streams()[2].generate_state(1)[0])


def expand(card: Calibration) -> list[Simulation]:
    """The ``card.simulations`` simulations of ``card``, in order."""
    return [Simulation(i, card) for i in range(card.simulations)]


def observed_name(likelihood: str) -> str:
    """The observed variable of a pm_birl model of ``likelihood``."""
    return {"boltzmann": "actions", "preference": "preferences", "trajectory": "trajectories"}[
        likelihood
    ]


# --- the design ------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Design:
    """What one simulation's observations are conditioned on (drawn independently of ``w``).

    Attributes
    ----------
    world : GridWorld
    states : ndarray of int64, shape (n_demos,)
        Boltzmann: the demonstrated states.
    trajectories : Demonstrations or None
        Preference and trajectory: the rollouts (ids ``0..n-1``).
    pairs : ndarray of int64, shape (n_pairs, 2)
        Preference: the compared trajectories (before the outcome orders them).
    """

    world: GridWorld
    states: np.ndarray | None = None
    trajectories: Demonstrations | None = None
    pairs: np.ndarray | None = None


def world_of(card: Calibration, layout: int, *, discount: float | None = None) -> GridWorld:
    """The grid world of a simulation (``discount``: another discount, same layout)."""
    d = card.discount if discount is None else discount
    return GridWorld(card.size, card.n_features, card.slip, d, seed=layout)


def layout_of(sim: Simulation) -> int:
    """The world layout seed of ``sim``."""
    return int(sim.streams()[0].generate_state(1)[0])


def design(sim: Simulation) -> tuple[Design, np.random.Generator]:
    """The design of ``sim`` and the rest of its simulation stream (for the simulator)."""
    card = sim.card
    world = world_of(card, layout_of(sim))
    rng = np.random.default_rng(sim.streams()[1])
    mdp = world.mdp
    if card.likelihood == "boltzmann":
        live = np.flatnonzero(~mdp.terminal & mdp.action_mask.any(axis=1))
        states = rng.choice(live, size=card.n_demos, replace=True).astype(np.int64)
        return Design(world, states=states), rng
    trajs = rollouts(
        world, np.zeros(card.n_features), n_trajectories=card.n_trajectories,
        horizon=card.horizon, epsilon=1.0, rng=rng,
    )  # fmt: skip
    if card.likelihood == "trajectory":
        return Design(world, trajectories=trajs), rng
    n = card.n_trajectories
    first = rng.integers(0, n, size=card.n_pairs)
    second = (first + rng.integers(1, n, size=card.n_pairs)) % n
    return Design(world, trajectories=trajs, pairs=np.stack([first, second], 1)), rng


def _first_actions(mdp, states: np.ndarray) -> np.ndarray:
    return np.argmax(mdp.action_mask[states], axis=1).astype(np.int64)


def _split(trajs: Demonstrations, chosen: int) -> tuple[Demonstrations, Demonstrations]:
    """The trajectory ``chosen`` as the expert's and the others as the generated ones."""
    ids = trajs.trajectory_ids
    keep = trajs.trajectory == ids[chosen]

    def sub(mask):
        return Demonstrations(
            trajs.states[mask], trajs.actions[mask], trajectory=trajs.trajectory[mask]
        )

    return sub(keep), sub(~keep)


def put_data(target, card: Calibration, world, data, *, n: int | None = None):
    """Swap a simulation's world and data into a model or a nutpie compiled model.

    ``data`` is :class:`~pm_birl.Demonstrations` (boltzmann), :class:`~pm_birl.Preferences`
    (preference) or ``(expert, generated)`` (trajectory); ``n`` keeps only the first ``n``
    pairs (the ``"drop_half"`` fit). Returns the target (a new one for a compiled model).
    """
    if card.likelihood == "boltzmann":
        if n is not None:
            data = Demonstrations(
                data.states[:n], data.actions[:n], trajectory=data.trajectory[:n]
            )
        return swap_data(target, world=world, demonstrations=data)
    if card.likelihood == "preference":
        if n is not None:
            data = Preferences(world, list(data.trajectories), data.pairs[:n])
        return swap_data(target, preferences=data)
    expert, generated = data
    ce = trajectory_counts(world, expert)[0]
    cg = trajectory_counts(world, generated)[0]
    target = swap_data(target, world=world)
    if isinstance(target, pm.Model):
        pm.set_data({"expert_counts": ce, "generated_counts": cg}, model=target)
        return target
    return target.with_data(expert_counts=ce, generated_counts=cg)


def build_model(card: Calibration, world, data, *, beta: float | None = None) -> pm.Model:
    """The pm_birl model of ``card``'s likelihood on ``world`` and ``data`` (see
    :func:`put_data`), with ``beta`` (default the card's)."""
    kw = {"beta": card.beta if beta is None else beta, "prior": card.prior,
          "prior_scale": card.prior_scale}  # fmt: skip
    if card.likelihood == "boltzmann":
        return boltzmann_model(world, data, **kw)
    if card.likelihood == "preference":
        return preference_model(world, data, **kw)
    return trajectory_model(world, *data, **kw)


def placeholder(card: Calibration, d: Design):
    """Data of the design's shape with arbitrary outcomes (for building and simulating)."""
    mdp = d.world.mdp
    if card.likelihood == "boltzmann":
        return Demonstrations(d.states, _first_actions(mdp, d.states))
    if card.likelihood == "preference":
        return Preferences(d.world, d.trajectories, d.pairs)
    return _split(d.trajectories, 0)


class Simulator:
    """The model's own forward simulator and log-likelihood, compiled once for a shape.

    Parameters
    ----------
    card : Calibration
    model : pm.Model
        The simulating model (:func:`build_model` with the card's ``beta``), which this
        object owns: its data are swapped for every simulation.

    Attributes
    ----------
    model : pm.Model
    """

    def __init__(self, card: Calibration, model: pm.Model) -> None:
        self.card = card
        self.model = model
        obs = model[observed_name(card.likelihood)]
        w = model["w"]
        forward, updates = compile_pymc(
            [], [w, obs], random_seed=False, return_updates=True, on_unused_input="ignore"
        )
        self._forward = forward
        self._rngs = list(updates)
        w_in = pt.vector("w_in", dtype=w.dtype)
        value = model.rvs_to_values[obs]
        logp = pt.sum(pm.logp(obs, value))
        logp = graph_replace(logp, {w: w_in}, strict=False)
        self._loglik = compile_pymc([w_in], logp, random_seed=False)

    def simulate(self, sim: Simulation) -> tuple[Design, np.ndarray, Any]:
        """The design, the true ``w`` (shape (K,)) and the data of ``sim``; the model then
        holds the simulated data (for :meth:`log_likelihood`)."""
        card = self.card
        d, rng = design(sim)
        put_data(self.model, card, d.world, placeholder(card, d))
        reseed_rngs(self._rngs, rng.integers(2**63))
        w, y = self._forward()
        w = np.array(w, dtype=np.float64)
        y = np.asarray(y)
        if card.likelihood == "boltzmann":
            data = Demonstrations(d.states, y.astype(np.int64))
        elif card.likelihood == "preference":
            pairs = np.where(y[:, None] == 1, d.pairs, d.pairs[:, ::-1])
            data = Preferences(d.world, d.trajectories, pairs)
        else:
            data = _split(d.trajectories, int(y[0]))
        put_data(self.model, card, d.world, data)
        w.setflags(write=False)
        return d, w, data

    def log_likelihood(self, w: np.ndarray) -> np.ndarray:
        """The log-likelihood of the model's current data at each row of ``w`` ((L, K) ->
        (L,)), by the simulating model."""
        w = np.atleast_2d(np.asarray(w, dtype=np.float64))
        return np.array([float(self._loglik(row)) for row in w])
