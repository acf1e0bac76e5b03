"""DNN-to-SNN conversion (supplementary Sec. 3; Table 1's "DNN-SNN" rows).

1. Train a deep actor with PopSAN's architecture (``--actor popmlp``): the population
   stimulation A of eq. 1 in, ReLU layers of PopSAN's sizes, non-negative population activities
   out, PopSAN's grouped decoder (``snn.networks.PopMLPActor``).
2. Copy its parameters into a PopSAN with layer-wise rescaling; its neurons are PopSAN's own LIF
   (the paper says LIF and gives no constants; the README's Deviations section measures the
   choice). With lambda_k the maximum activation of layer k on training observations (``convert``
   uses the last 20,000 of the run's replay buffer; lambda_0 = 1: the input A is a rate in [0, 1]),

       W_k^SNN = g * W_k * lambda_(k-1) / lambda_k,     b_k^SNN = g * b_k / lambda_k,

   so that every layer's largest activation maps to the largest firing rate ("bias factor =
   max output of the layer, weight factor = max of the previous layer / max of this layer"); the
   decoder reads rates, so its weights are multiplied by lambda_K to undo the last division.
3. Choose the global factor g in {0.1, 0.2, ..., 1.0} by grid search: the factor with the highest
   average return over the evaluation episodes. Hard reset (H) zeroes the voltage after a
   spike; soft reset (S) subtracts the threshold, keeping the surplus.

The run-folder command (``commands.convert_run``) also reports the converted network's return
on *held-out* episode seeds, since the grid-search return is selected on its own episodes and
is biased upward.
"""
from __future__ import annotations

import torch

from ..snn.networks import PopMLPActor, PopSAN

FACTORS = tuple(round(0.1 * i, 1) for i in range(1, 11))


@torch.no_grad()
def activation_maxima(actor: PopMLPActor, obs: torch.Tensor) -> list[float]:
    """lambda_k: the largest activation of each layer over ``obs`` (normalised observations)."""
    return [max(float(a.max()), 1e-8) for a in actor.activations(obs)]


def conversion_factors(weights, biases, maxima, g: float):
    """Step 2 for every layer: W_k g lambda_(k-1) / lambda_k and b_k g / lambda_k, with lambda_0 = 1 (the
    input is a rate in [0, 1]); returns the lists of rescaled weights and biases (notebook 07's exercise 2)."""
    new_w, new_b, lam_prev = [], [], 1.0
    for W, b, lam in zip(weights, biases, maxima):
        new_w.append(g * W * lam_prev / lam)
        new_b.append(g * b / lam)
        lam_prev = lam
    return new_w, new_b


@torch.no_grad()
def convert(actor: PopMLPActor, maxima, factor: float = 1.0, timesteps: int = 5, reset: str = "hard") -> PopSAN:
    """The converted SNN: a PopSAN whose layers carry the rescaled DNN parameters."""
    hidden = tuple(layer.out_features for layer in actor.layers[:-1])
    net = PopSAN(actor.obs_dim, actor.act_dim, hidden=hidden, timesteps=timesteps, in_pop=actor.encoder.pop,
                 out_pop=actor.decoder.pop, encoding="deterministic", act_limit=actor.act_limit,
                 output=actor.output, reset=reset)
    net.encoder.mu.copy_(actor.encoder.mu)
    net.encoder.sigma.copy_(actor.encoder.sigma)
    weights, biases = conversion_factors([layer.weight for layer in actor.layers],
                                         [layer.bias for layer in actor.layers], maxima, factor)
    for snn_layer, W, b in zip(net.snn.layers, weights, biases):
        snn_layer.fc.weight.copy_(W)
        snn_layer.fc.bias.copy_(b)
    net.decoder.weight.copy_(actor.decoder.weight * maxima[-1])
    net.decoder.bias.copy_(actor.decoder.bias)
    return net


def grid_search(actor: PopMLPActor, maxima, evaluate, timesteps: int = 5, reset: str = "hard",
                factors=FACTORS) -> tuple[float, dict]:
    """Step 3: the factor g with the highest mean of ``evaluate(net)`` (an array of episode
    returns) over ``factors``; returns (g, {g: returns})."""
    search = {g: evaluate(convert(actor, maxima, g, timesteps, reset)) for g in factors}
    best = max(search, key=lambda g: search[g].mean())
    return best, search
