"""Sphinx configuration of the butterfly-robot documentation site.

Build (from the repository root)::

    python -m sphinx -W --keep-going -b html docs docs/_build/html

The Markdown pages in this folder are the source (MyST); the API reference lists each
room's ``__all__`` (``docs/api/``, checked by ``tests/test_docs_api.py``); the CLI
reference is generated from the argument parser (``docs/_ext/cli_reference.py``); the
gallery runs the scripts of ``examples/`` with small settings (``gallery_argv`` below);
the tutorial notebook is executed by myst-nb. docs/decisions.md, "The documentation
site", says why each tool.
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE / "_ext"))
if (ROOT / "src").is_dir():
    sys.path.insert(0, str(ROOT / "src"))
# The gallery and the plot directive draw without a display (they choose Agg); the
# notebook's kernel keeps its inline backend.

from gallery_settings import GALLERY_PATTERN, IGNORE_PATTERN  # noqa: E402

import butterfly_robot  # noqa: E402

project = "butterfly-robot"
author = "butterfly-robot contributors"
copyright = "butterfly-robot contributors"
release = butterfly_robot.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_nb",
    "gallery_docstrings",
    "sphinx_gallery.gen_gallery",
    "matplotlib.sphinxext.plot_directive",
    "cli_reference",
]

source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
root_doc = "index"
templates_path = ["_templates"]
exclude_patterns = [
    "_build",
    "Thumbs.db",
    ".DS_Store",
    # The package index's description (pyproject.toml `readme`), not a page of the site.
    "package_description.md",
    "gallery/*.ipynb",
    "gallery/*.py",
    "gallery/*.zip",
    "gallery/*.json",
    "gallery/*.md5",
]

# --- autodoc / autosummary / numpydoc -----------------------------------------------
autosummary_generate = True
autosummary_imported_members = True
autodoc_default_options = {"member-order": "bysource"}
autodoc_typehints = "none"  # numpydoc's Parameters sections carry the types
numpydoc_show_class_members = False  # the class template lists the members itself
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

# --- MyST / myst-nb -----------------------------------------------------------------
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
nb_execution_mode = "force"  # the tutorial runs at every build
nb_execution_timeout = 300
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_merge_streams = True

# --- sphinx-gallery -----------------------------------------------------------------
sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples"),
    "gallery_dirs": "gallery",
    "filename_pattern": GALLERY_PATTERN,
    "ignore_pattern": IGNORE_PATTERN,
    "reset_argv": "gallery_settings.reset_argv",
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "plot_gallery": "True",
    "abort_on_example_error": False,
    "only_warn_on_example_error": False,
    "capture_repr": (),
    "matplotlib_animations": False,
    "show_memory": False,
}

# --- matplotlib plot directive (the figures of the Markdown pages) ------------------
plot_include_source = False
plot_html_show_source_link = False
plot_html_show_formats = False
plot_formats = [("png", 110)]
plot_working_directory = str(ROOT)
plot_basedir = str(HERE)  # `{plot} figures/x.py` is docs/figures/x.py from any page

# --- HTML ---------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"butterfly-robot {release}"
html_static_path: list[str] = []
html_theme_options = {
    "navigation_depth": 2,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
}
html_show_sourcelink = False
