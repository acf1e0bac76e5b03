"""DNN-to-SNN conversion (supplementary Sec. 3; Table 2's "DNN-SNN" rows).

1. Train a deep actor with PopSAN's architecture (``--actor popmlp``): the population
   stimulation A of eq. 1 in, ReLU layers of PopSAN's sizes, non-negative population activities
   out, PopSAN's grouped decoder (``PopMLPActor``).
2. Copy its parameters into a PopSAN with layer-wise rescaling. With lambda_k the maximum
   activation of layer k on training observations (lambda_0 = 1: the input A is a rate in [0, 1]),

       W_k^SNN = g * W_k * lambda_(k-1) / lambda_k,     b_k^SNN = g * b_k / lambda_k,

   so that every layer's largest activation maps to the largest firing rate ("bias factor =
   max output of the layer, weight factor = max of the previous layer / max of this layer"); the
   decoder reads rates, so its weights are multiplied by lambda_K to undo the last division.
3. Choose the global factor g in {0.1, 0.2, ..., 1.0} by grid search: the factor with the highest
   average return over the evaluation episodes. Hard reset (H) zeroes the voltage after a
   spike; soft reset (S) subtracts the threshold, keeping the surplus.

``convert_run`` also reports the converted network's return on *held-out* episode seeds, since
the grid-search return is selected on its own episodes and is biased upward.
"""
from __future__ import annotations

import json
from pathlib import Path

import torch
from torch import nn

from .coding import PopulationDecoder, PopulationEncoder
from .networks import OUTPUTS, PopSAN, check_obs

FACTORS = tuple(round(0.1 * i, 1) for i in range(1, 11))


class PopMLPActor(nn.Module):
    """The deep actor with PopSAN's architecture (for conversion): A -> ReLU layers -> decoder."""

    def __init__(self, obs_dim: int, act_dim: int, hidden=(256, 256), in_pop: int = 10, out_pop: int = 10,
                 act_limit: float = 1.0, output: str = "tanh", learnable_encoder: bool = True):
        super().__init__()
        if output not in OUTPUTS:
            raise ValueError(f"output must be one of {OUTPUTS}, got {output!r}")
        self.obs_dim, self.act_dim, self.act_limit, self.output = obs_dim, act_dim, float(act_limit), output
        self.encoder = PopulationEncoder(obs_dim, in_pop, "deterministic", learnable_encoder, manual_grad=False)
        sizes = [obs_dim * in_pop, *hidden, act_dim * out_pop]
        self.layers = nn.ModuleList(nn.Linear(i, o) for i, o in zip(sizes[:-1], sizes[1:]))
        self.decoder = PopulationDecoder(act_dim, out_pop)

    def activations(self, s: torch.Tensor) -> list[torch.Tensor]:
        """The post-ReLU activity of every layer (the last one is the output populations)."""
        h = self.encoder.stimulation(check_obs(s, self.obs_dim, "PopMLPActor")).flatten(1)
        acts = []
        for layer in self.layers:
            h = torch.relu(layer(h))
            acts.append(h)
        return acts

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        a = self.decoder(self.activations(s)[-1])
        return self.act_limit * torch.tanh(a) if self.output == "tanh" else a


@torch.no_grad()
def activation_maxima(actor: PopMLPActor, obs: torch.Tensor) -> list[float]:
    """lambda_k: the largest activation of each layer over ``obs`` (normalised observations)."""
    return [max(float(a.max()), 1e-8) for a in actor.activations(obs)]


@torch.no_grad()
def convert(actor: PopMLPActor, maxima, factor: float = 1.0, timesteps: int = 5, reset: str = "hard") -> PopSAN:
    """The converted SNN: a PopSAN whose layers carry the rescaled DNN parameters."""
    hidden = tuple(layer.out_features for layer in actor.layers[:-1])
    net = PopSAN(actor.obs_dim, actor.act_dim, hidden=hidden, timesteps=timesteps, in_pop=actor.encoder.pop,
                 out_pop=actor.decoder.pop, encoding="deterministic", act_limit=actor.act_limit,
                 output=actor.output, reset=reset)
    net.encoder.mu.copy_(actor.encoder.mu)
    net.encoder.sigma.copy_(actor.encoder.sigma)
    lam_prev = 1.0
    for snn_layer, layer, lam in zip(net.snn.layers, actor.layers, maxima):
        snn_layer.fc.weight.copy_(factor * layer.weight * lam_prev / lam)
        snn_layer.fc.bias.copy_(factor * layer.bias / lam)
        lam_prev = lam
    net.decoder.weight.copy_(actor.decoder.weight * maxima[-1])
    net.decoder.bias.copy_(actor.decoder.bias)
    return net


def training_observations(run_dir, normalizer, limit: int = 20_000) -> torch.Tensor:
    """Normalised training observations: the replay buffer of an off-policy run's checkpoint."""
    from .runs import load_checkpoint

    ckpt = load_checkpoint(Path(run_dir) / "checkpoint.pt")
    replay = ckpt.get("replay") or {}
    if "obs" not in replay or replay["obs"].numel() == 0:
        raise ValueError(f"{run_dir} has no replay buffer to record activation maxima from "
                         "(convert needs a run trained with td3, ddpg or sac)")
    return normalizer(replay["obs"][-limit:])


def convert_run(run_dir, timesteps: int = 5, reset: str = "hard", episodes: int = 10, factors=FACTORS) -> dict:
    """Convert a ``--actor popmlp`` run, grid-search the factor, report returns (JSON-ready)."""
    from .config import UsageError
    from .envs import EVAL_STREAM, episode_seed, make_env
    from .runs import evaluate, write_json
    from .train import load_policy

    cfg, spec, agent, normalizer = load_policy(run_dir)
    if cfg.actor != "popmlp":
        raise UsageError(f"{run_dir} was trained with --actor {cfg.actor}; conversion needs a deep actor with "
                         "PopSAN's architecture (train with --actor popmlp)")
    if reset not in ("hard", "soft"):
        raise UsageError(f"--reset must be hard or soft, got {reset!r}")
    actor = agent.actor if cfg.algo != "sac" else None
    if actor is None:
        raise UsageError("conversion of SAC's stochastic actor is not supported; use td3 or ddpg")
    obs = training_observations(run_dir, normalizer)
    maxima = activation_maxima(actor, obs)
    env = make_env(cfg.env, cfg.max_ep_len)

    def policy(net):
        def act(o):
            with torch.no_grad():
                return net(normalizer.observe(o))[0].numpy()
        return act

    dnn = evaluate(policy(actor), env, episodes, cfg.seed)
    search = {}
    for g in factors:
        search[g] = evaluate(policy(convert(actor, maxima, g, timesteps, reset)), env, episodes, cfg.seed)
    best = max(search, key=lambda g: search[g].mean())
    held_out_seeds = [episode_seed(cfg.seed + 1_000_003, EVAL_STREAM, i) for i in range(episodes)]
    held = evaluate(policy(convert(actor, maxima, best, timesteps, reset)), env, episodes, cfg.seed, seeds=held_out_seeds)
    env.close()
    result = {"run": str(run_dir), "env": cfg.env, "algo": cfg.algo, "timesteps": timesteps, "reset": reset,
              "episodes": episodes, "activation_maxima": [round(m, 4) for m in maxima], "factor": best,
              "mean_return": float(search[best].mean()), "std_return": float(search[best].std()),
              "held_out_mean_return": float(held.mean()), "held_out_std_return": float(held.std()),
              "dnn_mean_return": float(dnn.mean()),
              "grid": {str(g): round(float(r.mean()), 2) for g, r in search.items()}}
    write_json(Path(run_dir) / f"conversion_T{timesteps}_{reset}.json", result)
    return result


def load_conversions(run_dir) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(Path(run_dir).glob("conversion_T*_*.json"))]
