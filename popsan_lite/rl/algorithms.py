"""The algorithm registry: every ``--algo``, one line each. Each module declares its
``AlgorithmSpec`` (name, family, agent class, loop, the options it reads and their defaults;
``rl/spec.py``), and ``register`` makes it known to the configuration, the command line and the
trainer."""
from __future__ import annotations

from . import ppo, sac, td3
from .spec import ALGORITHMS, algorithm, register

register(td3.SPEC)
register(td3.DDPG_SPEC)
register(sac.SPEC)
register(ppo.SPEC)


def build_agent(cfg, spec):
    """The agent of ``cfg.algo`` for the task ``spec``."""
    return algorithm(cfg.algo).agent(cfg, spec)


__all__ = ["ALGORITHMS", "build_agent"]
