"""Every ``popsan_lite.`` path named in the teaching text (the notebooks, the course guide, the
READMEs under notebooks/ and the README) resolves: the module imports and the attribute exists, so
a re-layering cannot strand a student with a ModuleNotFoundError."""
import importlib
import json
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PATH = re.compile(r"\bpopsan_lite((?:\.[A-Za-z_][A-Za-z0-9_]*)+)")


def texts():
    for nb in sorted((REPO / "notebooks").glob("*.ipynb")):
        yield nb.name, "\n".join("".join(c["source"]) for c in json.loads(nb.read_text())["cells"])
    for md in [REPO / "README.md", *sorted((REPO / "notebooks").rglob("*.md"))]:
        yield str(md.relative_to(REPO)), md.read_text()


def resolves(dotted: str) -> bool:
    """The longest importable module prefix, then attributes for the rest."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for name in parts[cut:]:
            if not hasattr(obj, name):
                return False
            obj = getattr(obj, name)
        return True
    return False


REFERENCES = sorted({(where, "popsan_lite" + m.group(1)) for where, text in texts() for m in PATH.finditer(text)})


def test_the_teaching_text_names_the_package_at_all():
    assert len(REFERENCES) > 20


@pytest.mark.parametrize("where, dotted", REFERENCES, ids=[f"{w}:{d}" for w, d in REFERENCES])
def test_every_named_path_resolves(where, dotted):
    assert resolves(dotted), f"{where} names {dotted}, which does not exist"


def test_the_check_catches_a_stale_path():
    assert not resolves("popsan_lite.neurons") and not resolves("popsan_lite.snn.neurons.no_such_thing")
    assert resolves("popsan_lite.snn.neurons.spike") and resolves("popsan_lite.rl.evaluation.held_out_seeds")
