"""Same seed, same progress.csv as the code before the re-layering (tests/golden/progress.json,
written by that code): TD3-PopSAN, DDPG-PopSAN (probabilistic encoding), SAC with both actors and
PPO-PopSAN on Pendulum-v1 (classic control: no MuJoCo release can shift these numbers)."""
import csv
import json
from pathlib import Path

import pytest

from popsan_lite.rl.config import TrainConfig, make_config
from popsan_lite.rl.runs import read_metrics
from popsan_lite.rl.train import train

GOLDEN = json.loads((Path(__file__).parent / "golden" / "progress.json").read_text())


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_same_seed_gives_the_golden_progress(name, tmp_path):
    case = GOLDEN[name]
    used = TrainConfig(algo=case["algo"], actor=case["actor"])  # the old code took unused options silently
    opts = {k: v for k, v in case["options"].items() if used.uses(k)}
    opts.update(hidden=tuple(opts["hidden"]), metrics_every=10)
    train(make_config(case["algo"], case["actor"], case["env"], **opts), tmp_path / name, progress=False)
    with open(tmp_path / name / "progress.csv") as f:
        rows = [r[:4] for r in csv.reader(f)]
    assert rows == case["progress"]
    metrics = read_metrics(tmp_path / name / "metrics.csv")  # logging ran, and changed nothing above
    assert metrics and {"critic_loss", "actor_loss", "steps_per_second"} <= set(metrics[0])
