"""Priors on the reward weights ``w`` and on the rationality ``beta``.

A prior is given by name (``"normal"``, ``"laplace"``, ``"uniform"``) with a scale, or as an
unnamed PyMC distribution (``pm.StudentT.dist(nu=3, sigma=2)``) that the model builder
registers under the variable's name and dims.
"""

from __future__ import annotations

import numpy as np
import pymc as pm
import pytensor.tensor as pt
from pytensor.tensor.variable import TensorVariable

from pm_birl._validation import check_magnitude, check_positive
from pm_birl.errors import ParameterError

__all__ = ["PRIORS", "weight_prior", "rationality"]

#: Named priors of the weights: ``normal`` is ``N(0, scale)``, ``laplace`` is
#: ``Laplace(0, scale)`` (sparse rewards) and ``uniform`` the box ``[-scale, scale]^K`` of
#: Ramachandran & Amir (2007).
PRIORS = ("normal", "laplace", "uniform")


def _is_dist(value) -> bool:
    return (
        isinstance(value, TensorVariable)
        and value.owner is not None
        and hasattr(value.owner.op, "ndim_supp")
    )


def _dims_tuple(dims: str | tuple[str, ...]) -> tuple[str, ...]:
    return (dims,) if isinstance(dims, str) else tuple(dims)


def weight_prior(
    name: str, prior, *, scale: float, n_features: int, dims: str = "feature"
) -> TensorVariable:
    """Create the weight variable ``name`` with ``dims`` in the current model.

    Parameters
    ----------
    name : str
        Variable name (``"w"``).
    prior : str or distribution
        One of :data:`PRIORS`, or an unnamed distribution from ``pm.<Dist>.dist(...)``
        of shape ``(n_features,)`` (one weight per feature).
    scale : float
        Scale of a named prior (sigma, b, or the half-width of the box).
    n_features : int
    dims : str
    """
    if _is_dist(prior):
        if prior.type.ndim != 1 or prior.type.shape[0] not in (None, n_features):
            raise ParameterError(
                f"`prior` must be a distribution of shape ({n_features},), "
                "one weight per feature, "
                f"got shape {prior.type.shape}; use e.g. pm.Normal.dist(0, 1, shape={n_features})"
            )
        # dims as a tuple: PyMC 6.4 stores a bare string as given, and nutpie's
        # compile_pymc_model then fails (IndexError) on such a variable
        return pm.modelcontext(None).register_rv(prior, name, dims=_dims_tuple(dims))
    if not isinstance(prior, str) or prior.lower() not in PRIORS:
        raise ParameterError(
            f"`prior` must be one of {PRIORS} or an unnamed PyMC distribution "
            "(pm.<Dist>.dist(...)), "
            f"got {prior!r}"
        )
    # a NumPy float64, not a Python float: PyTensor turns a Python float that is exact in
    # float32 (1.5, 2.0, ...) into a float32 constant, and the prior's normalising constant
    # (log sigma, log b, log(2 scale)) would then be computed in float32 precision
    scale = np.float64(check_magnitude("prior_scale", check_positive("prior_scale", scale)))
    kind = prior.lower()
    if kind == "normal":
        return pm.Normal(name, mu=0.0, sigma=scale, dims=dims)
    if kind == "laplace":
        return pm.Laplace(name, mu=0.0, b=scale, dims=dims)
    return pm.Uniform(name, lower=-scale, upper=scale, dims=dims)


def _support_is_positive(dist) -> bool:
    """Whether the distribution ``dist`` puts all its mass on ``[0, inf)``.

    PyMC gives a distribution on the positive reals the log transform (Gamma, HalfNormal,
    LogNormal, Exponential, HalfCauchy, HalfStudentT, InverseGamma, Weibull, ...); an
    interval one (Uniform, Truncated) is positive when its constant lower bound is >= 0.
    """
    from pymc.distributions.transforms import _default_transform
    from pymc.logprob.transforms import IntervalTransform, LogTransform
    from pytensor.tensor.exceptions import NotScalarConstantError

    transform = _default_transform(dist.owner.op, dist)
    if isinstance(transform, LogTransform):
        return True
    if isinstance(transform, IntervalTransform):
        lower, _ = transform.args_fn(*dist.owner.inputs)
        if lower is None:
            return False
        try:
            return float(pt.get_underlying_scalar_constant_value(lower)) >= 0.0
        except NotScalarConstantError:
            return False
    return False


def rationality(beta, *, name: str = "beta"):
    """The rationality ``beta``: a fixed positive number, or a prior to register as ``name``.

    ``beta`` may be a float in ``(0, MAX_MAGNITUDE]``, or an unnamed scalar distribution on
    the positive reals, such as ``pm.Gamma.dist(alpha=2, beta=0.5)``,
    ``pm.HalfNormal.dist(5)``, ``pm.LogNormal.dist()``, ``pm.Exponential.dist(1)`` or
    ``pm.Truncated.dist(pm.Normal.dist(5, 2), lower=0)`` (a constant lower bound >= 0).

    Raises
    ------
    ParameterError
        For a fixed ``beta`` that is not a finite number > 0 or exceeds
        :data:`~pm_birl._validation.MAX_MAGNITUDE`, and for a prior that is not scalar or
        whose support is not positive (``pm.Normal.dist()``, ``pm.StudentT.dist(3)``).
    """
    if _is_dist(beta):
        if beta.type.ndim != 0:
            raise ParameterError(
                f"a `beta` prior must be a scalar distribution, got shape ndim {beta.type.ndim}"
            )
        if not _support_is_positive(beta):
            raise ParameterError(
                f"a `beta` prior must be a distribution on the positive reals, got "
                f"{type(beta.owner.op).__name__.removesuffix('RV')} (support not positive); "
                "use e.g. pm.Gamma.dist(2, 0.5), pm.HalfNormal.dist(5), pm.LogNormal.dist() "
                "or pm.Truncated.dist(..., lower=0)"
            )
        return pm.modelcontext(None).register_rv(beta, name)
    value = check_positive("beta", beta)
    check_magnitude("beta", value)
    return pt.constant(value, name=name, dtype="float64")
