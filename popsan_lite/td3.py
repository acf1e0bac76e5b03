"""TD3 (Fujimoto et al. 2018) and DDPG (Lillicrap et al. 2015) with a PopSAN or deep actor.

DDPG is TD3 without its three additions (DESIGN.md section 3): one critic instead of the
clipped double-Q pair, no target-policy smoothing noise, and the actor updated at every step
(``policy_delay = 1``). ``make_config("ddpg", ...)`` sets exactly those three options.

Update, for a minibatch (s, a, r, s', d) of normalised observations:

    a' = clip(mu_targ(s') + clip(N(0, target_noise), -noise_clip, noise_clip), -limit, limit)
    y  = r + gamma (1 - d) min_i Q_targ,i(s', a')                    (min over one critic for DDPG)
    critic loss = sum_i (Q_i(s, a) - y)^2
    every policy_delay updates:  actor loss = -Q_1(s, mu(s)),  then Polyak-average all targets.

For PopSAN the critic's gradient dQ/da is the nabla_a L of the paper (Sec. 2.1): it flows
through the decoder, the spiking layers (hand-derived BPTT) and the encoder.
"""
from __future__ import annotations

import copy

import torch
import torch.nn.functional as F

from .agent import Agent, adam, make_actor, polyak_update
from .networks import QCritic


class TD3(Agent):
    def __init__(self, cfg, spec):
        super().__init__(cfg, spec)
        dev = self.device
        self.actor_ = make_actor(cfg, spec).to(dev)
        self.actor_targ = copy.deepcopy(self.actor_).requires_grad_(False)
        n_q = 2 if cfg.twin_critics else 1
        self.qs = torch.nn.ModuleList(QCritic(spec.obs_dim, spec.act_dim, cfg.hidden) for _ in range(n_q)).to(dev)
        self.qs_targ = copy.deepcopy(self.qs).requires_grad_(False)
        self.actor_opt = adam(self.actor_.parameters(), cfg.actor_lr)
        self.critic_opt = adam(self.qs.parameters(), cfg.critic_lr)
        self.n_updates = 0
        self.parts = {"actor": self.actor_, "actor_targ": self.actor_targ, "critics": self.qs,
                      "critics_targ": self.qs_targ, "actor_opt": self.actor_opt, "critic_opt": self.critic_opt}

    @torch.no_grad()
    def act(self, obs: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        a = self.forward_single(self.actor_, obs)
        if not deterministic:
            a = (a + self.cfg.act_noise * torch.randn_like(a)).clamp(-self.spec.act_limit, self.spec.act_limit)
        return a

    def update(self, batch: dict) -> dict:
        cfg, limit = self.cfg, self.spec.act_limit
        s, a, r, s2, d = batch["obs"], batch["act"], batch["rew"], batch["next_obs"], batch["done"]
        with torch.no_grad():
            a2 = self.actor_targ(s2)
            if cfg.target_noise > 0:  # target policy smoothing (TD3 only)
                eps = (torch.randn_like(a2) * cfg.target_noise).clamp(-cfg.noise_clip, cfg.noise_clip)
                a2 = (a2 + eps).clamp(-limit, limit)
            q_targ = torch.stack([q(s2, a2) for q in self.qs_targ]).min(0).values
            y = r + cfg.gamma * (1.0 - d) * q_targ
        critic_loss = sum(F.mse_loss(q(s, a), y) for q in self.qs)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()
        self.n_updates += 1
        self.version += 1
        info = {"critic_loss": critic_loss.item()}
        if self.n_updates % cfg.policy_delay == 0:
            self.qs.requires_grad_(False)  # the actor step must not touch the critics
            actor_loss = -self.qs[0](s, self.actor_(s)).mean()
            self.actor_opt.zero_grad(set_to_none=True)
            actor_loss.backward()
            self.actor_opt.step()
            self.qs.requires_grad_(True)
            polyak_update(self.actor_targ, self.actor_, cfg.polyak)
            polyak_update(self.qs_targ, self.qs, cfg.polyak)
            info["actor_loss"] = actor_loss.item()
        return info

    def state_dict(self, optimisers: bool = True) -> dict:
        return {**super().state_dict(optimisers), "n_updates": self.n_updates}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.n_updates = int(state.get("n_updates", 0))
