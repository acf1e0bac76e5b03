"""SAC (Haarnoja et al. 2018) with fixed entropy coefficient, with a PopSAN or deep actor.

Policy: u ~ N(mu(s), sigma(s)), action = limit * tanh(u), with log-probability

    log pi(a|s) = log N(u; mu, sigma) - sum_j log(1 - tanh(u_j)^2)
                = log N(u; mu, sigma) - sum_j 2 (log 2 - u_j - softplus(-2 u_j))

(the change of variables; the constant log(limit) is dropped, as in Spinning Up). The deep actor
has one (256, 256) ReLU trunk with a mean head and a log-std head; the PopSAN actor takes the
mean from PopSAN's raw decoder output and the log-std from a separate (256, 256) ReLU MLP with
its own learning rate (supplementary Sec. 2). log sigma is clamped to [-20, 2].

    y = r + gamma (1 - d) (min_i Q_targ,i(s', a') - alpha log pi(a'|s')),   a' ~ pi(.|s')
    critic loss = sum_i (Q_i(s, a) - y)^2;   actor loss = alpha log pi(a~|s) - min_i Q_i(s, a~)
"""
from __future__ import annotations

import copy
import math

import torch
import torch.nn.functional as F
from torch import nn

from .agent import Agent, adam, make_actor, polyak_update
from .networks import QCritic, check_obs, mlp

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


class SquashedGaussianActor(nn.Module):
    """Gaussian policy squashed by tanh; ``mean_net`` is PopSAN or an MLP trunk with heads."""

    def __init__(self, cfg, spec):
        super().__init__()
        self.obs_dim, self.act_limit = spec.obs_dim, spec.act_limit
        self.spiking = cfg.actor != "mlp"  # PopSAN (or RateSAN, PopMLP) mean + a log-std network
        if self.spiking:
            self.mean_net = make_actor(cfg, spec, output="none")
            self.log_std_net = mlp([spec.obs_dim, *cfg.hidden, spec.act_dim])
        else:
            self.trunk = mlp([spec.obs_dim, *cfg.hidden], out_activation=nn.ReLU)
            self.mu_head = nn.Linear(cfg.hidden[-1], spec.act_dim)
            self.log_std_head = nn.Linear(cfg.hidden[-1], spec.act_dim)

    def mean_and_log_std(self, s):
        if self.spiking:
            mu, log_std = self.mean_net(s), self.log_std_net(s)
        else:
            h = self.trunk(check_obs(s, self.obs_dim, "SAC actor"))
            mu, log_std = self.mu_head(h), self.log_std_head(h)
        return mu, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)

    def forward(self, s, deterministic: bool = False, with_logprob: bool = True):
        mu, log_std = self.mean_and_log_std(s)
        std = log_std.exp()
        u = mu if deterministic else mu + std * torch.randn_like(mu)
        logp = None
        if with_logprob:
            logp = (-0.5 * ((u - mu) / std) ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
            logp = logp - (2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))).sum(-1)
        return self.act_limit * torch.tanh(u), logp

    def param_groups(self, cfg):
        """PopSAN mean at ``actor_lr``, log-std network at ``log_std_lr``; MLP: one group."""
        if self.spiking:
            return [{"params": self.mean_net.parameters(), "lr": cfg.actor_lr},
                    {"params": self.log_std_net.parameters(), "lr": cfg.log_std_lr}]
        return [{"params": self.parameters(), "lr": cfg.actor_lr}]


class SAC(Agent):
    def __init__(self, cfg, spec):
        super().__init__(cfg, spec)
        dev = self.device
        self.actor_ = SquashedGaussianActor(cfg, spec).to(dev)
        n_q = 2 if cfg.twin_critics else 1
        self.qs = nn.ModuleList(QCritic(spec.obs_dim, spec.act_dim, cfg.hidden) for _ in range(n_q)).to(dev)
        self.qs_targ = copy.deepcopy(self.qs).requires_grad_(False)
        self.actor_opt = adam(self.actor_.param_groups(cfg))
        self.critic_opt = adam(self.qs.parameters(), cfg.critic_lr)
        self.parts = {"actor": self.actor_, "critics": self.qs, "critics_targ": self.qs_targ,
                      "actor_opt": self.actor_opt, "critic_opt": self.critic_opt}

    @torch.no_grad()
    def act(self, obs, deterministic: bool = False):
        if deterministic and self.actor_.spiking:  # limit * tanh(mean), single obs via NumPy
            return self.spec.act_limit * torch.tanh(self.forward_single(self.actor_.mean_net, obs))
        return self.actor_(obs, deterministic=deterministic, with_logprob=False)[0]

    def update(self, batch):
        cfg = self.cfg
        s, a, r, s2, d = batch["obs"], batch["act"], batch["rew"], batch["next_obs"], batch["done"]
        with torch.no_grad():
            a2, logp2 = self.actor_(s2)
            q_targ = torch.stack([q(s2, a2) for q in self.qs_targ]).min(0).values
            y = r + cfg.gamma * (1.0 - d) * (q_targ - cfg.alpha * logp2)
        critic_loss = sum(F.mse_loss(q(s, a), y) for q in self.qs)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()

        self.qs.requires_grad_(False)
        a_pi, logp = self.actor_(s)
        q_pi = torch.stack([q(s, a_pi) for q in self.qs]).min(0).values
        actor_loss = (cfg.alpha * logp - q_pi).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        self.qs.requires_grad_(True)
        polyak_update(self.qs_targ, self.qs, cfg.polyak)
        self.version += 1
        return {"critic_loss": critic_loss.item(), "actor_loss": actor_loss.item()}
