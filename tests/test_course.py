"""The course manifest (notebooks/course.toml) against every place that knows the course's shape: the
notebooks, the checkers' registry, the reference solutions, the Think! answer key, the lab plan, the
README's notebook table, the course guide's counts and the wheel. No other test counts notebooks,
exercises or questions."""
import importlib.util
import re
from pathlib import Path

import nbformat
import pytest

from popsan_lite.course import exercises as ex
from popsan_lite.course import manifest
from popsan_lite.course.grading import exercise_cells, solution_source
from popsan_lite.errors import UsageError

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"
COURSE = manifest.load(NOTEBOOKS)


def _instructor(name):
    spec = importlib.util.spec_from_file_location(name, NOTEBOOKS / "instructor" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_manifest_lists_every_notebook_once_in_reading_order_with_its_heading():
    assert [nb.file for nb in COURSE] == sorted(p.name for p in NOTEBOOKS.glob("[0-9][0-9]_*.ipynb"))
    for nb in COURSE:
        first = nbformat.read(NOTEBOOKS / nb.file, as_version=4).cells[0].source.splitlines()[0]
        assert first == f"# {nb.heading}", (nb.file, first)


@pytest.mark.parametrize("nb", COURSE, ids=lambda nb: nb.number)
def test_each_notebooks_exercises_and_think_questions_are_the_manifests(nb):
    notebook = nbformat.read(NOTEBOOKS / nb.file, as_version=4)
    assert tuple(exercise_cells(notebook)) == nb.exercises  # the exercise cells, in order
    tagged = sum("exercise" in c.metadata.get("tags", []) for c in notebook.cells)
    assert tagged == len(nb.exercises)
    for name in nb.exercises:
        assert solution_source(name).strip()  # its reference solution exists
    assert len(_instructor("think_key").questions(NOTEBOOKS / nb.file)) == nb.think


def test_the_checkers_registry_is_the_manifests_exercises():
    assert sorted(ex.CHECKERS) == sorted(manifest.exercises(COURSE))
    assert set(ex.TWINS) <= set(ex.CHECKERS)


def test_the_lab_plan_takes_its_notebooks_from_the_manifest_and_covers_every_week():
    plan = _instructor("make_labs").plan()
    weeks = {w["week"]: w for w in plan["weeks"]}
    assert {nb.week for nb in COURSE} <= set(weeks), "a notebook's week has no entry in lab_plan.toml"
    for nb in COURSE:
        assert nb.number in weeks[nb.week]["lab" if nb.taught == "lab" else "homework_notebooks"]


def test_the_readme_table_and_the_course_guide_counts_follow_the_manifest():
    readme = (ROOT / "README.md").read_text()
    linked = re.findall(r"^\| \[`(\d\d_\w+)`\]\(notebooks/\1\.ipynb\) \|", readme, re.M)
    assert linked == [nb.file.removesuffix(".ipynb") for nb in COURSE]
    guide = " ".join((NOTEBOOKS / "course.md").read_text().split())
    assert f"The {len(manifest.exercises(COURSE))} coding exercises" in guide
    assert f"answers all {sum(nb.think for nb in COURSE)}" in guide


def test_the_wheel_ships_the_manifest():
    import tomllib
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    assert manifest.MANIFEST in data["popsan_lite.notebooks"]


@pytest.mark.parametrize("text, message", [
    ("[[notebook]]\nnumber = \"01\"\n", "notebook entry 1 lacks or mistypes 'file'"),
    ('[[notebook]]\nnumber = "01"\nfile = "01_a.ipynb"\ntitle = "A"\nweek = 1\ntaught = "lecture"\nexercises = []\n'
     'think = 4\n', "is taught 'lecture'; use one of lab, homework"),
    ('[[notebook]]\nnumber = "02"\nfile = "02_a.ipynb"\ntitle = "A"\nweek = 1\ntaught = "lab"\nexercises = ["01.x"]\n'
     'think = 4\n', "file and exercises must start with its number"),
    ("number = 1\n", "is not a course manifest"),
    ("[[notebook\n", "is not a course manifest"),
])
def test_a_malformed_manifest_is_one_sentence(tmp_path, text, message):
    (tmp_path / manifest.MANIFEST).write_text(text)
    with pytest.raises(UsageError, match=re.escape(message)):
        manifest.load(tmp_path)
    with pytest.raises(UsageError, match="is missing: the course manifest lies beside the notebooks"):
        manifest.load(tmp_path / "nowhere")
