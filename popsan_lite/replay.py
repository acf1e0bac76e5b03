"""The replay buffer shared by TD3, DDPG and SAC (a FIFO of capacity ``replay_size``).

Observations are stored raw; the trainer normalises them at sampling time with the current
running statistics, so actor and critic always see the same normalised observation.
"""
from __future__ import annotations

import torch


class ReplayBuffer:
    def __init__(self, obs_dim: int, act_dim: int, capacity: int):
        self.capacity, self.ptr, self.size = capacity, 0, 0
        self.obs = torch.zeros(capacity, obs_dim)
        self.act = torch.zeros(capacity, act_dim)
        self.rew = torch.zeros(capacity)
        self.next_obs = torch.zeros(capacity, obs_dim)
        self.done = torch.zeros(capacity)  # 1 for a true terminal state, 0 for a time-limit truncation

    def add(self, obs, act, rew, next_obs, done) -> None:
        i = self.ptr
        self.obs[i] = torch.as_tensor(obs)
        self.act[i] = torch.as_tensor(act)
        self.rew[i] = float(rew)
        self.next_obs[i] = torch.as_tensor(next_obs)
        self.done[i] = float(done)
        self.ptr = (self.ptr + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int) -> dict[str, torch.Tensor]:
        """A uniform minibatch (drawn with torch's global generator, saved in checkpoints)."""
        idx = torch.randint(0, self.size, (batch_size,))
        return {"obs": self.obs[idx], "act": self.act[idx], "rew": self.rew[idx],
                "next_obs": self.next_obs[idx], "done": self.done[idx]}

    def state_dict(self) -> dict:
        n = self.size
        return {"ptr": self.ptr, "size": n, "obs": self.obs[:n].clone(), "act": self.act[:n].clone(),
                "rew": self.rew[:n].clone(), "next_obs": self.next_obs[:n].clone(), "done": self.done[:n].clone()}

    def load_state_dict(self, state: dict) -> None:
        n = state["size"]
        if n > self.capacity:
            raise ValueError(f"the saved buffer holds {n} transitions, more than the capacity {self.capacity}")
        self.ptr, self.size = state["ptr"], n
        for key in ("obs", "act", "rew", "next_obs", "done"):
            getattr(self, key)[:n] = state[key]
