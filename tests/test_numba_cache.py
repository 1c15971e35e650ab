"""pm_birl's kernels are cached by numba in one user-wide folder per version of their source."""

import os
import subprocess
import sys
import textwrap

import pm_birl._numba_cache as nc
from pm_birl.planning import kernels


def test_pm_birl_kernels_use_the_versioned_user_folder():
    impl = kernels.greedy._cache._impl
    assert isinstance(impl.locator, nc.KernelCacheLocator)
    path = impl.locator.get_cache_path()
    assert path.startswith(str(nc.cache_root() / nc.kernel_digest()))
    assert impl.locator.get_source_stamp() == nc.kernel_digest()


def test_functions_outside_pm_birl_keep_numbas_locators(tmp_path):
    src = tmp_path / "mod.py"
    src.write_text("def f(x):\n    return x\n")
    ns = {}
    exec(compile(src.read_text(), str(src), "exec"), ns)
    assert nc.KernelCacheLocator.from_function(ns["f"], str(src)) is None
    assert nc.KernelCacheLocator.from_function(ns["f"], "<string>") is None


def test_the_digest_covers_every_numba_module():
    """Editing any module that imports numba moves every kernel to a new folder."""
    digest = nc.kernel_digest()
    assert len(digest) == 16
    sources = [p for p in nc.PACKAGE.rglob("*.py") if b"import numba" in p.read_bytes()]
    assert {p.name for p in sources} >= {"kernels.py", "evaluation.py", "policy_cache.py"}


def test_a_fresh_cache_root_is_filled_once_and_then_reused(tmp_path):
    env = {**os.environ, "PM_BIRL_NUMBA_CACHE": str(tmp_path)}
    code = textwrap.dedent(
        """
        import numpy as np
        from pm_birl.planning import kernels
        import pm_birl
        world = pm_birl.GridWorld(size=3, n_features=2, seed=0)
        kernels.greedy(world.mdp.arrays, np.zeros((9, 4)))
        print(len(kernels.greedy.stats.cache_hits), len(kernels.greedy.stats.cache_misses))
        """
    )
    runs = [
        subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
        ).stdout.split()
        for _ in range(2)
    ]
    assert runs[0] == ["0", "1"]  # compiled and saved under tmp_path
    assert runs[1] == ["1", "0"]  # loaded from there
    assert any(tmp_path.rglob("kernels.greedy-*.nbi"))
