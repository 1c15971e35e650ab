"""Convergence diagnostics of a posterior sample, summarised into one pass/fail verdict.

:func:`diagnose` takes the :class:`xarray.DataTree` that :func:`pymc.sample` returns
(PyMC 6: groups ``posterior``, ``sample_stats``, ...), or a :class:`~pm_birl.FitResult`
(fresh or loaded), and reduces the ArviZ 1.x
diagnostics (:func:`arviz_stats.rhat`, :func:`arviz_stats.ess`) over every element of the
chosen variables to the worst values, the number of divergent transitions and the
verdict ``ok``.

The verdict is a tri-state: ``ok`` is True (passed), False (failed) or None (not
applicable). Convergence diagnostics describe Markov chains; a point estimate (MAP) or
independent draws from a fitted approximation (ADVI, AVRIL) have none, and
:func:`diagnose` says so, with the reason in ``Diagnosis.reason``, instead of reporting a
failure (:data:`NOT_APPLICABLE` lists why, per method).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import MISSING, dataclass, field, fields
from typing import Any

import arviz_stats as azs
import numpy as np
import xarray as xr

from pm_birl._validation import check_positive, check_real
from pm_birl.errors import ParameterError

__all__ = ["NOT_APPLICABLE", "Diagnosis", "diagnose", "TAIL_PROB"]

#: Quantiles of the tail ESS: ``min(ESS(q_0.05), ESS(q_0.95))`` (Vehtari et al., 2021).
#: ArviZ 1.3's default for ``method="tail"`` is ``rcParams["stats.ci_prob"]`` (0.89,
#: i.e. the 5.5% and 94.5% quantiles), so it is passed explicitly.
TAIL_PROB = (0.05, 0.95)

_SAMPLE_DIMS = ("chain", "draw")

#: Why convergence diagnostics do not apply to a method's result, by the method that
#: :func:`pm_birl.fit` records in ``posterior.attrs["method"]``; a posterior flagged
#: ``attrs["point_estimate"] = True`` of another method gets the ``"map"`` reason.
NOT_APPLICABLE = {
    "map": (
        "a point estimate (one optimum, not draws from the posterior): R-hat, ESS and "
        "divergences describe Markov chains"
    ),
    "advi": (
        "independent draws from a fitted variational approximation: R-hat and ESS would "
        "only describe those draws, not how well q fits the posterior (check the loss "
        "trace)"
    ),
    "avril": (
        "independent draws from AVRIL's fitted variational approximation: R-hat and ESS "
        "would only describe those draws, not how well q fits the posterior (check "
        "idata['optimization']['loss'])"
    ),
}

#: How the divergences row reads when ``sample_stats`` has no ``diverging``.
_NO_DIVERGENCE_STAT = {
    "policy_walk": "PolicyWalk is a Metropolis walk: no divergent transitions to count",
}


@dataclass(frozen=True, repr=False)
class Diagnosis:
    """Worst-case convergence diagnostics of a posterior sample; see :func:`diagnose`.

    Attributes
    ----------
    rhat_max : float
        Largest rank-normalised split R-hat over all elements of the variables; NaN when
        it is undefined for some element (ArviZ needs at least 2 chains of 4 draws).
    ess_bulk_min : float
        Smallest bulk effective sample size.
    ess_tail_min : float
        Smallest tail effective sample size (quantiles :data:`TAIL_PROB`).
    divergences : int
        Divergent transitions, summed over chains (``sample_stats["diverging"]``); 0
        when that statistic is absent, see ``has_divergence_stat``.
    n_chains : int
        Number of chains.
    n_draws : int
        Draws per chain.
    ok : bool or None
        The verdict, a tri-state. True: ``rhat_max < rhat_threshold`` and both ESS
        ``>= ess_threshold`` and no divergences. False: some check failed (also when a
        diagnostic is NaN). None: **not applicable**, because the result has no Markov
        chains to diagnose (a MAP point estimate, ADVI or AVRIL draws; see ``reason``);
        the diagnostics are then NaN and ``failures`` is empty. ``if d.ok:`` therefore
        holds only for a passed check; test ``d.applicable`` or ``d.verdict`` to tell a
        failure from a result without a diagnosis.
    has_divergence_stat : bool
        Whether ``sample_stats["diverging"]`` exists (False for example for PolicyWalk or
        other Metropolis samplers, whose ``divergences`` is then reported as 0).
    rhat_threshold : float
        The ``rhat_max`` argument of :func:`diagnose`.
    ess_threshold : float
        The ``ess_min`` argument of :func:`diagnose`.
    var_names : tuple of str
        Variables that were diagnosed.
    rhat_worst, ess_bulk_worst, ess_tail_worst : str or None
        Element where each extreme occurs, e.g. ``"w[goal]"``; None when undefined.
    n_constant : int
        Elements whose draws are all equal (for example a Deterministic fixed at 0);
        their R-hat and ESS are meaningless and they are left out of every extreme.
    method : str or None
        The fitting method the posterior records (``posterior.attrs["method"]``, set by
        :func:`pm_birl.fit`; ``"policy_walk"`` also from PolicyWalk's own stats); None for
        a plain :func:`pymc.sample` result. Not compared by ``==`` (a diagnosis saved by
        pm_birl 0.1 has none, and equals the one of the same draws today).
    reason : str or None
        Why the diagnostics do not apply (when ``ok`` is None); None otherwise.
    """

    rhat_max: float
    ess_bulk_min: float
    ess_tail_min: float
    divergences: int
    n_chains: int
    n_draws: int
    ok: bool | None
    has_divergence_stat: bool = True
    rhat_threshold: float = 1.01
    ess_threshold: float = 400.0
    var_names: tuple[str, ...] = ()
    rhat_worst: str | None = None
    ess_bulk_worst: str | None = None
    ess_tail_worst: str | None = None
    n_constant: int = 0
    method: str | None = field(default=None, compare=False)
    reason: str | None = None

    @property
    def applicable(self) -> bool:
        """Whether convergence diagnostics apply to the result (``ok`` is not None)."""
        return self.ok is not None

    @property
    def verdict(self) -> str:
        """``"ok"``, ``"failed"`` or ``"not applicable"``."""
        if self.ok is None:
            return "not applicable"
        return "ok" if self.ok else "failed"

    @property
    def failures(self) -> tuple[str, ...]:
        """One line per failed check; empty when ``ok`` or not applicable."""
        if self.ok is None:
            return ()
        out = []
        if not self.rhat_max < self.rhat_threshold:
            out.append(f"R-hat max {_fmt(self.rhat_max)} is not < {self.rhat_threshold:g}")
        if not self.ess_bulk_min >= self.ess_threshold:
            out.append(f"bulk ESS min {_fmt(self.ess_bulk_min)} is < {self.ess_threshold:g}")
        if not self.ess_tail_min >= self.ess_threshold:
            out.append(f"tail ESS min {_fmt(self.ess_tail_min)} is < {self.ess_threshold:g}")
        if self.divergences > 0:
            out.append(f"{self.divergences} divergent transitions")
        return tuple(out)

    def to_dict(self) -> dict[str, Any]:
        """The fields as JSON-ready Python scalars (NaN becomes None), plus ``failures``."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple):
                v = list(v)
            elif isinstance(v, float) and math.isnan(v):
                v = None
            out[f.name] = v
        out["failures"] = list(self.failures)
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Diagnosis:
        """The diagnosis that :meth:`to_dict` wrote (None back to NaN, lists to tuples).

        Parameters
        ----------
        d : mapping
            The output of :meth:`to_dict`, e.g. read back from JSON; ``failures`` is
            recomputed, not read.

        Returns
        -------
        Diagnosis

        Raises
        ------
        ParameterError
            If ``d`` is not a mapping, lacks a required field or has an unknown one.
        """
        if not isinstance(d, Mapping):
            raise ParameterError(f"`d` must be a mapping, got {type(d).__name__}")
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(d) - set(known) - {"failures"})
        if unknown:
            raise ParameterError(f"`d` has unknown Diagnosis fields {unknown}")
        required = [n for n, f in known.items() if f.default is MISSING]
        missing = [n for n in required if n not in d]
        if missing:
            raise ParameterError(f"`d` lacks the Diagnosis fields {missing}")
        kwargs: dict[str, Any] = {}
        for name, value in d.items():
            if name == "failures":
                continue
            if name in _FLOAT_FIELDS:
                value = math.nan if value is None else float(value)
            elif name == "var_names":
                value = tuple(str(v) for v in value)
            elif name in ("divergences", "n_chains", "n_draws", "n_constant"):
                value = int(value)
            elif name == "ok":
                value = None if value is None else bool(value)
            elif name == "has_divergence_stat":
                value = bool(value)
            elif name in ("method", "reason", "rhat_worst", "ess_bulk_worst", "ess_tail_worst"):
                value = None if value is None else str(value)
            kwargs[name] = value
        return cls(**kwargs)

    def __repr__(self) -> str:
        def row(label, value, worst, passed, rule):
            where = f"  at {worst}" if worst else ""
            mark = "ok  " if passed else "FAIL"
            return f"  {mark} {label:<13} {value:>10}{where}  ({rule})"

        chains = "chain" if self.n_chains == 1 else "chains"
        if self.ok is None:
            of = f"method {self.method!r}" if self.method else "this result"
            return (
                f"Diagnosis: not applicable -- {of}, {self.n_chains} {chains} x "
                f"{self.n_draws} draws, variables {list(self.var_names)}\n  {self.reason}"
            )
        verdict = "ok" if self.ok else "FAILED"
        head = (
            f"Diagnosis: {verdict} -- {self.n_chains} {chains} x {self.n_draws} draws, "
            f"variables {list(self.var_names)}"
        )
        lines = [
            head,
            row(
                "R-hat max",
                _fmt(self.rhat_max),
                self.rhat_worst,
                self.rhat_max < self.rhat_threshold,
                f"must be < {self.rhat_threshold:g}"
                + (
                    "; undefined: needs >= 2 chains of >= 4 draws"
                    if math.isnan(self.rhat_max)
                    else ""
                ),
            ),
            row(
                "ESS bulk min",
                _fmt(self.ess_bulk_min),
                self.ess_bulk_worst,
                self.ess_bulk_min >= self.ess_threshold,
                f"must be >= {self.ess_threshold:g}",
            ),
            row(
                "ESS tail min",
                _fmt(self.ess_tail_min),
                self.ess_tail_worst,
                self.ess_tail_min >= self.ess_threshold,
                f"must be >= {self.ess_threshold:g}",
            ),
        ]
        if self.has_divergence_stat:
            lines.append(
                row("divergences", str(self.divergences), None, self.divergences == 0, "must be 0")
            )
        else:
            why = _NO_DIVERGENCE_STAT.get(
                self.method or "",
                "the sampler records no sample_stats 'diverging' (e.g. Metropolis)",
            )
            lines.append(row("divergences", "n/a", None, True, f"{why}; counted as 0"))
        if self.n_constant:
            lines.append(f"  note: {self.n_constant} constant elements were left out")
        return "\n".join(lines)

    __str__ = __repr__


#: The float fields of :class:`Diagnosis` (NaN is None in :meth:`Diagnosis.to_dict`).
_FLOAT_FIELDS = frozenset(
    {"rhat_max", "ess_bulk_min", "ess_tail_min", "rhat_threshold", "ess_threshold"}
)


def _fmt(x: float) -> str:
    if math.isnan(x):
        return "nan"
    return f"{x:.4f}" if abs(x) < 10 else f"{x:.1f}"


def _label(da: xr.DataArray, flat_index: int) -> str:
    name = str(da.name)
    if da.ndim == 0:
        return name
    idx = np.unravel_index(flat_index, da.shape)
    parts = []
    for dim, i in zip(da.dims, idx, strict=True):
        parts.append(str(da[dim].values[i]) if dim in da.coords else str(int(i)))
    return f"{name}[{', '.join(parts)}]"


def _constant(post: xr.Dataset) -> dict[str, xr.DataArray]:
    """Per variable, a mask of the elements whose draws are all equal."""
    out = {}
    for name in post.data_vars:
        da = post[name]
        out[str(name)] = da.max(dim=_SAMPLE_DIMS) == da.min(dim=_SAMPLE_DIMS)
    return out


def _extreme(
    ds: xr.Dataset, constant: dict[str, xr.DataArray], *, largest: bool
) -> tuple[float, str | None]:
    """Worst value over the non-constant elements of every variable, and its label.

    NaN propagates: a NaN diagnostic of any non-constant element is the result (and
    fails its check), labelled with the first such element.
    """
    best, where = -math.inf if largest else math.inf, None
    for name in ds.data_vars:
        keep = ~constant[str(name)]
        da = ds[name].transpose(*keep.dims)
        vals = np.asarray(da.values, dtype=np.float64).ravel()
        idx = np.flatnonzero(np.asarray(keep.values).ravel())
        if idx.size == 0:
            continue
        nan = np.isnan(vals[idx])
        if nan.any():
            return math.nan, _label(da, int(idx[np.argmax(nan)]))
        i = int(idx[np.argmax(vals[idx]) if largest else np.argmin(vals[idx])])
        if (vals[i] > best) if largest else (vals[i] < best):
            best, where = float(vals[i]), _label(da, i)
    return (best, where) if where is not None else (math.nan, None)


def _tree(idata: Any) -> xr.DataTree:
    """The DataTree of a result: the tree itself, or the ``idata`` of a FitResult (or of
    any holder, e.g. a TrajectoryFit). The same forms as
    :func:`pm_birl.fitting.result.as_datatree`, which sits in a layer above this one."""
    if isinstance(idata, xr.DataTree):
        return idata
    inner = getattr(idata, "idata", None)
    if isinstance(inner, xr.DataTree):
        return inner
    got = type(idata).__module__ + "." + type(idata).__qualname__
    raise ParameterError(
        "`idata` must be a pm_birl.FitResult (from pm_birl.fit or pm_birl.load), an "
        "xarray.DataTree with a 'posterior' group (from pymc.sample) or an object whose "
        f"`.idata` is one; got {got}"
    )


def _posterior(idata, var_names) -> tuple[xr.Dataset, tuple[str, ...]]:
    if "posterior" not in idata.children:
        raise ParameterError(
            f"`idata` has no 'posterior' group (groups: {sorted(idata.children)}); "
            "diagnostics need posterior draws"
        )
    post = idata["posterior"].to_dataset()
    available = [str(v) for v in post.data_vars]
    if var_names is None:
        names = available
    else:
        names = [var_names] if isinstance(var_names, str) else list(var_names)
        if not all(isinstance(n, str) for n in names):
            raise ParameterError(f"`var_names` must be a string or strings, got {var_names!r}")
        missing = [n for n in names if n not in post.data_vars]
        if missing:
            raise ParameterError(
                f"`var_names` {missing} are not posterior variables (available: {available})"
            )
    if not names:
        raise ParameterError("`idata.posterior` holds no variables to diagnose")
    for n in names:
        dims = post[n].dims
        if not all(d in dims for d in _SAMPLE_DIMS):
            raise ParameterError(
                f"posterior variable {n!r} must have dims ('chain', 'draw', ...), "
                f"got dims {dims} with shape {post[n].shape}"
            )
    return post[names], tuple(names)


def _divergences(idata: xr.DataTree) -> tuple[int, bool]:
    if "sample_stats" not in idata.children:
        return 0, False
    stats = idata["sample_stats"].to_dataset()
    if "diverging" not in stats.data_vars:
        return 0, False
    return int(np.asarray(stats["diverging"].values, dtype=bool).sum()), True


def _flag(value: Any) -> bool:
    """An attrs flag as bool: True, 1 or "True" (as a netCDF round trip may leave it)."""
    if isinstance(value, str):
        return value.strip().lower() in ("true", "1")
    try:
        return bool(np.asarray(value).item())
    except (TypeError, ValueError):
        return False


def _method(idata: xr.DataTree) -> tuple[str | None, str | None]:
    """The fitting method the result records, and why diagnostics do not apply (or None)."""
    attrs = {**idata.attrs, **idata["posterior"].attrs}
    method = attrs.get("method")
    method = None if method is None else str(method)
    if method is None and "sample_stats" in idata.children:
        stats = idata["sample_stats"].data_vars
        if "n_resolves" in stats and "policy_changed" in stats:  # PolicyWalk's own stats
            method = "policy_walk"
    if method in NOT_APPLICABLE:
        return method, NOT_APPLICABLE[method]
    if _flag(attrs.get("point_estimate", False)):
        return method, NOT_APPLICABLE["map"]
    return method, None


def diagnose(
    idata: Any,
    *,
    var_names: str | Sequence[str] | None = None,
    rhat_max: float = 1.01,
    ess_min: float = 400,
) -> Diagnosis:
    """Summarise R-hat, bulk and tail ESS and divergences of a posterior sample.

    For every element ``x`` of the chosen variables (all ``chain x draw`` draws):

    * ``R-hat(x)``: rank-normalised split R-hat, :func:`arviz_stats.rhat` (method
      ``"rank"``, the max of the bulk and folded R-hats);
    * ``ESS_bulk(x)``: :func:`arviz_stats.ess` with ``method="bulk"``;
    * ``ESS_tail(x) = min(ESS(q_0.05), ESS(q_0.95))``: :func:`arviz_stats.ess` with
      ``method="tail", prob=(0.05, 0.95)``;

    and the verdict

    .. math::

        \\mathrm{ok} = \\max_x \\hat R(x) < \\hat R_{max}
            \\;\\wedge\\; \\min_x \\mathrm{ESS_{bulk}}(x) \\ge \\mathrm{ESS}_{min}
            \\;\\wedge\\; \\min_x \\mathrm{ESS_{tail}}(x) \\ge \\mathrm{ESS}_{min}
            \\;\\wedge\\; \\text{no divergences}.

    Parameters
    ----------
    idata : FitResult, xarray.DataTree, or an object with an ``idata`` DataTree
        A :class:`~pm_birl.FitResult` (of :func:`pm_birl.fit` or :func:`pm_birl.load`),
        the result of :func:`pymc.sample`, or any DataTree with a ``posterior`` group
        whose variables have dims ``("chain", "draw", ...)``.
    var_names : str or sequence of str, optional
        Posterior variables to check; all of them by default (Deterministics included).
    rhat_max : float, default 1.01
        R-hat must be strictly below this.
    ess_min : float, default 400
        Both ESS must be at least this (Vehtari et al. suggest 100 per chain).

    Returns
    -------
    Diagnosis
        Prints as a multi-line table that marks each failed check; ``to_dict()`` for
        JSON. Its ``ok`` is True (passed), False (failed) or None (not applicable: a
        MAP, ADVI or AVRIL result, see :data:`NOT_APPLICABLE`; it prints "not
        applicable" with the reason, never FAILED).

    Raises
    ------
    ParameterError
        If ``idata`` is not a result or DataTree with a ``posterior`` group, a name in
        ``var_names`` is not a posterior variable, a variable lacks the ``chain`` or
        ``draw`` dim, ``rhat_max`` is not a finite number > 0 or ``ess_min`` not a finite
        number >= 0.

    Notes
    -----
    A posterior whose ``attrs["method"]`` (or the tree's) is ``"map"``, ``"advi"`` or
    ``"avril"``, or whose ``attrs["point_estimate"]`` is true, has no Markov chains: its
    diagnosis is not applicable (``ok`` None, the diagnostics NaN, ``reason`` set).
    Elements whose draws are all equal (a fixed Deterministic) are left out and counted
    in ``n_constant``. Any other NaN diagnostic (fewer than 4 draws; R-hat of a single
    chain) is reported as NaN and fails its check. ArviZ's RuntimeWarnings about those
    degenerate cases are silenced.
    """
    rhat_thr = check_positive("rhat_max", rhat_max)
    ess_thr = check_real("ess_min", ess_min, lower=0.0)
    idata = _tree(idata)
    post, names = _posterior(idata, var_names)
    method, reason = _method(idata)
    divergences, has_div = _divergences(idata)
    if reason is not None:
        return Diagnosis(
            rhat_max=math.nan,
            ess_bulk_min=math.nan,
            ess_tail_min=math.nan,
            divergences=divergences,
            n_chains=int(post.sizes["chain"]),
            n_draws=int(post.sizes["draw"]),
            ok=None,
            has_divergence_stat=has_div,
            rhat_threshold=rhat_thr,
            ess_threshold=ess_thr,
            var_names=names,
            method=method,
            reason=reason,
        )

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        rhat = azs.rhat(post, sample_dims=_SAMPLE_DIMS, method="rank")
        ess_bulk = azs.ess(post, sample_dims=_SAMPLE_DIMS, method="bulk")
        ess_tail = azs.ess(post, sample_dims=_SAMPLE_DIMS, method="tail", prob=TAIL_PROB)

    constant = _constant(post)
    r_max, r_at = _extreme(rhat, constant, largest=True)
    b_min, b_at = _extreme(ess_bulk, constant, largest=False)
    t_min, t_at = _extreme(ess_tail, constant, largest=False)
    ok = bool(r_max < rhat_thr and b_min >= ess_thr and t_min >= ess_thr and divergences == 0)
    return Diagnosis(
        rhat_max=r_max,
        ess_bulk_min=b_min,
        ess_tail_min=t_min,
        divergences=divergences,
        n_chains=int(post.sizes["chain"]),
        n_draws=int(post.sizes["draw"]),
        ok=ok,
        has_divergence_stat=has_div,
        rhat_threshold=rhat_thr,
        ess_threshold=ess_thr,
        var_names=names,
        rhat_worst=r_at,
        ess_bulk_worst=b_at,
        ess_tail_worst=t_at,
        n_constant=sum(int(m.sum()) for m in constant.values()),
        method=method,
    )
