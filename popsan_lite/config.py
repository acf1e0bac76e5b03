"""Training configuration: every hyperparameter, with the paper's defaults (supplementary Sec. 2).

``TrainConfig`` holds one run's settings; ``make_config(algo, actor, env, **overrides)`` fills in
the defaults that depend on the algorithm, the actor and the task (DESIGN.md section 3), and the
command line exposes every field as ``--field-name``. The resolved config is written to the
run folder's ``config.json``.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

ALGOS = ("td3", "ddpg", "sac", "ppo")
ACTORS = ("popsan", "mlp", "ratesan", "popmlp")  # popmlp: deep actor with PopSAN's architecture
SPIKING = ("popsan", "ratesan")
OFF_POLICY = ("td3", "ddpg", "sac")


class UsageError(ValueError):
    """A mistake in what the user asked for; the command line prints it as one sentence."""


@dataclass
class TrainConfig:
    algo: str = "td3"
    actor: str = "popsan"
    env: str = "Pendulum-v1"
    steps: int = 1_000_000
    seed: int = 0
    device: str = "cpu"
    threads: int = 1
    # common (supplementary Sec. 2)
    gamma: float = 0.99
    polyak: float = 0.995  # soft target update factor 0.005
    batch_size: int = 100  # PPO: minibatch size
    replay_size: int = 1_000_000
    max_ep_len: int = 1000  # cap on the registered time limit
    normalize_obs: bool = True
    hidden: tuple = (256, 256)
    # off-policy schedule (reference code)
    start_steps: int = 10_000
    update_after: int = 1_000
    update_every: int = 50
    # evaluation protocol
    eval_every: int = 10_000
    eval_episodes: int = 10
    # learning rates (None: the default of this algorithm and actor)
    actor_lr: float | None = None
    critic_lr: float | None = None
    log_std_lr: float | None = None  # SAC-PopSAN's log-std network
    # TD3 / DDPG
    act_noise: float = 0.1
    target_noise: float | None = None
    noise_clip: float = 0.5
    policy_delay: int | None = None
    twin_critics: bool | None = None
    # SAC
    alpha: float = 0.2
    # PPO
    num_envs: int = 10
    rollout_steps: int = 200  # per environment and iteration
    clip_ratio: float = 0.2
    ent_coef: float = 0.001
    vf_coef: float = 0.5
    gae_lambda: float = 0.95
    epochs: int = 25
    log_std_init: float = -0.5
    # PopSAN
    timesteps: int = 5
    in_pop: int = 10
    out_pop: int = 10
    encoding: str | None = None
    fixed_encoder: bool = False
    backward: str = "manual"
    detach_reset: bool = True
    # bookkeeping (written by the trainer)
    version: str = field(default="", metadata={"cli": False})
    commit: str = field(default="", metadata={"cli": False})
    command: str = field(default="", metadata={"cli": False})

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise UsageError(f"config has unknown fields {sorted(unknown)}; was it written by a newer popsan_lite?")
        d = dict(d)
        if "hidden" in d:
            d["hidden"] = tuple(d["hidden"])
        return cls(**d)


def default_encoding(algo: str, env: str) -> str:
    """TD3/DDPG-PopSAN: probabilistic for Hopper and Walker2d, deterministic otherwise; SAC, PPO:
    deterministic (supplementary Sec. 2)."""
    if algo in ("td3", "ddpg") and env.split("-")[0] in ("Hopper", "Walker2d"):
        return "probabilistic"
    return "deterministic"


def make_config(algo: str = "td3", actor: str = "popsan", env: str = "Pendulum-v1", **overrides) -> TrainConfig:
    """Resolve the defaults of DESIGN.md section 3 for ``algo``, ``actor`` and ``env``.

    ``overrides`` set any field; a value of None keeps the default.
    """
    if algo not in ALGOS:
        raise UsageError(f"unknown algorithm {algo!r}; choose one of {', '.join(ALGOS)}")
    if actor not in ACTORS:
        raise UsageError(f"unknown actor {actor!r}; choose one of {', '.join(ACTORS)}")
    names = {f.name for f in dataclasses.fields(TrainConfig)}
    bad = set(overrides) - names
    if bad:
        raise UsageError(f"unknown option(s) {sorted(bad)}")
    cfg = TrainConfig(algo=algo, actor=actor, env=env,
                      **{k: v for k, v in overrides.items() if v is not None})
    spiking = actor in SPIKING
    if cfg.actor_lr is None:
        cfg.actor_lr = {("ppo", True): 5e-6, ("ppo", False): 1e-4}.get((algo, spiking), 1e-4 if spiking else 1e-3)
    if cfg.critic_lr is None:
        cfg.critic_lr = 1e-4 if algo == "ppo" else 1e-3
    if cfg.log_std_lr is None:
        cfg.log_std_lr = 1e-3 if (algo == "sac" and actor != "mlp") else cfg.actor_lr
    if cfg.policy_delay is None:
        cfg.policy_delay = 2 if algo == "td3" else 1
    if cfg.twin_critics is None:
        cfg.twin_critics = algo in ("td3", "sac")
    if cfg.target_noise is None:
        cfg.target_noise = 0.2 if algo == "td3" else 0.0
    if cfg.encoding is None:
        cfg.encoding = default_encoding(algo, env)
    validate(cfg)
    return cfg


def validate(cfg: TrainConfig) -> None:
    """Raise a UsageError naming the first invalid option and what would be valid."""
    positive_ints = ["steps", "batch_size", "replay_size", "max_ep_len", "update_every", "eval_every",
                     "eval_episodes", "num_envs", "rollout_steps", "epochs", "timesteps", "in_pop",
                     "out_pop", "policy_delay", "threads"]
    for name in positive_ints:
        if getattr(cfg, name) < 1:
            raise UsageError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(cfg, name)}")
    for name in ("start_steps", "update_after"):
        if getattr(cfg, name) < 0:
            raise UsageError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(cfg, name)}")
    for name in ("actor_lr", "critic_lr", "log_std_lr"):
        if not getattr(cfg, name) > 0:
            raise UsageError(f"--{name.replace('_', '-')} must be positive, got {getattr(cfg, name)}")
    for name in ("gamma", "polyak", "gae_lambda"):
        if not 0.0 <= getattr(cfg, name) <= 1.0:
            raise UsageError(f"--{name.replace('_', '-')} must lie in [0, 1], got {getattr(cfg, name)}")
    if cfg.encoding not in ("deterministic", "probabilistic"):
        raise UsageError(f"--encoding must be deterministic or probabilistic, got {cfg.encoding!r}")
    if cfg.backward not in ("manual", "autograd"):
        raise UsageError(f"--backward must be manual or autograd, got {cfg.backward!r}")
    if cfg.algo == "ppo" and cfg.batch_size > cfg.num_envs * cfg.rollout_steps:
        raise UsageError(f"the PPO minibatch (--batch-size {cfg.batch_size}) is larger than one rollout "
                         f"(--num-envs x --rollout-steps = {cfg.num_envs * cfg.rollout_steps})")
    if not cfg.device.startswith(("cpu", "cuda", "mps")):
        raise UsageError(f"--device must be cpu, cuda, cuda:N or mps, got {cfg.device!r}")
