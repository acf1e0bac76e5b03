"""Sphinx configuration of the course site (built by ``python -m popsan_lite site``).

The site is the README as home page, the notebooks in reading order (executed at teaching
budgets, or at smoke budgets for the fast variant), the course guide and the results in
``notebooks/results/``. It uses sphinx-book-theme, the theme of Jupyter Book: a wide reading
column, a table of contents per page, and on every notebook page a button that downloads the
notebook and, where the site knows the repository that holds it (``site --repository``, passed
here as ``POPSAN_SITE_REPOSITORY``), a button that opens it in Google Colab. Maths is typeset by a
MathJax 2 copy served with the site (the ``jupyter-server-mathjax`` package), so the site needs no
network to read.
"""
import os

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
html_theme = "sphinx_book_theme"
repository = os.environ.get("POPSAN_SITE_REPOSITORY", "").rstrip("/")
html_theme_options = {
    "use_download_button": True,  # every page: download its source (the notebook, for a notebook page)
    "use_fullscreen_button": False,
    "home_page_in_toc": True,
    "show_toc_level": 2,
    "navigation_with_keys": False,
}
if repository:  # "open in Colab" needs the notebook on GitHub: Colab opens github/OWNER/REPO/blob/BRANCH/PATH
    html_theme_options.update({
        "repository_url": repository,
        "repository_branch": os.environ.get("POPSAN_SITE_BRANCH", "main"),
        "path_to_docs": "",  # the site's notebooks/NN_*.ipynb are the repository's notebooks/NN_*.ipynb
        "use_repository_button": True,
        "launch_buttons": {"colab_url": "https://colab.research.google.com"},
    })
html_context = {"default_mode": "light"}  # without it the theme's script logs an error for an empty mode
html_static_path = ["_static"]
html_css_files = ["course.css"]  # wrap long code and output lines instead of scrolling them sideways
mathjax_path = "mathjax/MathJax.js?config=TeX-AMS-MML_HTMLorMML-full"  # MathJax 2, served with the site
mathjax2_config = {"tex2jax": {"inlineMath": [["\\(", "\\)"]], "displayMath": [["\\[", "\\]"]],
                               "processEscapes": True}, "showMathMenu": False, "messageStyle": "none",
                    # the fonts this MathJax copy carries (as the classic Jupyter notebook configured it)
                    "HTML-CSS": {"availableFonts": ["STIX-Web"], "preferredFont": "STIX-Web", "webFont": "STIX-Web",
                                 "imageFont": None}}
html_title = "popsan_lite: spiking reinforcement learning, a course"
nb_render_markdown_format = "myst"  # Markdown outputs (a results table) render with MyST, which has tables
