"""What every algorithm shares: actor construction, checkpointable parts, Polyak averaging."""
from __future__ import annotations

import torch
from torch import nn

from .config import TrainConfig
from .envs import EnvSpec
from .inference import NumpyPopSAN
from .networks import MLPActor, PopSAN, check_obs


def make_actor(cfg: TrainConfig, spec: EnvSpec, output: str = "tanh", act_limit: float | None = None) -> nn.Module:
    """The actor named by ``cfg.actor``: PopSAN, the deep MLP, RateSAN (``ratesan.py``) or the
    deep actor with PopSAN's architecture (``conversion.PopMLPActor``), mapping normalised
    observations to ``act_limit * tanh(a)`` (``output="tanh"``) or the raw ``a`` (``"none"``)."""
    limit = spec.act_limit if act_limit is None else act_limit
    if cfg.actor == "popsan":
        return PopSAN(spec.obs_dim, spec.act_dim, hidden=cfg.hidden, timesteps=cfg.timesteps,
                      in_pop=cfg.in_pop, out_pop=cfg.out_pop, encoding=cfg.encoding,
                      learnable_encoder=not cfg.fixed_encoder, act_limit=limit, output=output,
                      backward=cfg.backward, detach_reset=cfg.detach_reset)
    if cfg.actor == "ratesan":
        from .ratesan import RateSAN
        return RateSAN(spec.obs_dim, spec.act_dim, hidden=cfg.hidden, timesteps=cfg.timesteps, act_limit=limit,
                       output=output, backward=cfg.backward, detach_reset=cfg.detach_reset)
    if cfg.actor == "popmlp":
        from .conversion import PopMLPActor
        return PopMLPActor(spec.obs_dim, spec.act_dim, cfg.hidden, cfg.in_pop, cfg.out_pop, act_limit=limit,
                           output=output, learnable_encoder=not cfg.fixed_encoder)
    return MLPActor(spec.obs_dim, spec.act_dim, cfg.hidden, act_limit=limit, output=output)


def adam(params, lr: float | None = None) -> torch.optim.Adam:
    """Adam with the fused multi-tensor kernel (same update rule, far fewer small ops per step)."""
    kwargs = {} if lr is None else {"lr": lr}
    return torch.optim.Adam(params, fused=True, **kwargs)


@torch.no_grad()
def polyak_update(target: nn.Module, source: nn.Module, polyak: float) -> None:
    """theta_targ <- polyak * theta_targ + (1 - polyak) * theta (one fused lerp for all tensors)."""
    torch._foreach_lerp_(list(target.parameters()), list(source.parameters()), 1.0 - polyak)


class Agent:
    """Base class: subclasses fill ``self.parts`` (name -> module or optimiser) and implement
    ``act(obs, deterministic)`` on normalised observations and ``update(batch)``."""

    parts: dict

    def __init__(self, cfg: TrainConfig, spec: EnvSpec):
        self.cfg, self.spec = cfg, spec
        self.device = torch.device(cfg.device)
        self.parts = {}
        self.version = 0  # bumped whenever parameters change; invalidates the single-obs cache
        self._single, self._single_version = None, -1

    def single_obs_net(self, net: nn.Module, obs: torch.Tensor):
        """The NumPy event-driven copy of PopSAN ``net`` for a one-observation batch on the CPU
        (``inference.NumpyPopSAN``, rebuilt after every update), or None where it does not apply."""
        if (obs.shape[0] != 1 or self.device.type != "cpu" or not isinstance(net, PopSAN)
                or net.encoder.encoding != "deterministic" or net.snn.options["reset"] != "hard"):
            return None
        if self._single_version != self.version:
            self._single, self._single_version = NumpyPopSAN(net), self.version
        return self._single

    def forward_single(self, net: nn.Module, obs: torch.Tensor) -> torch.Tensor:
        """``net(obs)``, through the NumPy fast path when ``obs`` is a single CPU observation."""
        fast = self.single_obs_net(net, obs)
        if fast is None:
            return net(obs)
        check_obs(obs, net.obs_dim, "PopSAN")
        return torch.from_numpy(fast(obs[0].numpy())).unsqueeze(0)

    def state_dict(self, optimisers: bool = True) -> dict:
        return {name: part.state_dict() for name, part in self.parts.items()
                if optimisers or not isinstance(part, torch.optim.Optimizer)}

    def load_state_dict(self, state: dict) -> None:
        for name, part in self.parts.items():
            if name in state:
                part.load_state_dict(state[name])
        self.version += 1

    @property
    def actor(self) -> nn.Module:
        return self.parts["actor"]


def build_agent(cfg: TrainConfig, spec: EnvSpec) -> Agent:
    if cfg.algo in ("td3", "ddpg"):
        from .td3 import TD3
        return TD3(cfg, spec)
    if cfg.algo == "sac":
        from .sac import SAC
        return SAC(cfg, spec)
    from .ppo import PPO
    return PPO(cfg, spec)
