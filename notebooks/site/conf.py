"""Sphinx configuration of the course site (built by ``python -m popsan_lite site``).

The site is the README as home page, the notebooks in reading order (executed at teaching
budgets, or at smoke budgets for the fast variant), the course guide and the results in
``notebooks/results/``. Maths is typeset by a MathJax 2 copy served with the site (the
``jupyter-server-mathjax`` package), so the site needs no network to read.
"""
project = "popsan_lite"
author = "The popsan_lite authors"
copyright = "2026, the popsan_lite authors (MIT licence)"
extensions = ["myst_nb"]
exclude_patterns = ["_build", "**/.ipynb_checkpoints", "checkpoints", "**/runs", "README.md"]  # README: included by index.md
suppress_warnings = ["myst.header", "myst.xref_missing"]
myst_enable_extensions = ["dollarmath", "amsmath"]
myst_heading_anchors = 3
myst_update_mathjax = False  # the MathJax 3 settings it would add stop MathJax 2 from typesetting
nb_execution_mode = "off"  # the site command executes the notebooks itself, or reuses executed copies
nb_ipywidgets_js = {}  # progress-bar widgets render as text; no widget JavaScript from a CDN
html_theme = "alabaster"
html_theme_options = {"page_width": "1100px", "sidebar_width": "230px"}
html_static_path = ["_static"]
mathjax_path = "mathjax/MathJax.js?config=TeX-AMS-MML_HTMLorMML-full"  # MathJax 2, served with the site
mathjax2_config = {"tex2jax": {"inlineMath": [["\\(", "\\)"]], "displayMath": [["\\[", "\\]"]],
                               "processEscapes": True}, "showMathMenu": False, "messageStyle": "none",
                    # the fonts this MathJax copy carries (as the classic Jupyter notebook configured it)
                    "HTML-CSS": {"availableFonts": ["STIX-Web"], "preferredFont": "STIX-Web", "webFont": "STIX-Web",
                                 "imageFont": None}}
html_title = "popsan_lite: spiking reinforcement learning, a course"
