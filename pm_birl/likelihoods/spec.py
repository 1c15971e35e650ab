"""What a model builder records about the model it built, for the fitting methods.

PolicyWalk solves the planner in its own compiled loop and AVRIL fits from the
demonstrations alone: both need the world and the data a model was built from, which a
``pm.Model`` does not expose in a usable form. Each builder attaches a :class:`ModelSpec`;
:func:`model_spec` reads it back, or raises a :class:`~pm_birl.errors.ParameterError` that
says how to build a model that has one.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np
import pymc as pm

from pm_birl.errors import ParameterError
from pm_birl.mdp import CompiledMDP

__all__ = ["LIKELIHOOD_KINDS", "ModelSpec", "attach_spec", "model_spec"]

#: Likelihood kinds a spec can name.
LIKELIHOOD_KINDS = ("boltzmann", "trajectory", "preference")

_ATTR = "_pm_birl_spec"


@dataclass(frozen=True, eq=False)
class ModelSpec:
    """The world, prior, rationality and data a pm_birl model was built from.

    Parameters
    ----------
    likelihood : {"boltzmann", "trajectory", "preference"}
    world : CompiledMDP or None
        The compiled world (``None`` where the likelihood needs none).
    weights : str
        Name of the weight variable (``"w"``).
    prior : str or None
        Named prior of the weights (one of :data:`pm_birl.priors.PRIORS`), or ``None``
        where a custom distribution was given.
    prior_scale : float
        Scale of the named prior.
    beta : float or None
        The fixed rationality, or ``None`` where ``beta`` is a free variable ``"beta"``.
    data : Mapping[str, ndarray]
        Likelihood-specific arrays, read-only. ``boltzmann``: ``demo_state``,
        ``demo_action``, ``demo_trajectory`` (each shape ``(N,)``).
    """

    likelihood: str
    world: CompiledMDP | None
    weights: str = "w"
    prior: str | None = "normal"
    prior_scale: float = 1.0
    beta: float | None = None
    data: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.likelihood not in LIKELIHOOD_KINDS:
            raise ParameterError(
                f"`likelihood` must be one of {LIKELIHOOD_KINDS}, got {self.likelihood!r}"
            )
        frozen = {}
        for key, value in self.data.items():
            arr = np.array(value)
            arr.setflags(write=False)
            frozen[key] = arr
        object.__setattr__(self, "data", MappingProxyType(frozen))


def attach_spec(model: pm.Model, spec: ModelSpec) -> pm.Model:
    """Record ``spec`` on ``model`` and return the model."""
    setattr(model, _ATTR, spec)
    return model


def model_spec(model: pm.Model, *, likelihood: str | tuple[str, ...] | None = None) -> ModelSpec:
    """The :class:`ModelSpec` a pm_birl builder attached to ``model``.

    Parameters
    ----------
    model : pm.Model
    likelihood : str or tuple of str, optional
        Kinds the caller accepts; a model of another kind raises.

    Raises
    ------
    ParameterError
        If ``model`` was not built by a pm_birl model builder (or was copied, which drops
        the spec), or its likelihood is not one of ``likelihood``.
    """
    spec = getattr(model, _ATTR, None)
    if not isinstance(spec, ModelSpec):
        raise ParameterError(
            f"`model` ({type(model).__name__}) carries no pm_birl model spec: build it with "
            "pm_birl.boltzmann_model, pm_birl.trajectory_model or pm_birl.preference_model "
            "(copies made with model.copy() or clone_model drop the spec)"
        )
    if likelihood is not None:
        kinds = (likelihood,) if isinstance(likelihood, str) else tuple(likelihood)
        if spec.likelihood not in kinds:
            raise ParameterError(
                f"`model` has the {spec.likelihood!r} likelihood; this needs one of {kinds}"
            )
    return spec
