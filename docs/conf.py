"""Sphinx configuration of the sb3-demaddpg documentation (``make docs``)."""

from __future__ import annotations

import os
import sys

DOCS = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(DOCS)
# The checkout's own sources, not whatever an installed copy holds: sb3_demaddpg at the root, uav_cluster under envs/
sys.path[:0] = [ROOT, os.path.join(ROOT, "envs")]

from sb3_demaddpg.version import __version__  # noqa: E402

project = "sb3-demaddpg"
author = "sb3-demaddpg contributors"
copyright = "sb3-demaddpg contributors"
version = release = __version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
    "sphinx_rtd_theme",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]
root_doc = "index"

# MyST: anchors for headings down to ###, so that [text](page.md#a-heading) links resolve (and fail when they do not)
myst_heading_anchors = 3
myst_enable_extensions = ["colon_fence"]

# autodoc: the public API only; the optional extras (setup.cfg's extras_require) are mocked where a module imports them
autodoc_mock_imports = ["clarabel", "cvxpy", "mpe2", "networkx", "optuna", "pygame", "ray", "rl_zoo3", "seaborn", "sqlalchemy"]
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": True}
autoclass_content = "class"

html_theme = "sphinx_rtd_theme"
html_title = f"sb3-demaddpg {version}"
html_static_path: list[str] = []
