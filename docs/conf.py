"""Sphinx configuration of adaptarm's documentation.

Build (warnings are errors): ``python -m sphinx -W --keep-going -b html docs docs/_build/html``.
Everything the pages need is bundled: MathJax comes from the ``sphinx-mathjax-offline``
package and is served from ``_static/mathjax``; nothing is loaded from the network.
"""

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "_ext"))
sys.path.insert(0, os.path.join(HERE, "..", "src"))

import adaptarm  # noqa: E402

project = "adaptarm"
author = "the adaptarm developers"
copyright = "adaptarm developers"  # noqa: A001
release = adaptarm.__version__
version = ".".join(release.split(".")[:2])

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "sphinx-mathjax-offline",
    "numpydoc",
    "adaptarm_docs",
]

exclude_patterns = ["_build"]
templates_path = []
html_static_path = []
html_theme = "alabaster"
html_theme_options = {"description": "Adaptive control of robot manipulators with unknown "
                                     "actuator gains", "fixed_sidebar": True,
                      "page_width": "1240px", "sidebar_width": "230px"}
html_show_sourcelink = False
# the bundled MathJax (sphinx-mathjax-offline copies it into _static/mathjax)
mathjax_path = "mathjax/tex-chtml.js"

autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": False}
autodoc_member_order = "bysource"
autodoc_typehints = "none"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
nitpicky = False
