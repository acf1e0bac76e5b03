"""Training: the run (folder, normaliser, evaluation, checkpoints) and the off-policy loop.

``train(cfg, out)`` runs any algorithm; TD3, DDPG and SAC share ``train_off_policy`` below, PPO
has its own loop in ``ppo.py``. Both use one ``Run``, which owns the run folder, the observation
normaliser, the evaluation protocol (every ``eval_every`` steps, ``eval_episodes`` episodes of the
deterministic policy on a separate environment) and the checkpoint format.

Off-policy schedule (reference code, DESIGN.md section 3): uniform random actions for the first
``start_steps`` steps, then the actor plus Gaussian noise (TD3/DDPG) or a sample (SAC); after
``update_after`` steps, ``update_every`` gradient updates every ``update_every`` steps.
"""
from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

from . import __version__
from .agent import build_agent
from .config import OFF_POLICY, TrainConfig, UsageError
from .envs import EnvSpec, EpisodeLog, env_spec, make_env
from .networks import ObsNormalizer
from .replay import ReplayBuffer
from .runs import (evaluate, load_checkpoint, plot_curve, save_checkpoint, write_json,
                   write_progress)


def git_commit() -> str:
    try:
        here = Path(__file__).resolve().parent
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "") if out.returncode == 0 else ""
    except (OSError, subprocess.SubprocessError):
        return ""


def resolve_device(name: str) -> torch.device:
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise UsageError(f"--device {name} was asked for but this machine has no CUDA GPU; use --device cpu")
    if dev.type == "mps" and not torch.backends.mps.is_available():
        raise UsageError(f"--device {name} was asked for but MPS is not available; use --device cpu")
    return dev


class Run:
    """One training run and its folder. Create it, then call ``train_off_policy`` or ``train_ppo``."""

    def __init__(self, cfg: TrainConfig | None, out, resume: bool = False, steps: int | None = None):
        self.out = Path(out)
        ckpt_path = self.out / "checkpoint.pt"
        self.ckpt = None
        if resume:
            if not ckpt_path.exists():
                raise UsageError(f"--resume: {self.out} holds no checkpoint.pt to continue from "
                                 "(it is written at the first evaluation)")
            self.ckpt = load_checkpoint(ckpt_path)
            cfg = TrainConfig.from_dict(self.ckpt["config"])
            if steps is not None:  # a resumed run may be extended, never otherwise changed
                cfg.steps = steps
        elif cfg is None:
            raise UsageError("a new run needs a configuration")
        elif ckpt_path.exists():
            raise UsageError(f"{self.out} already holds a run; pass --resume to continue it or choose another --out")
        self.cfg = cfg
        resolve_device(cfg.device)
        torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        if not resume:
            cfg.version, cfg.commit = __version__, git_commit()
            cfg.command = " ".join(["python -m popsan_lite", *sys.argv[1:]]) if sys.argv[0].endswith("__main__.py") else ""
        self.eval_env = make_env(cfg.env, cfg.max_ep_len)
        self.spec: EnvSpec = env_spec(self.eval_env)
        self.agent = build_agent(cfg, self.spec)
        self.normalizer = ObsNormalizer(self.spec.obs_dim, enabled=cfg.normalize_obs).to(self.agent.device)
        self.rows: list[list] = []
        self.step, self.wall_before = 0, 0.0
        if self.ckpt is not None:
            self.agent.load_state_dict(self.ckpt["agent"])
            self.normalizer.load_state_dict(self.ckpt["normalizer"])
            self.rows = [list(r) for r in self.ckpt["progress"]]
            self.step, self.wall_before = int(self.ckpt["step"]), float(self.ckpt["wall_seconds"])
            torch.set_rng_state(self.ckpt["rng"]["torch"])
            if "cuda" in self.ckpt["rng"] and torch.cuda.is_available():
                torch.cuda.set_rng_state_all(self.ckpt["rng"]["cuda"])
        self.out.mkdir(parents=True, exist_ok=True)
        write_json(self.out / "config.json", cfg.to_dict())
        self.started = time.perf_counter()
        self.bar = None  # the tqdm bar, set by train()

    # -- observations ----------------------------------------------------------------------
    def act_deterministic(self, obs: np.ndarray) -> np.ndarray:
        return self.agent.act(self.normalizer.observe(obs), deterministic=True)[0].cpu().numpy()

    # -- progress, evaluation and checkpoints ----------------------------------------------
    def wall(self) -> float:
        return self.wall_before + time.perf_counter() - self.started

    def advance(self, n: int = 1) -> None:
        self.step += n
        if self.bar is not None:
            self.bar.update(n)

    def eval_due(self) -> bool:
        last = int(self.rows[-1][0]) if self.rows else 0
        return self.step // self.cfg.eval_every > last // self.cfg.eval_every

    def evaluate_and_checkpoint(self, extra: dict) -> None:
        returns = evaluate(self.act_deterministic, self.eval_env, self.cfg.eval_episodes, self.cfg.seed)
        row = [self.step, float(returns.mean()), float(returns.std()), len(returns), self.wall()]
        self.rows.append(row)
        rng = {"torch": torch.get_rng_state()}
        if torch.cuda.is_available():
            rng["cuda"] = torch.cuda.get_rng_state_all()
        save_checkpoint(self.out / "checkpoint.pt", {
            "config": self.cfg.to_dict(), "spec": dataclasses.asdict(self.spec), "step": self.step,
            "wall_seconds": row[4], "agent": self.agent.state_dict(), "normalizer": self.normalizer.state_dict(),
            "rng": rng, "progress": self.rows, **extra})
        save_checkpoint(self.out / "policy.pt", {
            "config": self.cfg.to_dict(), "spec": dataclasses.asdict(self.spec), "step": self.step,
            "agent": {"actor": self.agent.actor.state_dict(), **({"log_std": self.agent.log_std.detach().clone()}
                                                                  if hasattr(self.agent, "log_std") else {})},
            "normalizer": self.normalizer.state_dict()})
        write_progress(self.out / "progress.csv", self.rows)
        plot_curve(self.out / "curve.png", self.rows,
                   f"{self.cfg.algo.upper()}-{self.cfg.actor} on {self.cfg.env} (seed {self.cfg.seed})")
        if self.bar is not None:
            self.bar.set_postfix(eval_return=f"{row[1]:.1f}")

    def summary(self) -> dict:
        means = [r[1] for r in self.rows]
        return {"run": str(self.out), "algo": self.cfg.algo, "actor": self.cfg.actor, "env": self.cfg.env,
                "seed": self.cfg.seed, "steps": self.step, "final_return": means[-1] if means else math.nan,
                "best_return": max(means) if means else math.nan, "wall_seconds": round(self.wall(), 1),
                "steps_per_second": round(self.step / max(self.wall(), 1e-9), 1)}


def train_off_policy(run: Run, ckpt: dict | None = None) -> None:
    """TD3, DDPG and SAC: interact one step at a time, learn from the shared replay buffer."""
    cfg, spec, agent = run.cfg, run.spec, run.agent
    env = make_env(cfg.env, cfg.max_ep_len)
    log = EpisodeLog(cfg.seed)
    buf = ReplayBuffer(spec.obs_dim, spec.act_dim, min(cfg.replay_size, cfg.steps))
    if ckpt is not None:
        buf.load_state_dict(ckpt["replay"])
        log.load_state_dict(ckpt["episodes"])
        obs = log.replay(env)
    else:
        obs, _ = env.reset(seed=log.seed())
        run.normalizer.update(obs)
    limit = spec.act_limit
    while run.step < cfg.steps:
        if run.step < cfg.start_steps:
            act = ((torch.rand(spec.act_dim) * 2.0 - 1.0) * limit).numpy()
        else:
            act = agent.act(run.normalizer.observe(obs))[0].cpu().numpy()
        obs2, rew, terminated, truncated, _ = env.step(act)
        log.record(0, act)
        run.normalizer.update(obs2)
        buf.add(obs, act, rew, obs2, terminated)  # truncation is not a terminal state
        obs = obs2
        if terminated or truncated:
            log.next_episode()
            obs, _ = env.reset(seed=log.seed())
            run.normalizer.update(obs)
        run.advance()
        if run.step >= cfg.update_after and run.step % cfg.update_every == 0:
            for _ in range(cfg.update_every):
                batch = buf.sample(cfg.batch_size)
                batch = {k: v.to(agent.device) for k, v in batch.items()}
                batch["obs"], batch["next_obs"] = run.normalizer(batch["obs"]), run.normalizer(batch["next_obs"])
                agent.update(batch)
        if run.eval_due() or run.step >= cfg.steps:
            run.evaluate_and_checkpoint({"replay": buf.state_dict(), "episodes": log.state_dict()})
    env.close()


def train(cfg: TrainConfig | None, out, resume: bool = False, progress: bool = True,
          steps: int | None = None) -> dict:
    """Train ``cfg`` into the run folder ``out``, or continue the run there with ``resume``
    (its saved config is used; ``steps`` may extend it). Returns a summary dict."""
    from tqdm.auto import tqdm

    run = Run(cfg, out, resume=resume, steps=steps)
    cfg = run.cfg
    if run.step >= cfg.steps:
        return run.summary()
    with tqdm(total=cfg.steps, initial=run.step, disable=not progress, unit="step", mininterval=0.5,
              desc=f"{cfg.algo}-{cfg.actor} {cfg.env}") as run.bar:
        if cfg.algo in OFF_POLICY:
            train_off_policy(run, run.ckpt)
        else:
            from .ppo import train_ppo
            train_ppo(run, run.ckpt)
    run.bar = None
    run.eval_env.close()
    return run.summary()


def load_policy(run_dir):
    """(config, spec, agent, normaliser) of a run folder's ``policy.pt`` (``weights_only``)."""
    run_dir = Path(run_dir)
    path = run_dir / "policy.pt"
    if not path.exists():
        raise UsageError(f"{run_dir} holds no policy.pt; is it a run folder written by `popsan_lite train` "
                         "that reached its first evaluation?")
    ckpt = load_checkpoint(path)
    cfg = TrainConfig.from_dict(ckpt["config"])
    cfg.device = "cpu"
    spec = EnvSpec(**ckpt["spec"])
    agent = build_agent(cfg, spec)
    agent.load_state_dict(ckpt["agent"])
    normalizer = ObsNormalizer(spec.obs_dim, enabled=cfg.normalize_obs)
    normalizer.load_state_dict(ckpt["normalizer"])
    return cfg, spec, agent, normalizer


def evaluate_run(run_dir, episodes: int = 10, seed: int | None = None) -> dict:
    """Mean and std return of a run's deterministic policy over ``episodes`` evaluation episodes."""
    cfg, spec, agent, normalizer = load_policy(run_dir)
    env = make_env(cfg.env, cfg.max_ep_len)

    def act(obs):
        return agent.act(normalizer.observe(obs), deterministic=True)[0].numpy()
    returns = evaluate(act, env, episodes, cfg.seed if seed is None else seed)
    env.close()
    return {"run": str(run_dir), "env": cfg.env, "algo": cfg.algo, "actor": cfg.actor, "episodes": episodes,
            "mean_return": float(returns.mean()), "std_return": float(returns.std())}


def load_popsan(run_dir):
    """(config, spec, PopSAN, normaliser, post) of a run whose actor is PopSAN.

    ``post`` maps PopSAN's output to the deterministic action: identity for TD3, DDPG and PPO,
    ``limit * tanh`` for SAC (whose PopSAN gives the raw Gaussian mean)."""
    cfg, spec, agent, normalizer = load_policy(run_dir)
    if cfg.actor != "popsan":
        raise UsageError(f"{run_dir} was trained with --actor {cfg.actor}; this command needs a PopSAN run "
                         "(train with --actor popsan)")
    if cfg.algo == "sac":
        return cfg, spec, agent.actor.mean_net, normalizer, lambda a: spec.act_limit * np.tanh(a)
    return cfg, spec, agent.actor, normalizer, lambda a: a
