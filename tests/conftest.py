"""Fixtures shared by the test modules."""
import tempfile
from pathlib import Path

import pytest


@pytest.fixture
def read_only_dir(tmp_path):
    """A folder that exists and that this process cannot write: a folder with its write bits taken away,
    or, for a user whom the mode bits do not stop (root), ``/proc/self``, which no one can write."""
    folder = tmp_path / "read_only"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        with tempfile.TemporaryFile(dir=folder):
            writable = True
    except OSError:
        writable = False
    yield Path("/proc/self") if writable else folder
    folder.chmod(0o755)
