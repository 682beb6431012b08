"""Sphinx configuration of the jaxvis documentation (MyST Markdown, autodoc, furo).

    pip install -e '.[docs]' && sphinx-build -W -b html docs docs/_build/html

The command reference, the config keys, the presets and the API reference are generated from
the code at build time by ``docs/_ext/`` (no network); ``tests/test_docs_build.py`` runs this
build with warnings as errors.
"""

from __future__ import annotations

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS / "_ext"))
sys.path.insert(0, str(DOCS.parent))  # the checkout's jaxvis, installed or not

import jaxvis  # noqa: E402

project = "jaxvis"
author = "the jaxvis authors"
copyright = "the jaxvis authors, MIT license"  # noqa: A001 - Sphinx's name
release = version = jaxvis.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "jaxvis_docs",
]
source_suffix = {".md": "markdown"}
root_doc = "index"
# docs/runs/ and docs/results/ hold run directories and report files: data that the pages
# include or link, not pages of their own.
exclude_patterns = ["_build", "runs/**", "results/**", "_ext/**"]

myst_enable_extensions = ["colon_fence", "dollarmath"]
myst_heading_anchors = 4  # GitHub's anchors: [text](protocol.md#4-checkpoints-and-resume)

# The code's docstrings are Google style (Args:, Returns:, Raises:, Attributes:).
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_ivar = True  # Attributes: as fields, so a NamedTuple's fields are not listed twice
autodoc_member_order = "bysource"
autodoc_inherit_docstrings = False  # gymnasium's Env.step docstring is not ours to render
autodoc_typehints = "signature"
autodoc_default_options = {"show-inheritance": False}
autosummary_generate = False  # the API pages list their members (docs/_ext): no stub files

html_theme = "furo"
html_title = f"jaxvis {release}"
html_static_path: list[str] = []
