"""The RL layer: configuration, environments, replay, run folders, the algorithms (TD3/DDPG,
SAC, PPO) and their loops. Imports the model layer (``snn``) only. Paper Sec. 2.1, Sec. 3,
supplementary Sec. 2."""
# Importing the layer registers its algorithms and actor kinds (rl/spec.py): the configuration asks them.
from . import actors, algorithms  # noqa: F401
