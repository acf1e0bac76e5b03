"""Where the course material lies: the one place every course module finds the notebooks, their
solutions, the shipped checkpoints and the committed results.

They live in the repository's ``notebooks/`` folder, beside the package. ``POPSAN_LITE_NOTEBOOKS``
names another copy of that folder (a course's own checkout, say); the default is the folder beside
the package, as in an editable install (``pip install -e .``).
"""
from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]  # the checkout the package was installed from (editable)
NOTEBOOKS = Path(os.environ.get("POPSAN_LITE_NOTEBOOKS") or REPO / "notebooks")
SOLUTIONS = NOTEBOOKS / "solutions"
CHECKPOINTS = NOTEBOOKS / "checkpoints"
RESULTS = NOTEBOOKS / "results"
README = REPO / "README.md"
