"""Run one golden case with the CPU dispatch pinned, and print its progress rows as JSON.

Why a separate process: which SIMD kernels torch (ATen), MKL, oneDNN and NumPy run is chosen
when each library loads, from the CPU it finds; their float sums differ in the last bits, and an
RL run amplifies those bits into different returns. The golden runs therefore execute in a child
process whose environment pins every dispatch to what any x86-64 CPU has:

* ``ATEN_CPU_CAPABILITY=default``: torch's unvectorised kernels (not AVX2 / AVX-512);
* ``NPY_DISABLE_CPU_FEATURES``: every feature NumPy would dispatch to beyond its baseline
  (X86_V3 and above): the ``np.exp`` / ``np.tanh`` loops of the NumPy acting path. This is the
  dispatch that made the goldens first written differ on an AVX-512 machine;
* ``MKL_CBWR=COMPATIBLE``: MKL's conditional numerical reproducibility, the same results on any
  Intel or AMD CPU;
* ``ONEDNN_MAX_CPU_ISA=SSE41``: oneDNN's kernels at SSE4.1.

Measured on one AVX-512 machine: under this pin the five cases give the same rows whatever
``ATEN_CPU_CAPABILITY`` (default, avx2, avx512), ``MKL_*``, ``ONEDNN_*`` or ``OPENBLAS_CORETYPE``
the calling environment sets (``tests/test_golden.py`` checks the first). NumPy's OpenBLAS core
type is left to the machine (some machines set ``OPENBLAS_CORETYPE`` because older OpenBLAS builds
crash on them); the cores tried (Prescott, Sandybridge, Haswell, SkylakeX) gave identical rows.

    python tests/golden/pinned_run.py CASE OUT_DIR [--mutate NAME]   one case -> JSON rows
    python tests/golden/pinned_run.py --record                       rewrite progress.json

``--mutate`` changes one piece of learning code by a little (the tests check that the golden
comparison catches it). ``--record`` is for a deliberate change of what a run computes: say why
in the commit.
"""
from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
GOLDEN = HERE / "progress.json"
TREE = HERE.parents[1]  # the repository these tests belong to: the code under test, whatever is installed


def pinned_env() -> dict:
    """The calling environment with every CPU dispatch pinned (see the module docstring)."""
    from numpy._core._multiarray_umath import __cpu_dispatch__

    env = dict(os.environ)
    env.update(ATEN_CPU_CAPABILITY="default", NPY_DISABLE_CPU_FEATURES=",".join(__cpu_dispatch__),
               MKL_CBWR="COMPATIBLE", ONEDNN_MAX_CPU_ISA="SSE41", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    env.pop("MKL_ENABLE_INSTRUCTIONS", None)
    # the tree under test first on the child's path: run from another copy of the repository (a mutated one),
    # the golden check compares that copy's code, not the popsan_lite installed in the environment
    env["PYTHONPATH"] = os.pathsep.join([str(TREE), *filter(None, env.get("PYTHONPATH", "").split(os.pathsep))])
    return env


def mutate(name: str) -> None:
    """A small change to the learning code, for the test that the golden check catches one."""
    import popsan_lite.rl.agent as agent
    import popsan_lite.rl.ppo as ppo
    import popsan_lite.rl.sac as sac
    import popsan_lite.rl.td3 as td3

    if name == "polyak":  # Polyak averaging 0.1% off (TD3, DDPG, SAC)
        original = agent.polyak_update
        for module in (td3, sac):
            module.polyak_update = lambda t, s, p: original(t, s, p * 0.999)
    elif name == "gae":  # GAE's lambda 1% off (PPO; the on-policy loop calls the agent's gae)
        original_gae = ppo.gae
        ppo.PPO.gae = staticmethod(lambda rew, val, next_val, ended, gamma, lam: original_gae(rew, val, next_val, ended,
                                                                                          gamma, lam * 0.99))
    else:
        raise SystemExit(f"unknown mutation {name!r}; choose polyak or gae")


def weights_digest(policy_file: Path) -> dict:
    """Each tensor of a policy file's agent state, summed in float64, to 10 significant digits:
    exact under the pin, and it moves with any change to the updates (PPO-PopSAN's evaluation
    returns alone barely do at its learning rate of 5e-6)."""
    import torch

    state = torch.load(policy_file, weights_only=True)["agent"]
    flat = {}

    def walk(prefix, obj):
        if isinstance(obj, torch.Tensor):
            flat[prefix] = f"{obj.double().sum().item():.10g}"
        elif isinstance(obj, dict):
            for k, v in obj.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
    walk("", state)
    return flat


def run_case(name: str, out: Path, mutation: str | None = None) -> dict:
    """Train golden case ``name`` in this process: its progress rows (step, mean, std, episodes)
    and the digest of its final policy's weights."""
    import torch

    from popsan_lite.rl.config import TrainConfig, make_config
    from popsan_lite.rl.train import train

    torch.set_num_threads(1)
    if mutation:
        mutate(mutation)
    case = json.loads(GOLDEN.read_text())[name]
    used = TrainConfig(algo=case["algo"], actor=case["actor"])  # the first recording passed unused options too
    opts = {k: v for k, v in case["options"].items() if used.uses(k)}
    opts.update(hidden=tuple(opts["hidden"]), metrics_every=10)
    train(make_config(case["algo"], case["actor"], case["env"], **opts), out, progress=False)
    with open(out / "progress.csv") as f:  # the recorded columns, by name, as strings (the header first)
        named = ("step", "mean_return", "std_return", "episodes")
        rows = [list(named)] + [[row[k] for k in named] for row in csv.DictReader(f)]
    import popsan_lite
    return {"progress": rows, "weights": weights_digest(out / "policy.pt"), "package": popsan_lite.__file__}


def run_pinned(name: str, out: Path, mutation: str | None = None) -> dict:
    """``run_case`` in a child process with the dispatch pinned (what the golden test calls)."""
    cmd = [sys.executable, str(Path(__file__)), name, str(out)] + (["--mutate", mutation] if mutation else [])
    done = subprocess.run(cmd, env=pinned_env(), capture_output=True, text=True, timeout=600)
    if done.returncode != 0:
        raise RuntimeError(f"golden case {name} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def record() -> None:
    golden = json.loads(GOLDEN.read_text())
    for name in sorted(golden):
        with tempfile.TemporaryDirectory() as tmp:
            golden[name].update(run_pinned(name, Path(tmp) / name))
        print(name, golden[name]["progress"][-1], len(golden[name]["weights"]), "tensors")
    GOLDEN.write_text(json.dumps(golden, indent=1) + "\n")


if __name__ == "__main__":
    args = sys.argv[1:]
    if args == ["--record"]:
        record()
    else:
        mutation = args[args.index("--mutate") + 1] if "--mutate" in args else None
        print(json.dumps(run_case(args[0], Path(args[1]), mutation)))
