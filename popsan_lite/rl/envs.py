"""Gymnasium environments: checked creation, explicit episode seeds, and exact restore.

Every training episode is reset with its own seed, ``episode_seed(run_seed, stream, episode)``.
``EpisodeLog`` remembers, for each environment, which episode it is in and the actions taken
since that episode's reset. Because MuJoCo and the classic-control tasks are deterministic,
resetting with the same seed and replaying those actions restores the environment exactly: this
is how ``--resume`` continues mid-episode without pickling an environment (a checkpoint holds
only tensors and numbers, and loads with ``torch.load(..., weights_only=True)``).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import torch

from .config import UsageError

TRAIN_STREAM, EVAL_STREAM = 0, 1


@dataclass
class EnvSpec:
    env_id: str
    obs_dim: int
    act_dim: int
    act_limit: float
    max_episode_steps: int


def make_env(env_id: str, max_ep_len: int = 1000, **make_kwargs):
    """``gymnasium.make`` with the checks popsan_lite needs, each failing in one clear sentence.

    The episode limit is the task's registered limit, capped at ``max_ep_len``; ``make_kwargs`` go
    to ``gymnasium.make`` (``render_mode="rgb_array"`` for rollout videos). Action bounds
    that are not the same symmetric interval in every dimension are rescaled to [-1, 1] with
    ``gymnasium.wrappers.RescaleAction`` (the policy then acts in those units).
    """
    import gymnasium as gym
    from gymnasium import error, spaces

    try:
        spec = gym.spec(env_id)
    except error.Error as exc:  # NameNotFound, VersionNotFound, NamespaceNotFound, ...
        raise UsageError(f"unknown environment id {env_id!r}: {exc}. Continuous-control ids look like "
                         "'Pendulum-v1', 'InvertedPendulum-v5' or 'HalfCheetah-v5'") from None
    limit = min(spec.max_episode_steps or max_ep_len, max_ep_len)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # MuJoCo's deprecation chatter
            env = gym.make(env_id, max_episode_steps=limit, **make_kwargs)
    except error.DependencyNotInstalled as exc:
        raise UsageError(f"{env_id} needs MuJoCo, which is not installed ({exc}); install it with "
                         "pip install 'gymnasium[mujoco]'") from None
    if not isinstance(env.action_space, spaces.Box):
        env.close()
        raise UsageError(f"{env_id} has a {type(env.action_space).__name__} action space; popsan_lite "
                         "trains continuous (Box) actions only. Pick a task such as Pendulum-v1")
    if not isinstance(env.observation_space, spaces.Box) or len(env.observation_space.shape) != 1:
        env.close()
        raise UsageError(f"{env_id} has observation space {env.observation_space}; popsan_lite needs a "
                         "flat Box observation (wrap it with gymnasium.wrappers.FlattenObservation)")
    low, high = env.action_space.low, env.action_space.high
    if not (np.isfinite(low).all() and np.isfinite(high).all()):
        env.close()
        raise UsageError(f"{env_id} has an unbounded action space [{low}, {high}]; popsan_lite's actors "
                         "output bounded actions (act_limit * tanh), so the task needs finite bounds")
    if not (np.allclose(low, -high) and np.allclose(high, high.flat[0])):
        # Bounds that differ between dimensions or are not symmetric: the actor acts in [-1, 1]
        # and gymnasium's RescaleAction maps that affinely onto the task's own bounds.
        from gymnasium.wrappers import RescaleAction
        ones = np.ones(env.action_space.shape, dtype=np.float32)
        env = RescaleAction(env, -ones, ones)
    return env


def env_spec(env) -> EnvSpec:
    return EnvSpec(env.spec.id, int(env.observation_space.shape[0]), int(env.action_space.shape[0]),
                   float(env.action_space.high.flat[0]), int(env.spec.max_episode_steps))


def episode_seed(run_seed: int, stream: int, episode: int) -> int:
    """A distinct, reproducible reset seed for every (run, stream, episode)."""
    return int(np.random.SeedSequence([run_seed, stream, episode]).generate_state(1)[0])


class EpisodeLog:
    """Per environment: the episode index and the actions since its reset (for exact resume)."""

    def __init__(self, run_seed: int, n_envs: int = 1):
        self.run_seed = run_seed
        self.episode = [0] * n_envs
        self.actions: list[list[np.ndarray]] = [[] for _ in range(n_envs)]

    def seed(self, i: int = 0) -> int:
        """Reset seed of environment i's current episode (streams keep environments apart)."""
        return episode_seed(self.run_seed, TRAIN_STREAM + 2 * i, self.episode[i])

    def record(self, i: int, action: np.ndarray) -> None:
        self.actions[i].append(np.asarray(action, dtype=np.float32).copy())

    def next_episode(self, i: int = 0) -> None:
        self.episode[i] += 1
        self.actions[i] = []

    def state_dict(self) -> dict:
        return {"episode": torch.tensor(self.episode, dtype=torch.long),
                "actions": [torch.from_numpy(np.stack(a)) if a else torch.zeros(0) for a in self.actions]}

    def load_state_dict(self, state: dict) -> None:
        self.episode = [int(e) for e in state["episode"]]
        self.actions = [[a.numpy() for a in acts] if acts.numel() else [] for acts in state["actions"]]

    def replay(self, env, i: int = 0):
        """Reset ``env`` (environment i) with its episode seed and replay the logged actions.

        Returns the observation the original run saw after its last logged action.
        """
        obs, _ = env.reset(seed=self.seed(i))
        for a in self.actions[i]:
            obs, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                raise RuntimeError("the replayed episode ended early: the environment is not deterministic, "
                                   "so this run cannot be resumed exactly")
        return obs
