"""Sphinx configuration of the qpcontrol book: the teaching notebooks, a preface, the errata and the API reference.

Build (from the repository root; the `docs` extra installs the tools):

    python -m sphinx -W --keep-going -b html docs/book docs/_build/book

Sphinx 9 with MyST-NB reads the jupytext ``py:percent`` sources of ``notebooks/`` directly (through the symbolic
link ``docs/book/notebooks``), executes each in a fresh kernel, and fails the build (``-W``) on a cell error, any
output on stderr (warnings included: the kernel runs with ``PYTHONWARNINGS=default``) and any Sphinx warning.
MathJax comes from ``sphinx-mathjax-offline`` and is copied into the site, so the pages need no network.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

# the kernels inherit this process's environment: every warning shown, so that any warning a cell raises
# reaches its stderr and fails the build; matplotlib's inline backend (a non-interactive one warns on show()).
os.environ["PYTHONWARNINGS"] = "default"
os.environ.pop("MPLBACKEND", None)

project = "qpcontrol — the notes as a book"
author = "qpcontrol developers"
copyright = "qpcontrol developers"  # noqa: A001 (Sphinx's name)

extensions = [
    "myst_nb",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx-mathjax-offline",
    "qpc_book",
]

root_doc = "index"
exclude_patterns = ["_build", "**/.ipynb_checkpoints", "conf.py", "_ext"]  # .py files are notebooks here
# only the numbered jupytext sources of notebooks/ are pages: their paired .ipynb (the same cells) and any
# helper module there are not.
exclude_patterns += [
    f"notebooks/{p.name}" for p in sorted((HERE / "notebooks").iterdir())
    if not (p.suffix == ".py" and p.name[:2].isdigit() and p.name[2] == "_")
]

# ---- notebooks (MyST-NB) ------------------------------------------------------------------------------------
nb_custom_formats = {".py": ["jupytext.reads", {"fmt": "py:percent"}]}
nb_execution_mode = os.environ.get("QPCONTROL_BOOK_EXECUTION", "force")  # "cache" reuses unchanged notebooks
nb_execution_raise_on_error = True
nb_execution_timeout = 120  # seconds per cell
nb_execution_in_temp = False  # run in notebooks/, as Jupyter and the tests do
nb_output_stderr = "severe"  # any stderr output (a warning included) is an error of the build
nb_execution_show_tb = True
myst_enable_extensions = ["dollarmath", "amsmath"]
myst_heading_anchors = 3  # GitHub's heading anchors (#section-1), which the notebooks' errata links use

# ---- API reference ---------------------------------------------------------------------------------------
autodoc_member_order = "bysource"
autodoc_typehints = "signature"  # the docstrings' Parameters sections describe each argument
autodoc_class_signature = "separated"
autodoc_default_options = {"members": True, "show-inheritance": True}
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False
# types as written ("ndarray, shape (n, m)"), not cross-references: every word of a type would otherwise be
# looked up, and `n`, `m`, `shape` are attributes of many classes.
napoleon_use_param = False

# ---- HTML --------------------------------------------------------------------------------------------------
html_theme = "furo"
html_title = "qpcontrol book"
html_static_path = ["_static"]
html_css_files = ["qpc-book.css"]
html_show_sourcelink = True
html_copy_source = True
mathjax_path = "mathjax/tex-chtml.js"  # copied into _static/ by sphinx-mathjax-offline: no CDN
