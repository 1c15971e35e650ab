"""Fuzz the swap paths and the builders with bad arrays (issue 9).

Random bad arrays (out-of-range indices, NaN and inf, rows that do not sum to 1, wrong shapes
and dtypes, negative states, huge magnitudes) are put into built models of small worlds
(``GridWorld(size=3 or 4, n_features=2)``) through :func:`pm_birl.swap_data`, raw
``pm.set_data`` and nutpie's ``compiled.with_data``, and into the builders
(``boltzmann_model``, ``preference_model``, ``ControllerGraph.from_arrays``,
``CompiledMDP``, ``demonstrate``).

A crash is possible only in compiled code, so the cases run in a subprocess: this file run
as a script (``python test_fuzz_swap.py raw=100,swap=100``) runs one Hypothesis search per
path in-process, derandomized (the same cases in every run), and prints each case before it
runs it, so that a process that dies names the case that killed it. The tests below assert
that the subprocess never dies by a signal (return code negative, 134 or 139), and the
searches that every case ends in a :class:`pm_birl.PMBirlError` or, for data that happen
to be valid, in a finite logp (finite draws under nutpie).

The only other errors allowed are raised before pm_birl's code runs, by the libraries' own
handling of the argument, and leave the data unchanged: PyMC's ``pm.set_data`` refusing
another number of dimensions or a length its coords do not have (its message names the
array or the dim), or failing to read a non-numeric array (a ``TypeError`` of its NaN
masking, which names nothing); nutpie's ``with_data`` refusing another rank or a value
numpy cannot cast. Raw nutpie sampling of bad data stops with nutpie's ``RuntimeError``
("Logp function returned error"), which cannot name the array: nutpie's compiled logp
keeps no exception text (docs/conventions.md); the search checks that it stops, and never
samples NaN.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve()

#: Examples per path in the default run (the file in ~40 s on 2 loaded cores), and in the
#: slow run. The nutpie search is slow only: compiling the model for nutpie takes 40-50 s
#: on a loaded 2-core machine (its cfunc is never cached); tests/likelihoods/test_swap.py
#: runs raw ``with_data`` reproducers in every run.
QUICK = {"raw": 100, "swap": 100, "builders": 100}
LONG = {"raw": 400, "swap": 400, "builders": 400, "nutpie": 40}

#: Return codes of a process killed by SIGABRT / SIGSEGV through a shell or a wrapper.
_CRASH_CODES = {134, 139}


def _run(modes: dict[str, int], tmp_path: Path, timeout: float) -> list[dict]:
    """Run the worker once for each ``mode: max_examples``; return its summaries."""
    arg = ",".join(f"{mode}={n}" for mode, n in modes.items())
    proc = subprocess.run(
        [sys.executable, str(HERE), arg],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=tmp_path,  # where Hypothesis may write; it keeps no database (database=None)
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    cases = [line for line in proc.stdout.splitlines() if line.startswith("CASE ")]
    last = cases[-1] if cases else "(no case started)"
    assert proc.returncode >= 0 and proc.returncode not in _CRASH_CODES, (
        f"the worker died with return code {proc.returncode} (a signal) during {last}\n"
        f"{proc.stderr[-3000:]}"
    )
    assert proc.returncode == 0, (
        f"return code {proc.returncode}; last case {last}\n{proc.stdout[-3000:]}\n"
        f"{proc.stderr[-6000:]}"
    )
    return [
        json.loads(line[8:]) for line in proc.stdout.splitlines() if line.startswith("SUMMARY ")
    ]


def _check(summaries: list[dict], modes: dict[str, int]) -> None:
    by_mode = {s["mode"]: s for s in summaries}
    assert sorted(by_mode) == sorted(modes)
    for mode, s in by_mode.items():
        assert s["cases"] >= modes[mode] // 2, s  # Hypothesis ran the search
        # the search really drew bad data, and it was refused (named, outside nutpie)
        assert s["sampler_error" if mode == "nutpie" else "pm_birl"] >= 1, s


def test_fuzz_swap_and_raw_set_data(tmp_path):
    modes = {"raw": QUICK["raw"], "swap": QUICK["swap"]}
    _check(_run(modes, tmp_path, timeout=300), modes)


def test_fuzz_builders(tmp_path):
    modes = {"builders": QUICK["builders"]}
    _check(_run(modes, tmp_path, timeout=300), modes)


@pytest.mark.slow
def test_fuzz_raw_nutpie_with_data(tmp_path):
    pytest.importorskip("nutpie")
    modes = {"nutpie": LONG["nutpie"]}
    _check(_run(modes, tmp_path, timeout=1800), modes)


@pytest.mark.slow
def test_fuzz_swap_set_data_and_builders_at_length(tmp_path):
    modes = {mode: LONG[mode] for mode in ("raw", "swap", "builders")}
    _check(_run(modes, tmp_path, timeout=1800), modes)


# --- the worker: runs in the subprocess ---------------------------------------------------

#: Values a bad entry takes, besides Hypothesis's own floats and integers.
SPECIAL = [
    math.nan, math.inf, -math.inf, -1.0, 0.5, 1.5, 1e51, 1e300, -1e308, 5e-324, 0.0,
    -1, -(2**31), 3, 4, 9, 16, 10**6, 2**40, 2**62, 2**70, True, False,
]  # fmt: skip
DTYPES = ["float32", "float64", "int32", "int64", "uint8", "bool", "complex128", "str", "object"]
#: Scalars for the builders' parameters: bad ones and a few valid ones.
SCALARS = [math.nan, math.inf, -math.inf, 0.0, -1.0, 1e308, 1e51, 5e-324, 0.9, 1.0, 2.0, -0.1]


def _set_element(a: np.ndarray, pos: int, value) -> np.ndarray:
    """A copy of ``a`` with flat entry ``pos % size`` set to ``value``, widened to hold it.

    A value the dtype cannot hold turns the array into one that can (a float array for a
    float value in an integer or boolean array, an object array for an integer beyond
    int64), as a user's array with such an entry would be.
    """
    flat = np.array(a).reshape(-1)
    if flat.size == 0:
        return flat.reshape(np.shape(a))
    if isinstance(value, float) and flat.dtype.kind != "f":
        flat = flat.astype(np.float64)
    elif isinstance(value, int) and not isinstance(value, bool):
        if flat.dtype.kind == "b":
            flat = flat.astype(np.int64)
        info = np.iinfo(flat.dtype) if flat.dtype.kind in "iu" else None
        if info is not None and not info.min <= value <= info.max:
            flat = flat.astype(object)
    flat[pos % flat.size] = value
    return flat.reshape(np.shape(a))


def corrupt(a, how) -> np.ndarray:
    """Apply the corruption ``how`` (drawn by :func:`corruptions`) to a copy of ``a``."""
    a = np.array(a)
    kind, arg = how[0], how[1:]
    with np.errstate(all="ignore"):
        if kind == "element":
            return _set_element(a, *arg)
        if kind == "fill":
            widened = _set_element(a, 0, arg[0])
            return np.full_like(widened, arg[0]) if widened.size else widened
        if kind == "scale":
            return a * arg[0]
        if kind == "shift":
            return (a.astype(np.int64) if a.dtype.kind == "b" else a) + arg[0]
        if kind == "shape":
            op = arg[0]
            if op == "drop":
                return a[:-1]
            if op == "append":
                return np.concatenate([a, a[:1]])
            if op == "empty":
                return a[:0]
            return a.reshape(-1) if a.ndim > 1 else a[None, :]  # "ndim"
        if kind == "dtype":
            return a.astype(arg[0])
    raise AssertionError(f"unknown corruption {how!r}")


def corruptions():
    from hypothesis import strategies as st

    value = st.one_of(
        st.sampled_from(SPECIAL),
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(min_value=-(2**63), max_value=2**63 - 1),
    )
    return st.one_of(
        st.tuples(st.just("element"), st.integers(0, 10**6), value),
        st.tuples(st.just("fill"), value),
        st.tuples(st.just("scale"), st.sampled_from([-1.0, 0.0, 0.5, 1.5, 1e300, math.nan])),
        st.tuples(st.just("shift"), st.integers(-20, 20)),
        st.tuples(st.just("shape"), st.sampled_from(["drop", "append", "empty", "ndim"])),
        st.tuples(st.just("dtype"), st.sampled_from(DTYPES)),
    )


class Tally:
    """Outcomes of one search, printed as the ``SUMMARY`` line."""

    def __init__(self, mode: str):
        self.counts = {"mode": mode, "cases": 0, "pm_birl": 0, "foreign": 0, "finite": 0}
        self.counts.update(sampler_error=0, library_refusal=0)

    def add(self, key: str) -> None:
        self.counts[key] += 1
        if key != "cases":
            print(f"  -> {key}", flush=True)


def _case(tally: Tally, *parts) -> None:
    tally.add("cases")
    print("CASE " + " ".join(repr(p)[:300] for p in parts), flush=True)


def _finite(value, what: str) -> None:
    arr = np.asarray(value, dtype=float)
    assert np.isfinite(arr).all(), f"{what} is not finite: {value!r}"


def _names(exc: BaseException, *names: str) -> bool:
    text = str(exc)
    return any(name in text for name in names)


def _raised_in(exc: BaseException, path: str) -> bool:
    """Whether ``exc`` was raised in the file ``path`` (the end of its name)."""
    tb = exc.__traceback__
    while tb.tb_next is not None:
        tb = tb.tb_next
    return tb.tb_frame.f_code.co_filename.endswith(path)


def _unchanged(worlds, model) -> bool:
    values = worlds.originals[id(model)]
    return all(np.array_equal(v.get_value(), values[v.name]) for v in model.data_vars)


class Worlds:
    """The small worlds, data and models every search uses, built once per process."""

    W = np.array([0.3, -0.2])
    WORLD_KEYS = ("features", "indptr", "indices", "probs", "action_mask", "terminal")
    DATA = {"state": "terminal", "demo": "demo_state", "pair": "phi_worse"}

    def __init__(self):
        import pm_birl

        self.worlds, self.demos, self.models = {}, {}, {}
        for size in (3, 4):
            world = pm_birl.GridWorld(size=size, n_features=2, seed=size)
            self.worlds[size] = world
            self.demos[size] = pm_birl.demonstrate(world, [1.0, -1.0], rng=size)
            self.models[size] = pm_birl.boltzmann_model(world, self.demos[size])
        world = self.worlds[3]
        trajs = pm_birl.rollouts(world, [1.0, -1.0], n_trajectories=5, horizon=5, rng=0)
        self.prefs = pm_birl.rank_by_return(trajs, [1.0, -1.0], world)
        self.pref_model = pm_birl.preference_model(world, self.prefs)
        self._by_discount = {world.mdp.discount: self.models[3]}
        self._logps = {}
        self.originals = {}
        for model in (*self.models.values(), self.pref_model):
            self.prepare(model)

    def prepare(self, model) -> None:
        self.originals[id(model)] = {v.name: v.get_value().copy() for v in model.data_vars}
        self._logps[id(model)] = model.compile_logp()

    def boltzmann_for(self, discount: float):
        """A compiled Boltzmann model of discount ``discount`` (the discount is in its graph)."""
        import pm_birl

        if discount not in self._by_discount:
            world = pm_birl.GridWorld(size=3, n_features=2, seed=3, discount=discount)
            model = pm_birl.boltzmann_model(world, pm_birl.demonstrate(world, [1.0, -1.0], rng=0))
            self.prepare(model)
            self._by_discount[discount] = model
        return self._by_discount[discount]

    def restore(self, model) -> None:
        import pymc as pm

        values = self.originals[id(model)]
        coords = {d: np.arange(len(values[v])) for d, v in self.DATA.items() if v in values}
        pm.set_data(values, model=model, coords=coords)

    def logp(self, model) -> float:
        return self._logps[id(model)]({"w": self.W})

    def logp_of(self, model, **data) -> float:
        """The logp of ``model`` with ``data`` put in by ``pm_birl.swap_data``, then restored."""
        import pm_birl

        try:
            pm_birl.swap_data(model, **data)
            return self.logp(model)
        finally:
            self.restore(model)


BOLTZMANN_DATA = [
    "features", "transition_indptr", "transition_indices", "transition_probs", "action_mask",
    "terminal", "demo_state", "demo_action",
]  # fmt: skip


def search_raw(worlds: Worlds, config) -> dict:
    """Raw ``pm.set_data`` of one bad array, then the compiled logp."""
    import pymc as pm
    from hypothesis import given
    from hypothesis import strategies as st
    from pymc.exceptions import ShapeError

    from pm_birl.errors import PMBirlError

    tally = Tally("raw")
    targets = [(size, name) for size in (3, 4) for name in BOLTZMANN_DATA]
    targets += [("pref", "phi_worse"), ("pref", "phi_better")]

    @config
    @given(target=st.sampled_from(targets), how=corruptions())
    def case(target, how):
        where, name = target
        model = worlds.pref_model if where == "pref" else worlds.models[where]
        bad = corrupt(worlds.originals[id(model)][name], how)
        _case(tally, "raw", where, name, how)
        try:
            try:
                with model:
                    pm.set_data({name: bad})
            except PMBirlError:
                tally.add("pm_birl")
                return
            except (ValueError, ShapeError) as exc:  # PyMC's own check of ndim and coords
                dims = model.named_vars_to_dims.get(name) or ()
                assert _names(exc, name, *filter(None, dims)), f"pm.set_data: {exc!r}"
                assert _unchanged(worlds, model)
                tally.add("foreign")
                return
            except TypeError as exc:  # PyMC's NaN masking cannot read a non-numeric array
                assert _raised_in(exc, "pymc/pytensorf.py"), f"pm.set_data: {exc!r}"
                assert _unchanged(worlds, model)
                tally.add("foreign")
                return
            try:
                lp = worlds.logp(model)
            except PMBirlError:
                tally.add("pm_birl")
                return
            _finite(lp, f"logp after pm.set_data({name}={how})")
            tally.add("finite")
        finally:
            worlds.restore(model)

    case()
    return tally.counts


def search_swap(worlds: Worlds, config) -> dict:
    """A bad world, demonstrations or preferences, built and put in with ``swap_data``."""
    from hypothesis import given
    from hypothesis import strategies as st

    import pm_birl
    from pm_birl.errors import PMBirlError

    tally = Tally("swap")
    targets = [(size, key) for size in (3, 4) for key in (*Worlds.WORLD_KEYS, "discount")]
    targets += [(size, key) for size in (3, 4) for key in ("states", "actions", "trajectory")]
    targets += [("pref", "steps"), ("pref", "pairs")]

    def build(where, key, how, scalar):
        """The model and the ``swap_data`` keywords of one case (the data objects built)."""
        if where == "pref":
            trajs = [np.array(t) for t in worlds.prefs.trajectories]
            pairs = worlds.prefs.pairs
            if key == "steps":
                trajs[0] = corrupt(trajs[0], how)
            else:
                pairs = corrupt(pairs, how)
            prefs = pm_birl.Preferences(worlds.worlds[3], trajs, pairs)
            return worlds.pref_model, {"preferences": prefs}
        model, mdp, demos = worlds.models[where], worlds.worlds[where].mdp, worlds.demos[where]
        if key in Worlds.WORLD_KEYS or key == "discount":
            arrays = {k: getattr(mdp, k) for k in Worlds.WORLD_KEYS}
            discount = scalar if key == "discount" else mdp.discount
            if key != "discount":
                arrays[key] = corrupt(arrays[key], how)
            return model, {"world": pm_birl.CompiledMDP(**arrays, discount=discount)}
        parts = {"states": demos.states, "actions": demos.actions, "trajectory": demos.trajectory}
        parts[key] = corrupt(parts[key], how)
        new = pm_birl.Demonstrations(
            parts["states"], parts["actions"], trajectory=parts["trajectory"]
        )
        return model, {"demonstrations": new}

    @config
    @given(target=st.sampled_from(targets), how=corruptions(), scalar=st.sampled_from(SCALARS))
    def case(target, how, scalar):
        where, key = target
        _case(tally, "swap", where, key, how, scalar)
        try:
            model, kwargs = build(where, key, how, scalar)
            pm_birl.swap_data(model, **kwargs)
        except PMBirlError:
            tally.add("pm_birl")
            return
        try:
            lp = worlds.logp(model)  # swap_data took the data: the logp must take them too
            _finite(lp, f"logp after swap_data({key}={how})")
            tally.add("finite")
        finally:
            worlds.restore(model)

    case()
    return tally.counts


def search_builders(worlds: Worlds, config) -> dict:
    """Bad arrays and parameters into the builders; what they accept must give a finite logp.

    What a builder accepted is evaluated in a compiled model of its kind (its data put in
    with ``swap_data``), or compiled afresh where a parameter of the graph (``beta``,
    ``prior_scale``) was drawn.
    """
    from hypothesis import given
    from hypothesis import strategies as st

    import pm_birl
    from pm_birl.errors import PMBirlError
    from pm_birl.planning import as_mdp

    tally = Tally("builders")
    world = worlds.worlds[3]
    mdp = world.mdp
    S, A, _ = mdp.features.shape
    dense = np.zeros((S, A, S))
    for r in range(S * A):
        lo, hi = mdp.indptr[r], mdp.indptr[r + 1]
        dense[r // A, r % A, mdp.indices[lo:hi]] += mdp.probs[lo:hi]
    targets = [("from_arrays", k) for k in ("transitions", "features", "action_mask", "terminal")]
    targets += [("compiled_mdp", k) for k in Worlds.WORLD_KEYS]
    targets += [("discount", k) for k in ("from_arrays", "compiled_mdp")]
    targets += [("boltzmann", k) for k in ("states", "actions", "beta", "prior_scale")]
    targets += [("preference", k) for k in ("steps", "pairs", "beta")]
    targets += [("demonstrate", k) for k in ("w", "coverage", "beta", "n_trajectories")]

    def world_case(builder, key, how, scalar) -> float:
        if "from_arrays" in (builder, key):
            parts = {"transitions": dense, "features": mdp.features,
                     "action_mask": mdp.action_mask, "terminal": mdp.terminal}  # fmt: skip
            if builder == "from_arrays":
                parts[key] = corrupt(parts[key], how)
            built = pm_birl.ControllerGraph.from_arrays(
                parts["transitions"], parts["features"],
                scalar if builder == "discount" else 0.9,
                action_mask=parts["action_mask"], terminal=parts["terminal"],
            )  # fmt: skip
        else:
            arrays = {k: getattr(mdp, k) for k in Worlds.WORLD_KEYS}
            if builder == "compiled_mdp":
                arrays[key] = corrupt(arrays[key], how)
            discount = scalar if builder == "discount" else mdp.discount
            built = pm_birl.CompiledMDP(**arrays, discount=discount)
        demos = pm_birl.demonstrate(built, [1.0, -1.0], rng=0)
        pm_birl.boltzmann_model(built, demos)
        target = worlds.boltzmann_for(as_mdp(built).discount)
        return worlds.logp_of(target, world=built, demonstrations=demos)

    def boltzmann_case(key, how, scalar) -> float:
        states, actions = worlds.demos[3].states, worlds.demos[3].actions
        if key == "states":
            states = corrupt(states, how)
        elif key == "actions":
            actions = corrupt(actions, how)
        demos = pm_birl.Demonstrations(states, actions)
        if key in ("beta", "prior_scale"):
            model = pm_birl.boltzmann_model(world, demos, **{key: scalar})
            return model.compile_logp()({"w": Worlds.W})
        pm_birl.boltzmann_model(world, demos)
        return worlds.logp_of(worlds.models[3], demonstrations=demos)

    def preference_case(key, how, scalar) -> float:
        trajs = [np.array(t) for t in worlds.prefs.trajectories]
        pairs = worlds.prefs.pairs
        if key == "steps":
            trajs[1] = corrupt(trajs[1], how)
        elif key == "pairs":
            pairs = corrupt(pairs, how)
        prefs = pm_birl.Preferences(world, trajs, pairs)
        if key == "beta":
            model = pm_birl.preference_model(world, prefs, beta=scalar)
            return model.compile_logp()({"w": Worlds.W})
        pm_birl.preference_model(world, prefs)
        return worlds.logp_of(worlds.pref_model, preferences=prefs)

    def demonstrate_case(key, how, scalar) -> float:
        w = np.array([1.0, -1.0])
        kw = {"rng": 0}
        if key == "w":
            w = corrupt(w, how)
        elif key == "n_trajectories":
            kw.update(n_trajectories=scalar, horizon=4)
        else:
            kw[key] = scalar
        demos = pm_birl.demonstrate(world, w, **kw).check(world)
        return worlds.logp_of(worlds.models[3], demonstrations=demos)

    @config
    @given(target=st.sampled_from(targets), how=corruptions(), scalar=st.sampled_from(SCALARS))
    def case(target, how, scalar):
        builder, key = target
        _case(tally, "builders", builder, key, how, scalar)
        try:
            if builder in ("from_arrays", "compiled_mdp", "discount"):
                lp = world_case(builder, key, how, scalar)
            elif builder == "boltzmann":
                lp = boltzmann_case(key, how, scalar)
            elif builder == "preference":
                lp = preference_case(key, how, scalar)
            else:
                lp = demonstrate_case(key, how, scalar)
        except PMBirlError:
            tally.add("pm_birl")
            return
        _finite(lp, f"logp of what {builder} accepted ({key}={how}, scalar {scalar})")
        tally.add("finite")

    case()
    return tally.counts


def search_nutpie(worlds: Worlds, config) -> dict:
    """Raw ``compiled.with_data`` of one bad array, then ``nutpie.sample``."""
    import nutpie
    from hypothesis import given
    from hypothesis import strategies as st

    from pm_birl.errors import PMBirlError

    tally = Tally("nutpie")
    model = worlds.models[3]
    compiled = nutpie.compile_pymc_model(model)

    @config
    @given(name=st.sampled_from(BOLTZMANN_DATA), how=corruptions())
    def case(name, how):
        bad = corrupt(worlds.originals[id(model)][name], how)
        _case(tally, "nutpie", name, how)
        try:
            swapped = compiled.with_data(**{name: bad})
        except (ValueError, TypeError, OverflowError):  # nutpie's rank check, numpy's casts
            tally.add("library_refusal")
            return
        try:
            trace = nutpie.sample(swapped, draws=3, tune=3, chains=1, progress_bar=False, seed=1)
        except PMBirlError:
            tally.add("pm_birl")
            return
        except RuntimeError as exc:  # the graph's or the Op's error, its text lost in nutpie
            assert _names(exc, "Logp function returned error"), repr(exc)
            tally.add("sampler_error")
            return
        _finite(trace.posterior["w"].values, f"draws after with_data({name}={how})")
        tally.add("finite")

    case()
    return tally.counts


SEARCHES = {"raw": search_raw, "swap": search_swap, "builders": search_builders,
            "nutpie": search_nutpie}  # fmt: skip


def main(arg: str) -> int:
    """Run the searches ``arg`` names (``mode=max_examples,...``); print their summaries."""
    from hypothesis import HealthCheck, settings

    warnings.simplefilter("ignore")  # the searches check errors; casts of NaN etc. warn
    worlds = Worlds()
    for part in arg.split(","):
        mode, n = part.split("=")
        config = settings(
            derandomize=True,
            max_examples=int(n),
            deadline=None,
            database=None,
            print_blob=False,
            suppress_health_check=list(HealthCheck),
        )
        print("SUMMARY " + json.dumps(SEARCHES[mode](worlds, config)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1]))
