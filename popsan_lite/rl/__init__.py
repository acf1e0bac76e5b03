"""The RL layer: configuration, environments, replay, run folders, the algorithms (TD3/DDPG,
SAC, PPO) and their loops. Imports the model layer (``snn``) only. Paper Sec. 2.1, Sec. 3,
supplementary Sec. 2."""
