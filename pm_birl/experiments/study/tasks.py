"""The tasks of a study, their seeds and their data.

:func:`expand` turns a :class:`~pm_birl.experiments.study.card.Study` into its
:class:`Task` list: the product of the axes' values times the replicates, in card order
(``replicate`` fastest). Each task knows its settings, its method and three seeds.

Seeds
-----
Every random stream comes from ``numpy.random.SeedSequence(study.seed, spawn_key=(replicate,
h))``, where ``h`` is a stable hash (CRC-32 of the sorted JSON) of the settings that make
the thing drawn, and of nothing else:

* the **world** (the grid's cell layout) and the **true reward** ``w ~ N(0, I)``: the world
  settings ``size, n_features, slip, discount``;
* the **data**: the world settings and the data settings (``design, coverage,
  n_trajectories, horizon, expert_beta``; for preferences also ``preferences,
  rollout_betas, n_pairs``);
* the **fit** (``random_seed``): everything, the method included.

So within a replicate every method sees the same world and true reward, and every method
of one data kind the same data, whatever the other axes are; a task's results do not
depend on which other tasks run, on their order or on the worker that runs it.

Data by method kind (how each method sees ``coverage``)
------------------------------------------------------
* **Boltzmann methods** (BIRL, PolicyWalk, MAP, ADVI, AVRIL) and the **trajectory-sample
  fit** share the expert's demonstrations. Design ``"pairs"``: ``coverage`` of the
  non-terminal states, each with one isolated expert action (:func:`pm_birl.demonstrate`;
  the trajectory fit takes each pair as a one-step trajectory). Design ``"trajectories"``:
  expert trajectories of ``horizon`` steps from the world's start states, drawn until
  their demonstrated states cover ``coverage`` of the non-terminal states (or
  ``n_trajectories`` of them).
* **Preference methods** (B-REX) see coverage through the trajectories they rank: rollouts
  of ``horizon`` steps, of the mixed rationalities ``rollout_betas`` (``"ranked"``) or of
  the uniform random policy (``"random"``), drawn until their states cover ``coverage``
  of the non-terminal states (at least four rollouts; or ``n_trajectories`` of them), then
  every strictly ordered pair by true return (or ``n_pairs`` of them).

Coverage by trajectories stops at :data:`MAX_TRAJECTORIES_PER_STATE` trajectories per
state; the coverage reached is recorded (``coverage_achieved``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import zlib
from typing import Any

import numpy as np

from pm_birl.data import Demonstrations, demonstrate, rank_by_return, rollouts
from pm_birl.data.preferences import Preferences
from pm_birl.experiments.study.card import MethodSpec, Study, TaskSettings
from pm_birl.worlds import GridWorld

__all__ = [
    "MAX_TRAJECTORIES_PER_STATE",
    "Task",
    "TaskData",
    "expand",
    "make_data",
    "task_seed",
]

logger = logging.getLogger(__name__)

#: Trajectories drawn per state at most while covering a fraction of the states.
MAX_TRAJECTORIES_PER_STATE = 20
#: Rollouts ranked at least (6 preference pairs), however few cover the states.
_LEAST_RANKED = 4

_WORLD_KEYS = ("size", "n_features", "slip", "discount")
_DEMO_KEYS = _WORLD_KEYS + ("design", "coverage", "n_trajectories", "horizon", "expert_beta")
_PREF_KEYS = _WORLD_KEYS + (
    "coverage", "n_trajectories", "horizon", "preferences", "rollout_betas", "n_pairs",
)  # fmt: skip


def _stable_hash(value: Any) -> int:
    text = json.dumps(value, sort_keys=True, default=list)
    return zlib.crc32(text.encode())


def task_seed(study_seed: int, replicate: int, key: dict[str, Any]) -> np.random.SeedSequence:
    """The seed sequence of what ``key`` (settings by name) makes in ``replicate``."""
    return np.random.SeedSequence(study_seed, spawn_key=(replicate, _stable_hash(key)))


@dataclasses.dataclass(frozen=True)
class Task:
    """One fit of a study.

    Attributes
    ----------
    index : tuple of int
        Position along each axis of the study (``replicate`` last).
    coords : dict
        The axis values of this task by axis name (``replicate`` included).
    settings : TaskSettings
        Every setting, the method's overrides included.
    label : str
        The method's label (the ``method`` axis value).
    spec : MethodSpec
        The likelihood, fitting method and options.
    replicate : int
    study_seed : int
    """

    index: tuple[int, ...]
    coords: dict[str, Any]
    settings: TaskSettings
    label: str
    spec: MethodSpec
    replicate: int
    study_seed: int

    def _key(self, names) -> dict[str, Any]:
        return {n: getattr(self.settings, n) for n in names}

    @property
    def world_seed(self) -> np.random.SeedSequence:
        """The stream of the world layout and the true reward."""
        return task_seed(self.study_seed, self.replicate, {"world": self._key(_WORLD_KEYS)})

    @property
    def data_seed(self) -> np.random.SeedSequence:
        """The stream of the data (shared by every method of one data kind)."""
        if self.spec.likelihood == "preference":
            key = {"preferences": self._key(_PREF_KEYS)}
        else:
            key = {"demonstrations": self._key(_DEMO_KEYS)}
        return task_seed(self.study_seed, self.replicate, key)

    @property
    def fit_seed(self) -> int:
        """The fit's ``random_seed``."""
        seq = task_seed(self.study_seed, self.replicate, {"fit": self.description()})
        return int(seq.generate_state(1)[0])

    def description(self) -> dict[str, Any]:
        """Everything that makes this task's result, JSON-ready."""
        return {
            "settings": {k: list(v) if isinstance(v, tuple) else v
                         for k, v in self.settings.settings().items()},
            "label": self.label,
            "method": {k: (dict(v) if k == "options" else v)
                       for k, v in self.spec.settings().items()},
            "replicate": self.replicate,
            "study_seed": self.study_seed,
        }  # fmt: skip

    @property
    def id(self) -> str:
        """A stable name of this task's content (16 hex digits): the name of its result
        file, so a rerun of a changed study reuses exactly the tasks that did not change."""
        text = json.dumps(self.description(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def expand(study: Study) -> list[Task]:
    """The tasks of ``study``, in card order with ``replicate`` fastest."""
    names = [n for n, _ in study.axes]
    values = [v for _, v in study.axes]
    specs = study.method_specs
    tasks = []
    for combo in study.configurations():
        settings = study.task_settings(combo)
        pos = tuple(values[i].index(combo[n]) for i, n in enumerate(names))
        for r in range(study.replicates):
            tasks.append(
                Task(
                    index=pos + (r,),
                    coords=combo | {"replicate": r},
                    settings=settings,
                    label=combo["method"],
                    spec=specs[combo["method"]],
                    replicate=r,
                    study_seed=study.seed,
                )
            )
    return tasks


# --- data ----------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class TaskData:
    """The world, true reward and data of one task.

    Attributes
    ----------
    world : GridWorld
    w_true : ndarray, shape (K,)
    data : Demonstrations or Preferences
    coverage_achieved : float
        Fraction of the non-terminal states the data visit (pairs: carry an action).
    """

    world: GridWorld
    w_true: np.ndarray
    data: Demonstrations | Preferences
    coverage_achieved: float

    @property
    def n_demonstrations(self) -> int:
        """Demonstrated pairs, or preference pairs."""
        return len(self.data)


def _covered(mdp, states: np.ndarray) -> float:
    live = ~mdp.terminal
    seen = np.zeros(mdp.n_states, dtype=bool)
    seen[states] = True
    return float(np.count_nonzero(seen & live) / np.count_nonzero(live))


def _until_covered(
    draw, mdp, settings: TaskSettings, *, least: int
) -> tuple[Demonstrations, float]:
    """Trajectories from ``draw(n) -> Demonstrations`` (ids ``0..n-1``), the first ``n``
    of them whose states cover ``settings.coverage`` of the live states (``n >= least``),
    or ``settings.n_trajectories`` of them."""
    if settings.n_trajectories is not None:
        demos = draw(settings.n_trajectories)
        return demos, _covered(mdp, demos.states)
    live = int(np.count_nonzero(~mdp.terminal))
    target = int(np.ceil(settings.coverage * live - 1e-9))
    cap = MAX_TRAJECTORIES_PER_STATE * mdp.n_states
    n = max(least, int(np.ceil(target / settings.horizon)))
    while True:
        demos = draw(n)
        seen = np.zeros(mdp.n_states, dtype=bool)
        count, first = 0, None
        ids = demos.trajectory_ids
        for i, steps in enumerate(demos.split()):
            states = steps[:, 0]
            count += np.unique(states[~seen[states] & ~mdp.terminal[states]]).size
            seen[states] = True
            if count >= target and i + 1 >= least:
                first = i + 1
                break
        if first is not None or n >= cap:
            break
        n = min(cap, 2 * n)
    if first is None:
        first = len(ids)
        logger.warning(
            "coverage %.2f not reached with %d trajectories of %d steps (reached %.2f)",
            settings.coverage, n, settings.horizon, count / live,
        )  # fmt: skip
    keep = demos.trajectory <= ids[first - 1]
    out = Demonstrations(
        demos.states[keep], demos.actions[keep], trajectory=demos.trajectory[keep]
    )
    return out, _covered(mdp, out.states)


def make_data(task: Task) -> TaskData:
    """The world, true reward and data of ``task`` (see the module notes)."""
    s = task.settings
    w_stream = task.world_seed
    layout = int(w_stream.generate_state(1)[0])
    world = GridWorld(s.size, s.n_features, s.slip, s.discount, seed=layout)
    w_true = np.random.default_rng(w_stream.spawn(1)[0]).standard_normal(s.n_features)
    w_true.setflags(write=False)
    mdp = world.mdp
    rng = np.random.default_rng(task.data_seed)
    if task.spec.likelihood == "preference":
        if s.preferences == "ranked":
            act = {"beta": list(s.rollout_betas)}
        else:
            act = {"epsilon": 1.0}

        def draw(n):
            return rollouts(world, w_true, n_trajectories=n, horizon=s.horizon, rng=rng, **act)

        trajectories, covered = _until_covered(draw, mdp, s, least=_LEAST_RANKED)
        data = rank_by_return(trajectories, w_true, world, n_pairs=s.n_pairs, rng=rng)
        return TaskData(world, w_true, data, covered)
    if s.design == "pairs":
        demos = demonstrate(world, w_true, coverage=s.coverage, beta=s.expert_beta, rng=rng)
        return TaskData(world, w_true, demos, _covered(mdp, demos.states))

    def draw(n):
        return demonstrate(
            world, w_true, n_trajectories=n, horizon=s.horizon, beta=s.expert_beta, rng=rng
        )

    demos, covered = _until_covered(draw, mdp, s, least=1)
    return TaskData(world, w_true, demos, covered)
