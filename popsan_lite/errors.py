"""``UsageError``: a mistake in what the user asked for. Every layer raises it; the command line
(``cli.main``) and Jupyter print it as one sentence, never a traceback."""
from __future__ import annotations


class UsageError(ValueError):
    """A mistake in what the user asked for; the command line prints it as one sentence, and so
    does Jupyter (IPython shows ``_render_traceback_`` in place of the traceback)."""

    def _render_traceback_(self) -> list[str]:
        return [f"{type(self).__name__}: {self}"]
