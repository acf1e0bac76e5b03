"""The small run folders shipped in ``notebooks/checkpoints/`` for the notebooks (seed 0), and how
to train each again. Each ``config.json`` records the exact command and commit that trained it,
and ``notebooks/checkpoints/README.md`` says where each comes from."""
from __future__ import annotations

import shutil
import sys
from pathlib import Path

from ..rl.artifacts import POLICY
from ..rl.config import UsageError, make_config
from ..rl.train import train
from .paths import CHECKPOINTS

_IP = {"env": "InvertedPendulum-v5", "steps": 20_000, "eval_every": 2_000, "start_steps": 1_000, "update_after": 1_000,
       "time": "several minutes"}
SHIPPED = {"ip_td3_popsan": _IP, "ip_td3_popsan_fixed": {**_IP, "fixed_encoder": True},
           "ip_td3_popsan_out2": {**_IP, "out_pop": 2},
           # the reduced-scale sweep's TD3-PopSAN HalfCheetah-v5 run (100k steps, eval every 10k)
           "hc_td3_popsan": {"env": "HalfCheetah-v5", "steps": 100_000, "eval_every": 10_000,
                             "time": "about 40 minutes on one core"}}


def shipped_run(name: str, retrain: bool = False, smoke: bool = False, out_root="runs/retrained") -> Path:
    """The shipped run folder ``name``, or, with ``retrain`` (or when it is missing), a fresh run
    trained with the same options into ``out_root/name`` (300 steps in smoke mode); says loudly
    that it retrains, and how long that takes."""
    if name not in SHIPPED:
        raise UsageError(f"no shipped checkpoint named {name!r}; the shipped ones are {', '.join(SHIPPED)}")
    path = CHECKPOINTS / name
    if not retrain and (path / POLICY).exists():
        return path
    opts = dict(SHIPPED[name])
    env, time_needed = opts.pop("env"), opts.pop("time")
    if smoke:
        opts.update(steps=300, eval_every=100, start_steps=100, update_after=100)
    steps = opts["steps"]
    out = Path(out_root) / name
    why = "RETRAIN is set" if retrain else f"{path} is missing"
    print(f"WARNING: {why}: training {name} again into {out} ({steps:,} steps of {env}"
          + ("" if smoke else f"; {time_needed}") + ")", file=sys.stderr, flush=True)
    shutil.rmtree(out, ignore_errors=True)
    train(make_config("td3", "popsan", env, eval_episodes=1 if smoke else 10, seed=0, **opts), out, progress=not smoke)
    return out


