"""Importing the Ops compiles no numba code: the cfuncs are built on first use (disk-cached)."""

import subprocess
import sys
import textwrap

_SCRIPT = textwrap.dedent(
    """
    import numba.core.ccallback as cc
    import numba.core.dispatcher as dispatcher

    compiled = []

    def recording(cls):
        original = cls.compile

        def compile(self, *args, **kwargs):
            name = getattr(self, "py_func", None) or getattr(self, "_pyfunc", None)
            compiled.append(f"{name.__module__}.{name.__qualname__}")
            return original(self, *args, **kwargs)

        cls.compile = compile

    recording(cc.CFunc)
    recording(dispatcher.Dispatcher)

    import pm_birl.ops
    from pm_birl.ops import policy_cache

    ours = [c for c in compiled if c.startswith("pm_birl")]
    assert not ours, ours
    policy_cache.register_symbol()  # first use: now the entry point is built
    assert any("_solve_c" in c for c in compiled), compiled
    print("ok")
    """
)


def test_import_pm_birl_ops_compiles_nothing():
    out = subprocess.run(
        [sys.executable, "-c", _SCRIPT], capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().endswith("ok")
