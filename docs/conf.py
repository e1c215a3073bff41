"""Sphinx configuration of the cpm documentation.

Build (warnings are errors; the tutorials run on every build):
    python -m sphinx -W --keep-going -b html docs docs/_build/html

The site works offline: MathJax is served from the site itself (the
sphinx-mathjax-offline package's copy, a docs extra), and the build fails when a page
loads a script from another site (`cpm_docs.check_offline`).
"""

from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path

DOCS = Path(__file__).resolve().parent
REPO = DOCS.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(DOCS / "_ext"))
os.environ.setdefault("MPLBACKEND", "Agg")

project = "cpm"
author = "the cpm authors"
copyright = "the cpm authors"
release = "0.1.0"

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx_autodoc_typehints",
    "sphinx.ext.mathjax",
    "sphinx-mathjax-offline",  # sets mathjax_path to the copy it adds to _static/mathjax
    "sphinx.ext.viewcode",
    "sphinxarg.ext",
    "sphinx_gallery.gen_gallery",
    "cpm_docs",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "tutorials", "**/*.ipynb"]
# Option names (--machine) and quotes stay as typed, not typographic dashes.
smartquotes = False
html_theme = "furo"
html_title = "cpm"
html_static_path = ["_static"]
html_css_files = ["cpm.css"]  # wide tables scroll

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

# API reference: members from each module's __all__, in source order, with type hints.
autodoc_default_options = {"members": True, "member-order": "bysource"}
autodoc_typehints = "description"
autodoc_preserve_defaults = True
typehints_use_signature = False
always_document_param_types = False
napoleon_google_docstring = True
napoleon_numpy_docstring = False

# Tutorials: every script in docs/tutorials runs on every build; an error fails it.
sphinx_gallery_conf = {
    "examples_dirs": "tutorials",
    "gallery_dirs": "auto_tutorials",
    "filename_pattern": r".*\.py$",
    "abort_on_example_error": True,
    "only_warn_on_example_error": False,
    "within_subsection_order": "FileNameSortKey",
    "download_all_examples": False,
    "remove_config_comments": True,
    "matplotlib_animations": False,
    "image_scrapers": ("cpm_docs.figure_scraper", "matplotlib"),
    "show_memory": False,
    # The timing pages load jQuery and DataTables from other sites: not written.
    "write_computation_times": False,
    "capture_repr": ("_repr_html_",),
}

# sphinx-autodoc-typehints calls an API that Sphinx 10 removes; the notice is the
# plug-in's, not the documentation's (Sphinx's own warnings stay errors).
warnings.filterwarnings(
    "ignore", message=".*set_application.* is deprecated", module="sphinx_autodoc_typehints"
)
