"""RateSAN: the rate-coded spiking actor PopSAN is compared with (paper Sec. 3.2, Fig. 4).

The paper describes it only as a "single neuron representation" of each observation and action
dimension: the spiking actor of Tang et al. 2020 (IROS; its public code,
``combra-lab/spiking-ddpg-mapless-navigation``, ``sddpg_networks.py``, ``utility.py``,
``sddpg_agent.py``). As that code does:

* each signed observation is split over two input neurons, its positive and its negative part
  (``ddpg_state_2_spike_value_state``), each scaled into [0, 1] and firing Bernoulli spikes with
  that probability at every timestep (``_state_2_state_spikes``). popsan_lite scales by the
  normaliser's clip, 3: s_i in [-3, 3];
* the same current-based LIF layers follow (its constants are PopSAN's: d_c = 1/2, d_v = 3/4,
  V_th = 0.5, window 0.5);
* each action is read from **one** output neuron, its firing rate over the T steps in [0, 1]
  (``ActorNetSpiking.forward``: ``fc4_sumspike / batch_window``), mapped affinely onto the
  action range as the source maps it onto its wheel speeds:

    p_(2i) = max(s_i / 3, 0),  p_(2i+1) = max(-s_i / 3, 0),   o_t^(0) ~ Bernoulli(p)
    fr_j = (1/T) sum_t o_t,j  in [0, 1],   action_j = act_limit * (2 fr_j - 1)

``rate_output="pairs"`` keeps the earlier design of this package instead (two output neurons per
action, the action the difference of their rates: a_j = fr_(2j) - fr_(2j+1) in [-1, 1]), a
deviation notebooks/reference/deviations.md describes. There is no trainable encoder, so no gradient is needed into the
input spikes. ``output="none"`` returns the value in [-1, 1] before ``act_limit`` (SAC's Gaussian
mean); ``"tanh"`` (the name kept for one interface) returns it times act_limit: a rate is already
bounded, so no tanh is applied.
"""
from __future__ import annotations

import torch
from torch import nn

from .coding import OBS_CLIP
from .networks import SpikingMLP, check_actor_options, check_obs
from .neurons import D_C, D_V, V_TH, WINDOW

RATE_OUTPUTS = ("single", "pairs")  # one output neuron per action (Tang et al. 2020), or a difference of two


class RateSAN(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden=(256, 256), timesteps: int = 5,
                 act_limit: float = 1.0, output: str = "tanh", backward: str = "manual",
                 detach_reset: bool = True, d_c: float = D_C, d_v: float = D_V, v_th: float = V_TH,
                 window: float = WINDOW, rate_output: str = "single"):
        super().__init__()
        check_actor_options(timesteps, output)
        if rate_output not in RATE_OUTPUTS:
            raise ValueError(f"rate_output must be one of {RATE_OUTPUTS}, got {rate_output!r}")
        self.obs_dim, self.act_dim, self.timesteps = obs_dim, act_dim, timesteps
        self.act_limit, self.output, self.rate_output = float(act_limit), output, rate_output
        per_action = 1 if rate_output == "single" else 2
        self.snn = SpikingMLP([2 * obs_dim, *hidden, per_action * act_dim], d_c, d_v, v_th, window, "hard",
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
        fr = trains[-1].mean(0)  # firing rates over the T steps, in [0, 1]
        if self.rate_output == "single":
            a = 2.0 * fr - 1.0  # one neuron per action: its rate, mapped affinely onto [-1, 1]
        else:
            a = fr[:, 0::2] - fr[:, 1::2]  # difference of each output pair's firing rates
        if self.output == "tanh":
            a = self.act_limit * a
        if not return_spikes:
            return a
        return a, {"input": x, **{f"layer{k + 1}": s.detach() for k, s in enumerate(trains)}}
