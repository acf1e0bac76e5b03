"""The grader grades the student's own functions: a blank submission scores zero, a right one full
marks, a partly right one its part, a hard-coded parameter loses its point; bad input is one sentence."""
import csv
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest

from popsan_lite.course.grading import exercise_cells, grade_folder, hand_in, solution_source

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
GRADED = ("01_lif_neuron.ipynb", "04_popsan_td3_ddpg.ipynb")
WRONG_LIMIT = '''import torch


def target_action(mu_targ, noise, sigma, c, limit):
    return (mu_targ + (sigma * noise).clamp(-c, c)).clamp(-1.0, 1.0)  # Pendulum's bounds are +-2
'''


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    root = tmp_path_factory.mktemp("submitted")
    for student in ("blank", "partial", "right"):
        (root / student).mkdir()
    for name in GRADED:
        nb = nbformat.read(NOTEBOOKS / name, as_version=4)
        cells = exercise_cells(nb)
        nbformat.write(nb, root / "blank" / name)
        nbformat.write(hand_in(nb, {n: solution_source(n) for n in cells}), root / "right" / name)
        partial = {"01.lif_step": solution_source("01.lif_step")} if name.startswith("01") else {
            "04.td3_target": solution_source("04.td3_target"), "04.target_action": WRONG_LIMIT}
        nbformat.write(hand_in(nb, partial), root / "partial" / name)
    return root, grade_folder(root, seed=4242, out=root / "out")


def test_blank_scores_zero_right_scores_full_marks(graded):
    root, result = graded
    assert result["exercises"] == ["01.firing_count", "01.lif_step", "04.target_action", "04.td3_target"]
    rows = {r["student"]: r for r in csv.DictReader(open(root / "out" / "grades.csv"))}
    assert (rows["blank"]["total"], rows["right"]["total"], rows["right"]["out_of"]) == ("0", "4", "4")
    assert rows["partial"]["total"] == "2"  # lif_step and td3_target; firing_count is left undone
    marks = result["students"]["blank"]
    assert all(points == 0 and "not done yet" in why for points, why in marks.values())


def test_a_hard_coded_bound_loses_its_point_with_the_reason(graded):
    _, result = graded
    points, why = result["students"]["partial"]["04.target_action"]
    assert points == 0 and "limit is fixed at 1.0" in why
    feedback = list(csv.DictReader(open(graded[0] / "out" / "feedback.csv")))
    assert {"student": "partial", "exercise": "04.target_action", "points": "0", "feedback": why} in feedback


def test_a_submission_that_does_not_run_costs_only_its_own_points(tmp_path):
    nb = nbformat.read(NOTEBOOKS / GRADED[0], as_version=4)
    broken = hand_in(nb, {"01.lif_step": "def lif_step(c, v, o_prev, inp)\n    return c\n",  # no colon
                          "01.firing_count": solution_source("01.firing_count")})
    (tmp_path / "s").mkdir()
    nbformat.write(broken, tmp_path / "s" / GRADED[0])
    marks = grade_folder(tmp_path, seed=1)["students"]["s"]
    assert marks["01.lif_step"][0] == 0 and "SyntaxError" in marks["01.lif_step"][1]


def test_the_grade_command_says_what_is_wrong_in_one_sentence(tmp_path):
    for args, message in ((["grade", str(tmp_path / "none"), "--seed", "1"], "is not a folder"),
                          (["grade", str(tmp_path), "--seed", "1"], "holds no student folders")):
        proc = subprocess.run([sys.executable, "-m", "popsan_lite", *args], capture_output=True, text=True)
        assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr
