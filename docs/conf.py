"""Sphinx configuration of the ibvt-ctrl documentation site (``docs/README``: how to build)."""
from __future__ import annotations

import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "egl")

project = "ibvt-ctrl"
author = "the ibvt-ctrl developers"
extensions = ["myst_nb", "sphinx.ext.autodoc", "numpydoc", "sphinx.ext.mathjax"]
source_suffix = {".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = ["_build", "README.md", "_api.py"]
html_theme = "furo"
html_title = "ibvt-ctrl"
myst_enable_extensions = ["dollarmath"]
myst_heading_anchors = 3
nb_execution_mode = "force"          # the notebook runs at build time
nb_execution_timeout = 600
nb_execution_raise_on_error = True
numpydoc_show_class_members = False
numpydoc_validation_checks = set()
autodoc_default_options = {"members": True, "undoc-members": False}
suppress_warnings = ["myst.header"]


def _escape_bars(app, what, name, obj, options, lines):
    """The docstrings write absolute values as |e_x|; reStructuredText reads |...| as a
    substitution. Escape every bar (the docstrings have no grid tables)."""
    import re

    for i, line in enumerate(lines):
        lines[i] = re.sub(r"(?<!\\)\|", r"\\|", line)


def setup(app):
    app.connect("autodoc-process-docstring", _escape_bars, priority=400)
