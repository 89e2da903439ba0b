"""Sphinx configuration of twrctl's documentation site.

Build (from the repository's root, warnings are errors, as .ci/run builds it):

    python -m sphinx -W --keep-going -b html docs docs/_build/html

Why Sphinx: the pages are Markdown (MyST), the API reference is rendered from the
numpydoc docstrings the package is written in (numpydoc, as numpy, scipy and
python-control render theirs), and sphinx-gallery runs the examples in
``docs/examples/`` at build time and shows their figures and printed output.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MPLBACKEND", "Agg")

import twrctl  # noqa: E402

project = "twrctl"
author = "the twrctl authors"
copyright = "2026, the twrctl authors (MIT licence)"
release = version = twrctl.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
exclude_patterns = ["_build", "examples"]  # examples/: sphinx-gallery reads them
myst_heading_anchors = 3  # page.md#a-heading links
myst_enable_extensions = ["dollarmath"]
# a heading-level jump inside a page (a page's sections are moved in whole) is no error
suppress_warnings = ["myst.header"]
highlight_language = "none"  # blocks without a language are shown as typed

# API reference: numpydoc renders the docstrings; autodoc imports the package
autodoc_default_options = {"members": False}
autodoc_typehints = "none"  # the numpydoc Parameters say the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

# sphinx-gallery: every docs/examples/plot_*.py runs at build time, figures captured
sphinx_gallery_conf = {
    "examples_dirs": "examples",
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "abort_on_example_error": True,
    "image_scrapers": ("matplotlib",),
}

html_theme = "pydata_sphinx_theme"
html_title = f"twrctl {version}"
html_theme_options = {"navigation_depth": 2, "show_toc_level": 2}
html_static_path: list[str] = []
