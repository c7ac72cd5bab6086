"""Sphinx configuration of the mavquad site (``make docs``; tests/test_docs.py builds it too).

Offline by design: no intersphinx, no math from a CDN, nothing fetched while building. The API
reference documents each public name under its top-level name (``sitl_bridge.fly_design``,
``mavquad.make_design``), never under the internal module that defines it, since those move.
"""

from __future__ import annotations

import sys
from pathlib import Path

# the packages beside docs/ (also importable from an installed venv)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mavquad  # noqa: E402
import sitl_bridge  # noqa: E402

project = "mavquad"
author = "the mavquad developers"
copyright = "2026, the mavquad developers"  # noqa: A001
release = version = mavquad.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "numpydoc",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]
templates_path = ["_templates"]

# MyST: heading anchors (``page.md#a-section``) for the links between the guides
myst_heading_anchors = 3
myst_enable_extensions = ["colon_fence"]

# autodoc / autosummary: one generated page per public name (docs/reference/generated/,
# git-ignored), the names resolved through each package's lazy module ``__getattr__``
autosummary_generate = True
autosummary_imported_members = True
autodoc_default_options = {"member-order": "bysource"}
autodoc_typehints = "signature"
autodoc_preserve_defaults = True

# numpydoc: the Parameters / Returns / Raises sections; the members of a class are documented
# by autodoc on its page, so numpydoc's own member tables would list them twice
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

html_theme = "furo"
html_title = f"mavquad {release}"
html_static_path: list[str] = []
html_last_updated_fmt = None
html_copy_source = False

#: the public names the reference must cover (tests/test_docs.py checks the pages)
PUBLIC = {
    "sitl_bridge": [n for n in sitl_bridge.__all__ if n != "__version__"],
    "mavquad": [n for n in mavquad.__all__ if n != "__version__"],
}
