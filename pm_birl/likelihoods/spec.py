"""What the fitting methods read from a pm_birl model, derived from the model itself.

PolicyWalk solves the planner in its own compiled loop and AVRIL fits from the
demonstrations alone: both need the world and the data a model was built from.
:func:`model_spec` reads them from the model's own variables, so a spec follows the model
through ``pm.set_data``, ``pm.do``, ``pm.observe``, ``model.copy()`` and
``pymc.model.fgraph.clone_model``:

* the data arrays are the current values of the model's ``pm.Data`` (``demo_state``, ...);
* the world is rebuilt from the world's ``pm.Data`` (``features``, ``transition_*``,
  ``action_mask``, ``terminal``) whenever they differ from the world the model was built on;
* ``beta`` is ``None`` while ``"beta"`` is a free variable, and the given value after
  ``pm.do(model, {"beta": value})`` or ``pm.observe(model, {"beta": value})``;
* the prior is ``None`` once ``w`` (or ``w_raw``) is no longer a free variable.

What the graph cannot say (the likelihood kind, the prior's name and scale, a fixed
``beta``, the world's discount and start states) is recorded by :func:`record_spec` on the
``tag`` of the model's ``pm.Data`` variables, which PyMC copies with the data whenever it
clones a model (``pymc.model.fgraph.deepcopy_shared_variable``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np
import pymc as pm
from pytensor.compile.sharedvalue import SharedVariable
from pytensor.graph.basic import Constant

from pm_birl.errors import ParameterError
from pm_birl.mdp import CompiledMDP
from pm_birl.priors import _is_dist

__all__ = ["LIKELIHOOD_KINDS", "ModelSpec", "model_spec", "record_spec"]

#: Likelihood kinds a spec can name.
LIKELIHOOD_KINDS = ("boltzmann", "trajectory", "preference")

#: The ``pm.Data`` each likelihood's spec reads into :attr:`ModelSpec.data`.
DATA_NAMES = {
    "boltzmann": ("demo_state", "demo_action", "demo_trajectory"),
    "trajectory": ("expert_counts", "generated_counts"),
    "preference": ("phi_worse", "phi_better"),
}

#: ``pm.Data`` name of each world array (:func:`~pm_birl.likelihoods.world_data`).
WORLD_DATA = {
    "features": "features",
    "indptr": "transition_indptr",
    "indices": "transition_indices",
    "probs": "transition_probs",
    "action_mask": "action_mask",
    "terminal": "terminal",
}

_TAG = "pm_birl_spec"


def _check_kind(likelihood) -> None:
    if likelihood not in LIKELIHOOD_KINDS:
        raise ParameterError(f"`likelihood` must be one of {LIKELIHOOD_KINDS}, got {likelihood!r}")


@dataclass(frozen=True, eq=False)
class ModelSpec:
    """The world, prior, rationality and data of a pm_birl model, as :func:`model_spec` reads them.

    A snapshot: read it again after changing the model (``pm.set_data``, ``pm.do``).

    Parameters
    ----------
    likelihood : {"boltzmann", "trajectory", "preference"}
    world : CompiledMDP or None
        The compiled world (``None`` where the likelihood needs none).
    weights : str
        Name of the weight variable (``"w"``).
    prior : str or None
        Named prior of the weights (one of :data:`pm_birl.priors.PRIORS`), or ``None``
        where a custom distribution was given or ``w`` is not a free variable.
    prior_scale : float
        Scale of the named prior.
    beta : float or None
        The fixed rationality, or ``None`` where ``beta`` is a free variable ``"beta"``.
    data : Mapping[str, ndarray]
        Likelihood-specific arrays, read-only copies. ``boltzmann``: ``demo_state``,
        ``demo_action``, ``demo_trajectory`` (each shape ``(N,)``); ``trajectory``:
        ``expert_counts`` ``(n, S, A)`` and ``generated_counts`` ``(k, S, A)``;
        ``preference``: ``phi_worse`` and ``phi_better`` ``(P, K)``.
    """

    likelihood: str
    world: CompiledMDP | None
    weights: str = "w"
    prior: str | None = "normal"
    prior_scale: float = 1.0
    beta: float | None = None
    data: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _check_kind(self.likelihood)
        frozen = {}
        for key, value in self.data.items():
            arr = np.array(value)
            arr.setflags(write=False)
            frozen[key] = arr
        object.__setattr__(self, "data", MappingProxyType(frozen))


@dataclass(frozen=True)
class _Record:
    """What :func:`record_spec` keeps on the ``pm.Data`` tags: what the graph cannot say."""

    likelihood: str
    world: CompiledMDP | None
    weights: str
    prior_on: str
    prior: str | None
    prior_scale: float
    beta: float | None


def record_spec(
    model: pm.Model,
    *,
    likelihood: str,
    world: CompiledMDP | None,
    prior,
    prior_scale: float,
    beta,
    weights: str = "w",
    prior_on: str | None = None,
) -> pm.Model:
    """Record on ``model`` what :func:`model_spec` cannot derive from its graph.

    Parameters
    ----------
    model : pm.Model
        A model with at least one ``pm.Data`` (the record lives on their ``tag``).
    likelihood : {"boltzmann", "trajectory", "preference"}
    world : CompiledMDP or None
        The world the model was built on.
    prior : str or distribution
        The ``prior`` argument of the builder; a distribution is recorded as ``None``.
    prior_scale : float
    beta : float or distribution
        The ``beta`` argument of the builder; a distribution is recorded as ``None``.
    weights : str
        Name of the weight variable.
    prior_on : str, optional
        Name of the free variable that has the prior (``weights`` by default; ``"w_raw"``
        where ``w`` is its normalised deterministic).

    Returns
    -------
    pm.Model
        ``model`` itself.

    Raises
    ------
    ParameterError
        For an unknown ``likelihood`` or a model without ``pm.Data``.
    """
    _check_kind(likelihood)
    if not model.data_vars:
        raise ParameterError("`model` has no pm.Data to record a pm_birl spec on")
    record = _Record(
        likelihood=likelihood,
        world=world,
        weights=weights,
        prior_on=weights if prior_on is None else prior_on,
        prior=None if _is_dist(prior) else str(prior).lower(),
        prior_scale=float(prior_scale),
        beta=None if _is_dist(beta) else float(beta),
    )
    for var in model.data_vars:
        setattr(var.tag, _TAG, record)
    return model


def model_spec(model: pm.Model, *, likelihood: str | tuple[str, ...] | None = None) -> ModelSpec:
    """The :class:`ModelSpec` of a model built by a pm_birl model builder.

    Parameters
    ----------
    model : pm.Model
    likelihood : str or tuple of str, optional
        Kinds the caller accepts; a model of another kind raises.

    Raises
    ------
    ParameterError
        If ``model`` was not built by a pm_birl model builder (or derives from none), or
        its likelihood is not one of ``likelihood``.
    """
    record = next(
        (r for v in model.data_vars if isinstance(r := getattr(v.tag, _TAG, None), _Record)),
        None,
    )
    if record is None:
        raise ParameterError(
            f"`model` ({type(model).__name__}) carries no pm_birl model spec: build it with "
            "pm_birl.boltzmann_model, pm_birl.trajectory_model or pm_birl.preference_model"
        )
    if likelihood is not None:
        kinds = (likelihood,) if isinstance(likelihood, str) else tuple(likelihood)
        if record.likelihood not in kinds:
            raise ParameterError(
                f"`model` has the {record.likelihood!r} likelihood; this needs one of {kinds}"
            )
    free = {rv.name for rv in model.free_RVs}
    data = {}
    for name in DATA_NAMES[record.likelihood]:
        value = _value(model, name)
        if value is not None:
            data[name] = value
    return ModelSpec(
        likelihood=record.likelihood,
        world=_world(model, record.world),
        weights=record.weights,
        prior=record.prior if record.prior_on in free else None,
        prior_scale=record.prior_scale,
        beta=_beta(model, record.beta, free),
        data=data,
    )


def _value(model: pm.Model, name: str) -> np.ndarray | None:
    """Current value of the data, constant or observed variable ``name`` of ``model``.

    ``None`` where ``name`` is not a variable of ``model`` or has no fixed value (a free
    variable, a deterministic).
    """
    var = model.named_vars.get(name)
    if var is not None and var in model.observed_RVs:
        var = model.rvs_to_values[var]  # pm.observe(model, {name: value})
    if isinstance(var, SharedVariable):
        return var.get_value(borrow=True)
    if isinstance(var, Constant):
        return var.data
    return None


def _beta(model: pm.Model, fixed: float | None, free: set[str]) -> float | None:
    if "beta" in free:
        return None
    value = _value(model, "beta")  # after pm.do or pm.observe of "beta"
    if value is not None and np.ndim(value) == 0:
        return float(value)
    return fixed


def _world(model: pm.Model, mdp: CompiledMDP | None) -> CompiledMDP | None:
    """The recorded world, or one rebuilt from the world data where they differ."""
    if mdp is None:
        return None
    values = {key: _value(model, name) for key, name in WORLD_DATA.items()}
    if any(v is None for v in values.values()):
        return mdp  # a likelihood without world data (preferences)
    if all(np.array_equal(values[key], getattr(mdp, key)) for key in values):
        return mdp
    S, _, K = np.shape(values["features"])
    names = model.coords.get("feature")
    return CompiledMDP(
        **values,
        discount=mdp.discount,
        feature_names=None if names is None or len(names) != K else [str(n) for n in names],
        start_states=mdp.start_states if S == mdp.n_states else None,
    )
