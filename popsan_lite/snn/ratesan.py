"""RateSAN: the rate-coded spiking actor PopSAN is compared with (paper Sec. 3.2, Fig. 4).

The paper describes it only as a "single neuron representation" of each observation and action
dimension (the authors' earlier spiking DDPG, Tang et al. 2020). A single neuron's rate is
non-negative, so popsan_lite represents each signed dimension with a pair of neurons, one per
sign, as stated in the README's "Deviations":

Each normalised observation s_i (clipped to [-3, 3]) is divided by 3 into [-1, 1] and coded by a
pair of input neurons, one for the positive part and one for the negative part, firing Bernoulli
spikes with probability |s_i| / 3 at every timestep. The same LIF layers as PopSAN follow; each
action is the difference of the firing rates of a pair of output neurons:

    p_(2i) = max(s_i / 3, 0),  p_(2i+1) = max(-s_i / 3, 0),   o_t^(0) ~ Bernoulli(p)
    a_j = fr_(2j) - fr_(2j+1)  in [-1, 1],   action = act_limit * a_j

There is no trainable encoder, so no gradient is needed into the input spikes. ``output="none"``
returns the raw difference (SAC's Gaussian mean), ``"tanh"`` (the default name, kept for one
interface) returns act_limit * a: the difference of rates is already bounded, no tanh is applied.
"""
from __future__ import annotations

import torch
from torch import nn

from .coding import OBS_CLIP
from .networks import SpikingMLP, check_actor_options, check_obs
from .neurons import D_C, D_V, V_TH, WINDOW


class RateSAN(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden=(256, 256), timesteps: int = 5,
                 act_limit: float = 1.0, output: str = "tanh", backward: str = "manual",
                 detach_reset: bool = True, d_c: float = D_C, d_v: float = D_V, v_th: float = V_TH,
                 window: float = WINDOW):
        super().__init__()
        check_actor_options(timesteps, output)
        self.obs_dim, self.act_dim, self.timesteps = obs_dim, act_dim, timesteps
        self.act_limit, self.output = float(act_limit), output
        self.snn = SpikingMLP([2 * obs_dim, *hidden, 2 * act_dim], d_c, d_v, v_th, window, "hard",
                              detach_reset, backward)

    @staticmethod
    def firing_probabilities(s: torch.Tensor) -> torch.Tensor:
        """(B, obs_dim) -> (B, 2 obs_dim): [pos_0, neg_0, pos_1, neg_1, ...] = |s| / 3 split by sign."""
        x = (s / OBS_CLIP).clamp(-1.0, 1.0)
        return torch.stack([x.clamp(min=0.0), (-x).clamp(min=0.0)], dim=-1).flatten(1)

    def input_spikes(self, obs: torch.Tensor) -> torch.Tensor:
        """Bernoulli input spike trains (T, B, 2 obs_dim)."""
        p = self.firing_probabilities(check_obs(obs, self.obs_dim, "RateSAN"))
        return torch.bernoulli(p.expand(self.timesteps, *p.shape))

    def forward(self, obs: torch.Tensor, return_spikes: bool = False):
        x = self.input_spikes(obs)
        trains = self.snn(x)
        fr = trains[-1].mean(0)
        a = fr[:, 0::2] - fr[:, 1::2]  # difference of each output pair's firing rates
        if self.output == "tanh":
            a = self.act_limit * a
        if not return_spikes:
            return a
        return a, {"input": x, **{f"layer{k + 1}": s.detach() for k, s in enumerate(trains)}}
