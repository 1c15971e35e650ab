"""Sphinx configuration of pm_birl's documentation site.

Build (warnings are errors, as in ``.ci/run``)::

    .venv/bin/python -m sphinx -W --keep-going -b html docs docs/_build/html

The user guides are the Markdown files of ``docs/`` (MyST), the notebooks are rendered
from their stored outputs (``nb_execution_mode = "off"``: ``scripts/execute_notebooks.py``
runs them), and the API reference is written by ``docs/api/generate.py`` from every public
module's ``__all__`` before the sources are read.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))  # pm_birl from this checkout, installed or not
sys.path.insert(0, str(DOCS / "api"))

# Importing the API pulls in matplotlib (plotting modules): never open a window.
os.environ.setdefault("MPLBACKEND", "Agg")

from generate import write_pages  # noqa: E402

import pm_birl  # noqa: E402

write_pages()

project = "pm_birl"
author = "pm_birl developers"
copyright = "2026, pm_birl developers"
release = version = pm_birl.__version__

extensions = [
    "myst_nb",  # Markdown (MyST) and notebooks; includes myst_parser
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.viewcode",
    "numpydoc",
]

source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
root_doc = "index"
exclude_patterns = ["_build", "api/generate.py", "**/.ipynb_checkpoints"]

# --- MyST and notebooks ---------------------------------------------------------------
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3  # [text](page.md#a-heading) links resolve
nb_execution_mode = "off"  # rendered from the stored outputs; the test suite executes them
nb_merge_streams = True
nb_output_stderr = "show"
# rich's progress bars store an ipywidgets view next to their text; render the text
nb_mime_priority_overrides = [("html", "application/vnd.jupyter.widget-view+json", None)]

# --- API reference ---------------------------------------------------------------------
autosummary_generate = False  # the pages are written by api/generate.py
autodoc_default_options = {"member-order": "bysource"}
autodoc_typehints = "none"  # numpydoc's Parameters sections carry the types and shapes
autodoc_inherit_docstrings = False
numpydoc_show_class_members = False  # autodoc's :members: documents them
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

# --- HTML ------------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"pm_birl {release}"
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
}
html_static_path: list[str] = []
