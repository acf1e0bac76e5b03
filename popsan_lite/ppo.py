"""PPO (Schulman et al. 2017) with a PopSAN or deep actor, on gymnasium's vector API.

Policy: a ~ N(mu(s), exp(log_std)) with mu(s) = limit * tanh(actor(s)) and a state-independent
log-std variable (initialised to -0.5) trained with the actor at ``actor_lr`` (supplementary
Sec. 2: 1e-4 for the deep actor, 5e-6 for PopSAN; the reference code used 1e-5). Deviation:
the paper's mean is tanh(a); we scale it by the action bound so that tasks with bounds other
than 1 (InvertedPendulum-v5: 3) can reach their whole range; for [-1, 1] tasks it is the same.

Each iteration collects ``rollout_steps`` steps from each of ``num_envs`` environments, computes
GAE(lambda) advantages and returns, then runs ``epochs`` passes of minibatches of ``batch_size``:

    ratio = pi(a|s) / pi_old(a|s),   A normalised per minibatch
    loss  = -min(ratio A, clip(ratio, 1 - eps, 1 + eps) A) - ent_coef H[pi] + vf_coef (V(s) - R)^2

Time-limit truncation is not termination: a truncated step bootstraps from V(final observation).
Environments run with gymnasium's autoreset switched off (``AutoresetMode.DISABLED``): the loop
resets finished environments itself, each with its own episode seed, so a run resumes exactly.
"""
from __future__ import annotations

import math

import numpy as np
import torch

from .agent import Agent, adam, make_actor
from .envs import EpisodeLog, make_env
from .networks import VCritic


class PPO(Agent):
    def __init__(self, cfg, spec):
        super().__init__(cfg, spec)
        dev = self.device
        self.actor_ = make_actor(cfg, spec).to(dev)
        self.log_std = torch.nn.Parameter(torch.full((spec.act_dim,), cfg.log_std_init, device=dev))
        self.critic = VCritic(spec.obs_dim, cfg.hidden).to(dev)
        self.actor_opt = adam([*self.actor_.parameters(), self.log_std], cfg.actor_lr)
        self.critic_opt = adam(self.critic.parameters(), cfg.critic_lr)
        self.parts = {"actor": self.actor_, "critic": self.critic,
                      "actor_opt": self.actor_opt, "critic_opt": self.critic_opt}

    def state_dict(self, optimisers: bool = True) -> dict:
        return {**super().state_dict(optimisers), "log_std": self.log_std.detach().clone()}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        with torch.no_grad():
            self.log_std.copy_(state["log_std"])

    def log_prob(self, mean, act):
        log_std = self.log_std
        return (-0.5 * ((act - mean) / log_std.exp()) ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)

    @torch.no_grad()
    def act(self, obs, deterministic: bool = False):
        mean = self.forward_single(self.actor_, obs) if deterministic else self.actor_(obs)
        return mean if deterministic else mean + self.log_std.exp() * torch.randn_like(mean)

    def update(self, batch: dict) -> dict:
        """PPO epochs over one rollout ``batch`` (obs, act, logp, adv, ret as flat tensors)."""
        cfg = self.cfg
        n = batch["obs"].shape[0]
        stats = []
        for _ in range(cfg.epochs):
            perm = torch.randperm(n)
            for start in range(0, n - cfg.batch_size + 1, cfg.batch_size):
                idx = perm[start:start + cfg.batch_size].to(self.device)
                s, a, old_logp = batch["obs"][idx], batch["act"][idx], batch["logp"][idx]
                adv = batch["adv"][idx]
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                ratio = torch.exp(self.log_prob(self.actor_(s), a) - old_logp)
                clipped = ratio.clamp(1.0 - cfg.clip_ratio, 1.0 + cfg.clip_ratio)
                pi_loss = -torch.min(ratio * adv, clipped * adv).mean()
                v_loss = ((self.critic(s) - batch["ret"][idx]) ** 2).mean()
                entropy = (self.log_std + 0.5 * math.log(2 * math.pi * math.e)).sum()
                loss = pi_loss - cfg.ent_coef * entropy + cfg.vf_coef * v_loss
                self.actor_opt.zero_grad(set_to_none=True)
                self.critic_opt.zero_grad(set_to_none=True)
                loss.backward()
                self.actor_opt.step()
                self.critic_opt.step()
                stats.append((pi_loss.item(), v_loss.item()))
        self.version += 1
        pi, v = np.mean(stats, axis=0)
        return {"actor_loss": float(pi), "critic_loss": float(v), "entropy": float(entropy.item())}


def gae(rew, val, next_val, ended, gamma, lam):
    """GAE(lambda) over a rollout of shape (steps, envs).

    ``next_val[t]`` is V(s_{t+1}) (the final observation's value for a truncated step, 0 for a
    terminal one); ``ended[t]`` cuts the advantage chain at episode ends.
    """
    adv = torch.zeros_like(rew)
    running = torch.zeros_like(rew[0])
    for t in reversed(range(rew.shape[0])):
        delta = rew[t] + gamma * next_val[t] - val[t]
        running = delta + gamma * lam * (1.0 - ended[t]) * running
        adv[t] = running
    return adv, adv + val


def train_ppo(run, ckpt=None) -> None:
    """The on-policy loop: collect, compute GAE, update; evaluate and checkpoint between iterations."""
    import gymnasium as gym

    cfg, agent, dev = run.cfg, run.agent, run.agent.device
    n, steps = cfg.num_envs, cfg.rollout_steps
    vec = gym.vector.SyncVectorEnv([lambda: make_env(cfg.env, cfg.max_ep_len) for _ in range(n)],
                                   autoreset_mode=gym.vector.AutoresetMode.DISABLED)
    log = EpisodeLog(cfg.seed, n)
    obs, _ = vec.reset(seed=[log.seed(i) for i in range(n)])
    if ckpt is not None:  # restore every environment mid-episode
        log.load_state_dict(ckpt["episodes"])
        obs = np.stack([log.replay(vec.envs[i], i) for i in range(n)])
    else:
        run.normalizer.update(obs)
    limit = run.spec.act_limit
    while run.step < cfg.steps:
        buf = {k: [] for k in ("obs", "act", "logp", "val", "rew", "next_val", "ended")}
        for _ in range(steps):
            s = run.normalizer.observe(obs)
            with torch.no_grad():
                mean = agent.actor_(s)
                a = mean + agent.log_std.exp() * torch.randn_like(mean)
                logp, val = agent.log_prob(mean, a), agent.critic(s)
            a_env = a.clamp(-limit, limit).cpu().numpy()
            obs2, rew, term, trunc, _ = vec.step(a_env)
            run.normalizer.update(obs2)
            ended = term | trunc
            with torch.no_grad():
                next_val = agent.critic(run.normalizer.observe(obs2)) * torch.as_tensor(~term, dtype=torch.float32, device=dev)
            for i in range(n):
                log.record(i, a_env[i])
            if ended.any():
                for i in np.flatnonzero(ended):
                    log.next_episode(i)
                seeds = [log.seed(i) if ended[i] else None for i in range(n)]
                reset_obs, _ = vec.reset(seed=seeds, options={"reset_mask": ended})
                obs2 = np.where(ended[:, None], reset_obs, obs2)
                run.normalizer.update(reset_obs[ended])
            for key, value in (("obs", s), ("act", a), ("logp", logp), ("val", val), ("next_val", next_val),
                               ("rew", torch.as_tensor(rew, dtype=torch.float32, device=dev)),
                               ("ended", torch.as_tensor(ended, dtype=torch.float32, device=dev))):
                buf[key].append(value)
            obs = obs2
            run.advance(n)
        roll = {k: torch.stack(v) for k, v in buf.items()}
        adv, ret = gae(roll["rew"], roll["val"], roll["next_val"], roll["ended"], cfg.gamma, cfg.gae_lambda)
        batch = {"obs": roll["obs"].flatten(0, 1), "act": roll["act"].flatten(0, 1),
                 "logp": roll["logp"].flatten(0, 1), "adv": adv.flatten(), "ret": ret.flatten()}
        agent.update(batch)
        if run.eval_due() or run.step >= cfg.steps:
            run.evaluate_and_checkpoint({"episodes": log.state_dict()})
    vec.close()
