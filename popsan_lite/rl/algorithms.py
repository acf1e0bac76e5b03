"""The algorithm registry: which agent class and which loop train each ``--algo``."""
from __future__ import annotations

from .offpolicy import train_off_policy
from .onpolicy import train_on_policy
from .ppo import PPO
from .sac import SAC
from .td3 import TD3

AGENTS = {"td3": TD3, "ddpg": TD3, "sac": SAC, "ppo": PPO}  # DDPG is TD3 with DDPG's config
LOOPS = {"td3": train_off_policy, "ddpg": train_off_policy, "sac": train_off_policy, "ppo": train_on_policy}


def build_agent(cfg, spec):
    """The agent of ``cfg.algo`` for the task ``spec``."""
    return AGENTS[cfg.algo](cfg, spec)
