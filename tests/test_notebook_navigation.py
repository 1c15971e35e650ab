"""Execute notebooks/02_navigation_behaviours.ipynb at a small size (mirrors test_notebooks.py).

The notebook reads its sizes from ``PM_BIRL_NB_*`` environment variables; the kernel
inherits the small values set here. A check cell appended in memory asserts on its results
and prints them as JSON.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

NOTEBOOK = Path(__file__).resolve().parent.parent / "notebooks" / "02_navigation_behaviours.ipynb"
SMALL_SIZES = {
    "PM_BIRL_NB_SEEDS": "1",
    "PM_BIRL_NB_MAX_VERTICES": "60",
    "PM_BIRL_NB_ITERATIONS": "2",
}
RESULT_MARK = "PM_BIRL_NB_RESULT "
CHECK = f"""
import json as _json, sys as _sys
assert len(runs) == len(CASES) * SEEDS
assert list(table.columns[:4]) == ["behaviour", "seed", "cosine", "closest"]
assert (table["n_vertices"] <= MAX_VERTICES).all()
assert all(-1.0 <= c <= 1.0 for c in results["median_cosine"].values())
assert set(results["matched"]) == {{b for b, _ in CASES}}
_result = {{"executable": _sys.executable, "n_runs": len(runs), **results}}
print({RESULT_MARK!r} + _json.dumps(_result))
"""


def test_navigation_notebook_executes(tmp_path, monkeypatch):
    monkeypatch.setenv("JUPYTER_PLATFORM_DIRS", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    for key, value in SMALL_SIZES.items():
        monkeypatch.setenv(key, value)
    import nbclient
    import nbformat

    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    for i, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            assert not cell.outputs, f"cell {i} has stored outputs; clear them"
    nb.cells.append(nbformat.v4.new_code_cell(CHECK))
    client = nbclient.NotebookClient(
        nb, kernel_name="python3", timeout=600, resources={"metadata": {"path": str(tmp_path)}}
    )
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as exc:
        pytest.fail(f"{NOTEBOOK.name} failed:\n{exc}")
    for out in nb.cells[-1].get("outputs", []):
        if out.get("output_type") == "stream" and out.get("name") == "stdout":
            for line in out["text"].splitlines():
                if line.startswith(RESULT_MARK):
                    result = json.loads(line[len(RESULT_MARK) :])
                    assert result["executable"] == sys.executable
                    assert result["n_runs"] == 4
                    return
    pytest.fail("the check cell printed no result")
