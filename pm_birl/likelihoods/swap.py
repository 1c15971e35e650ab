"""One validated way to put new data (a world, demonstrations, preferences) into a built model.

:func:`swap_data` validates the new data once, the package's own way (the world through its
:class:`~pm_birl.mdp.CompiledMDP`, the demonstrations through
:meth:`~pm_birl.data.demonstrations.Demonstrations.check`, preferences when they were
built), and checks that the model can take them (the same discount and number of
features, for a compiled model the same shapes) before it touches the model. Then it calls
``pm.set_data`` (coords included) on a ``pm.Model`` or returns ``compiled.with_data(...)``
for a nutpie compiled model.

Raw ``pm.set_data`` / ``with_data`` stay safe, not friendly: the model's data refuse a NaN
that ``pm.set_data`` masks (:mod:`~pm_birl.likelihoods.containers`), the planner Op checks
the world arrays, and the likelihoods check the pairs and the preference counts inside the
graph (:func:`~pm_birl.likelihoods.boltzmann.checked_states`,
:func:`~pm_birl.likelihoods.preferences.checked_difference`), so a bad value raises
instead of crashing or returning NaN. Inside nutpie's sampler that error does not reach the
user: nutpie's compiled logp catches every exception and returns only an error code, so
``nutpie.sample`` fails with ``All initialization points failed ... Logp function returned
error: ErrorCode(1)``, whose text and chain (``__cause__``) name no array. Swap data into
a compiled model with :func:`swap_data`, which names the array, the index and the bound
before sampling starts.
"""

from __future__ import annotations

import numpy as np
import pymc as pm

from pm_birl.data.demonstrations import Demonstrations
from pm_birl.data.preferences import Preferences
from pm_birl.errors import DemonstrationError, ParameterError, WorldError
from pm_birl.likelihoods.boltzmann import _action_coords
from pm_birl.likelihoods.spec import DATA_NAMES, WORLD_DATA
from pm_birl.mdp import CompiledMDP
from pm_birl.ops.optimal_q import OptimalQ
from pm_birl.planning import as_mdp

__all__ = ["swap_data"]

_DEMO_NAMES = DATA_NAMES["boltzmann"]
_PREFERENCE_NAMES = DATA_NAMES["preference"]


def _current(target) -> tuple[dict[str, np.ndarray], list]:
    """The data values of ``target`` by name, and its planner Ops."""
    if isinstance(target, pm.Model):
        values = {v.name: v.get_value(borrow=True) for v in target.data_vars}
        ops = {
            node.op
            for node in pm.model.fgraph.fgraph_from_model(target)[0].apply_nodes
            if isinstance(node.op, OptimalQ)
        }
        return values, list(ops)
    keys = getattr(target, "shared_var_keys", None)
    data = getattr(target, "shared_data", None)
    fn = getattr(target, "logp_func", None)
    if not (hasattr(target, "with_data") and isinstance(keys, dict) and data is not None):
        raise ParameterError(
            f"`model_or_compiled` must be a pm.Model built by pm_birl or a nutpie compiled "
            f"model (nutpie.compile_pymc_model), got {type(target).__name__}"
        )
    values = {var.name: data[key] for var, key in keys.items()}
    nodes = fn.maker.fgraph.apply_nodes if fn is not None else ()
    return values, list({n.op for n in nodes if isinstance(n.op, OptimalQ)})


def _world(world, values: dict, ops: list, fixed_shape: bool) -> CompiledMDP:
    try:
        mdp = as_mdp(world)  # a world's CompiledMDP: validated when it was built
    except TypeError as exc:
        raise WorldError(str(exc)) from None
    missing = [n for n in WORLD_DATA.values() if n not in values]
    if missing:
        raise WorldError(
            f"`world`: this model has no world data ({', '.join(missing)} missing); only "
            "models built on a world (boltzmann_model, trajectory_model) take one"
        )
    for op in ops:
        if op.discount != mdp.discount:
            raise WorldError(
                f"`world` has discount {mdp.discount!r}; the model was built with discount "
                f"{op.discount!r}, which is fixed in its graph: build a new model"
            )
    S, A, K = np.shape(values["features"])
    if mdp.n_features != K:
        raise WorldError(
            f"`world` has {mdp.n_features} features; the model's weights `w` have {K}: "
            "build a new model for another number of features"
        )
    if fixed_shape and (mdp.n_states, mdp.n_actions) != (S, A):
        raise WorldError(
            f"`world` has (S, A) = ({mdp.n_states}, {mdp.n_actions}); this model takes only "
            f"worlds of its own ({S}, {A}) (a compiled model, or data of shape (S, A) other "
            "than the world's such as a trajectory model's counts): build a new model"
        )
    return mdp


def _current_mdp(values: dict, ops: list) -> CompiledMDP:
    """The model's current world, rebuilt (and so validated) from its data."""
    arrays = {key: values[name] for key, name in WORLD_DATA.items()}
    discount = ops[0].discount if ops else 0.0
    try:
        return CompiledMDP(**arrays, discount=discount)
    except WorldError as exc:
        raise WorldError(f"the model's current world data are not a valid world: {exc}") from None


def _preferences(preferences, values: dict, fixed_shape: bool) -> dict[str, np.ndarray]:
    """The data of ``preferences`` for this model, which must be a preference model."""
    if not isinstance(preferences, Preferences):
        raise DemonstrationError(
            f"`preferences` must be pm_birl.Preferences, got {type(preferences).__name__}; "
            "build one with pm_birl.Preferences(world, trajectories, pairs) or "
            "rank_by_return(...)"
        )
    if not all(n in values for n in _PREFERENCE_NAMES):
        raise DemonstrationError(
            "`preferences`: this model has no preference data (phi_worse, phi_better); "
            "only preference_model takes preferences"
        )
    P, K = np.shape(values["phi_worse"])
    new_P, new_K = preferences.phi_worse.shape
    if new_K != K:
        raise DemonstrationError(
            f"`preferences` have {new_K} features; the model's weights `w` have {K}: build a "
            "new model for another number of features"
        )
    if fixed_shape and new_P != P and "preferred" not in values:
        # the number of pairs may change only with the observed `preferred` swapped too
        raise DemonstrationError(
            f"`preferences` have {new_P} pairs; this compiled model takes only {P} pairs "
            "(it does not hold the observed `preferred`): build and compile a new model"
        )
    dtype = np.asarray(values["preferred"]).dtype if "preferred" in values else np.int64
    return {
        "phi_worse": preferences.phi_worse,
        "phi_better": preferences.phi_better,
        "preferred": np.ones(new_P, dtype=dtype),  # every pair: "the second one won"
    }


def swap_data(
    model_or_compiled,
    *,
    world=None,
    demonstrations: Demonstrations | None = None,
    preferences: Preferences | None = None,
):
    """Put a new world, demonstrations or preferences into a built or compiled model, validated.

    Parameters
    ----------
    model_or_compiled : pm.Model or nutpie compiled model
        A model built by :func:`~pm_birl.boltzmann_model` (world and demonstrations),
        :func:`~pm_birl.trajectory_model` (world) or :func:`~pm_birl.preference_model`
        (preferences), or what ``nutpie.compile_pymc_model`` made of one.
    world : world or CompiledMDP, optional
        The new world. It must have the model's discount and number of features ``K``;
        a compiled model, or a model without demonstration data (a trajectory model,
        whose counts have the world's shape), also needs the same numbers of states ``S``
        and actions ``A``.
    demonstrations : Demonstrations, optional
        The new demonstrated pairs (any number of them), checked against the new world,
        or against the model's current world if ``world`` is not given. When only
        ``world`` is given, the model's current pairs are checked against it.
    preferences : Preferences, optional
        New pairwise preferences for a preference model (validated when they were built,
        against their own world): the same number of features ``K`` as the model's
        weights, any number of pairs (the observed ``preferred`` is swapped with the
        counts). The model's ``feature`` coords (the names of ``w``) are kept.

    Returns
    -------
    pm.Model or compiled model
        A ``pm.Model`` is changed in place (``pm.set_data``, with the ``state``,
        ``action``, ``demo`` and ``pair`` coords) and returned; for a compiled model a new compiled
        model, ``compiled.with_data(...)``, is returned and the original is unchanged.

    Raises
    ------
    WorldError
        The world is not a world, or not one this model can take (discount, ``K``; ``S``
        and ``A`` for a compiled model).
    DemonstrationError
        ``demonstrations`` are not :class:`~pm_birl.Demonstrations` or do not fit the world
        (the first bad pair named), or the model has no demonstration data;
        ``preferences`` are not :class:`~pm_birl.Preferences`, have another ``K``, or
        the model has no preference data.
    ParameterError
        ``model_or_compiled`` is neither a ``pm.Model`` nor a nutpie compiled model, or
        none of ``world``, ``demonstrations`` and ``preferences`` is given.

    Nothing is changed when an error is raised.

    Notes
    -----
    Raw ``pm.set_data`` and nutpie's ``compiled.with_data(...)`` skip this validation.
    They cannot crash the process (the graph and the planner Op check the data in every
    evaluation), and on a ``pm.Model`` the logp raises the named error. But nutpie's
    compiled logp catches every exception and keeps only an error code, so a bad value
    swapped in with ``with_data`` surfaces as ``RuntimeError: All initialization points
    failed ... Logp function returned error: ErrorCode(1)``, naming no array (neither
    ``str(exc)`` nor ``exc.__cause__`` carries the message). Use this function on a
    compiled model to have the array, the index and the bound named before sampling.

    Examples
    --------
    >>> import pm_birl
    >>> world = pm_birl.GridWorld(size=4, n_features=2, seed=0)
    >>> model = pm_birl.boltzmann_model(world, pm_birl.demonstrate(world, [1.0, -1.0], rng=0))
    >>> other = pm_birl.GridWorld(size=4, n_features=2, seed=1)
    >>> demos = pm_birl.demonstrate(other, [1.0, -1.0], rng=1)
    >>> model = pm_birl.swap_data(model, world=other, demonstrations=demos)

    Preferences into a preference model:

    >>> trajs = pm_birl.rollouts(world, [1.0, -1.0], n_trajectories=6, horizon=8, rng=0)
    >>> prefs = pm_birl.rank_by_return(trajs, [1.0, -1.0], world)
    >>> pref_model = pm_birl.preference_model(world, prefs)
    >>> trajs = pm_birl.rollouts(other, [1.0, -1.0], n_trajectories=6, horizon=8, rng=1)
    >>> new = pm_birl.rank_by_return(trajs, [1.0, -1.0], other)
    >>> pref_model = pm_birl.swap_data(pref_model, preferences=new)
    """
    if world is None and demonstrations is None and preferences is None:
        raise ParameterError(
            "swap_data needs `world`, `demonstrations` or `preferences` (or several); got none"
        )
    compiled = not isinstance(model_or_compiled, pm.Model)
    values, ops = _current(model_or_compiled)
    new: dict[str, np.ndarray] = {}
    mdp = None
    has_demos = all(n in values for n in _DEMO_NAMES[:2])
    if world is not None:
        mdp = _world(world, values, ops, compiled or not has_demos)
        new.update({name: getattr(mdp, key) for key, name in WORLD_DATA.items()})
    if demonstrations is not None:
        if not isinstance(demonstrations, Demonstrations):
            raise DemonstrationError(
                f"`demonstrations` must be pm_birl.Demonstrations, got "
                f"{type(demonstrations).__name__}; build one with pm_birl.Demonstrations("
                "states, actions) or pm_birl.demonstrate(...)"
            )
        if not has_demos:
            raise DemonstrationError(
                "`demonstrations`: this model has no demonstration data (demo_state, "
                "demo_action); only boltzmann_model takes demonstrations"
            )
        demonstrations.check(mdp if mdp is not None else _current_mdp(values, ops))
        new.update(
            demo_state=demonstrations.states,
            demo_action=demonstrations.actions,
            demo_trajectory=demonstrations.trajectory,
        )
    elif has_demos and mdp is not None:  # a new world only: the current pairs must fit it
        current = Demonstrations(
            values["demo_state"], values["demo_action"], trajectory=values.get("demo_trajectory")
        )
        try:
            current.check(mdp)
        except DemonstrationError as exc:
            raise DemonstrationError(
                f"the model's current demonstrations do not fit the new `world` ({exc}); "
                "pass `demonstrations` for it too"
            ) from None
    if preferences is not None:
        new.update(_preferences(preferences, values, compiled))
    # a compiled model holds only the data its functions use (not demo_trajectory)
    new = {name: np.asarray(value).copy() for name, value in new.items() if name in values}
    if compiled:
        return model_or_compiled.with_data(**new)
    coords = {}
    if mdp is not None:
        coords["state"] = np.arange(mdp.n_states)
        coords["action"] = _action_coords(world, mdp.n_actions)
    if "demo_state" in new:
        coords["demo"] = np.arange(len(new["demo_state"]))
    if "phi_worse" in new:
        coords["pair"] = np.arange(len(new["phi_worse"]))
    pm.set_data(new, model=model_or_compiled, coords=coords)
    return model_or_compiled
