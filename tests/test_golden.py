"""Same seed, same ``progress.csv`` as the recorded golden runs, on any x86-64 machine.

The five cases (TD3-PopSAN, DDPG-PopSAN with probabilistic encoding, SAC with both actors and
PPO-PopSAN, on Pendulum-v1: classic control, so no MuJoCo release can shift them) run in a child
process with every CPU dispatch pinned to what any x86-64 CPU has (``golden/pinned_run.py`` says
which and why); the comparison is exact: the four decimals ``progress.csv`` keeps, and a digest of the final
policy's weights. The same
comparison fails when the learning code changes by a little (the mutation tests), so it guards
the algorithms, not only the file format. Same seed, same result in one process, unpinned, is
``test_training.test_same_seed_same_progress``.
"""
import json
import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent / "golden"))
from pinned_run import GOLDEN, TREE, pinned_env, run_pinned

CASES = json.loads(GOLDEN.read_text())


@pytest.mark.parametrize("name", sorted(CASES))
def test_same_seed_gives_the_golden_progress(name, tmp_path):
    got = run_pinned(name, tmp_path / name)
    assert Path(got["package"]).resolve().is_relative_to(TREE)  # the tree under test trained it
    assert got["progress"] == CASES[name]["progress"]
    assert got["weights"] == CASES[name]["weights"]


@pytest.mark.parametrize("name, mutation", [("td3-popsan", "polyak"), ("sac-popsan", "polyak"),
                                            ("ppo-popsan", "gae")])
def test_the_golden_check_fails_when_the_learning_code_changes(name, mutation, tmp_path):
    got = run_pinned(name, tmp_path / name, mutation)
    assert got["weights"] != CASES[name]["weights"]
    if mutation == "polyak":  # and the off-policy runs' returns show it too
        assert got["progress"] != CASES[name]["progress"]


def test_the_child_imports_the_tree_under_test_not_the_installed_package(tmp_path):
    """Run from a copy of the repository, the child imported whatever popsan_lite was installed; now the copy's."""
    import shutil
    import subprocess

    copy = tmp_path / "copy"
    shutil.copytree(TREE / "popsan_lite", copy / "popsan_lite", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(TREE / "tests" / "golden", copy / "tests" / "golden")
    probe = ("import sys; sys.path.insert(0, sys.argv[1]); from pinned_run import pinned_env; import subprocess; "
             "print(subprocess.run([sys.executable, '-c', 'import popsan_lite; print(popsan_lite.__file__)'], "
             "env=pinned_env(), capture_output=True, text=True, check=True).stdout)")
    done = subprocess.run([sys.executable, "-c", probe, str(copy / "tests" / "golden")], capture_output=True, text=True,
                          check=True, cwd=tmp_path)
    assert Path(done.stdout.strip()) == copy / "popsan_lite" / "__init__.py"


def test_the_pin_overrides_the_callers_dispatch(monkeypatch):
    """Whatever the calling environment asks for, the child runs the baseline kernels."""
    monkeypatch.setenv("ATEN_CPU_CAPABILITY", "avx512")
    monkeypatch.setenv("MKL_ENABLE_INSTRUCTIONS", "AVX512")
    env = pinned_env()
    assert env["ATEN_CPU_CAPABILITY"] == "default" and "MKL_ENABLE_INSTRUCTIONS" not in env
    assert env["MKL_CBWR"] == "COMPATIBLE" and "X86_V3" in env["NPY_DISABLE_CPU_FEATURES"].split(",")
    assert os.environ["ATEN_CPU_CAPABILITY"] == "avx512"  # the test's own process is untouched
