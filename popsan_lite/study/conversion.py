"""DNN-to-SNN conversion (supplementary Sec. 3; Table 1's "DNN-SNN" rows).

1. Train a deep actor with PopSAN's architecture (``--actor popmlp``): the population
   stimulation A of eq. 1 in, ReLU layers of PopSAN's sizes, non-negative population activities
   out, PopSAN's grouped decoder (``snn.networks.PopMLPActor``).
2. Copy its parameters into a PopSAN with layer-wise rescaling; its neurons are PopSAN's own LIF
   (the paper says LIF and gives no constants; notebooks/reference/deviations.md measures the
   choice). With lambda_k the maximum activation of layer k on training observations (``convert``
   uses the last 20,000 of the run's replay buffer; lambda_0 = 1: the input A is a rate in [0, 1]),

       W_k^SNN = g * W_k * lambda_(k-1) / lambda_k,     b_k^SNN = g * b_k / lambda_k,

   so that every layer's largest activation maps to the largest firing rate ("bias factor =
   max output of the layer, weight factor = max of the previous layer / max of this layer"); the
   decoder reads rates, so its weights are multiplied by lambda_K to undo the last division.
3. Choose the global factor g in {0.1, 0.2, ..., 1.0} by grid search: the factor with the highest
   average return over the evaluation episodes. Hard reset (H) zeroes the voltage after a
   spike; soft reset (S) subtracts the threshold, keeping the surplus (reset by subtraction).

Two choices the paper leaves open are options, so that experiment can settle them:

* the neuron (``NEURONS``): ``lif``, PopSAN's current-based LIF (d_c 0.5, d_v 0.75, V_th 0.5; the
  default, as the paper's "LIF" reads), or ``if``, integrate-and-fire (d_c 0, d_v 1, V_th 1: the
  neuron whose firing rate is proportional to its input, Rueckauer et al. 2017; Han et al. 2020);
* the normalisation (``parse_norm``): ``max``, lambda_k the layer's maximum (the default), or
  ``pP`` (``p99.9``), the P-th percentile of the layer's non-zero activations, Rueckauer et al.
  2017's robust normalisation, which one outlying activation cannot set.

The run-folder command (``commands.convert_run``) also reports the converted network's return
on *held-out* episode seeds, since the grid-search return is selected on its own episodes and
is biased upward.
"""
from __future__ import annotations

import math

import numpy as np
import torch

from ..snn.networks import PopMLPActor, PopSAN
from ..snn.neurons import D_C, D_V, V_TH

FACTORS = tuple(round(0.1 * i, 1) for i in range(1, 11))
# the converted network's neuron: (d_c, d_v, V_th) of Algorithm 1's update
NEURONS = {"lif": {"d_c": D_C, "d_v": D_V, "v_th": V_TH}, "if": {"d_c": 0.0, "d_v": 1.0, "v_th": 1.0}}
NORMS_HELP = "max (each layer's largest activation) or pP, the P-th percentile of its non-zero activations (p99.9)"


def parse_norm(norm: str) -> float | None:
    """``"max"`` -> None; ``"p99.9"`` -> 99.9; anything else is refused in one sentence."""
    if norm == "max":
        return None
    try:
        p = float(norm[1:]) if norm.startswith("p") else math.nan
    except ValueError:
        p = math.nan
    if not 0 < p <= 100:  # NaN fails too
        raise ValueError(f"the normalisation must be {NORMS_HELP}, got {norm!r}")
    return p


@torch.no_grad()
def activation_maxima(actor: PopMLPActor, obs: torch.Tensor, norm: str = "max") -> list[float]:
    """lambda_k of each layer over ``obs`` (normalised observations): its largest activation (``norm="max"``),
    or the P-th percentile of its non-zero activations (``"pP"``; Rueckauer et al. 2017)."""
    p = parse_norm(norm)
    out = []
    for a in actor.activations(obs):
        if p is None:
            out.append(max(float(a.max()), 1e-8))
        else:
            nonzero = a[a > 0].double().cpu().numpy()
            out.append(max(float(np.percentile(nonzero, p)), 1e-8) if nonzero.size else 1e-8)
    return out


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
def convert(actor: PopMLPActor, maxima, factor: float = 1.0, timesteps: int = 5, reset: str = "hard",
            neuron: str = "lif") -> PopSAN:
    """The converted SNN: a PopSAN whose layers carry the rescaled DNN parameters, with ``neuron``'s
    constants (``NEURONS``)."""
    if neuron not in NEURONS:
        raise ValueError(f"the neuron must be one of {', '.join(NEURONS)}, got {neuron!r}")
    hidden = tuple(layer.out_features for layer in actor.layers[:-1])
    net = PopSAN(actor.obs_dim, actor.act_dim, hidden=hidden, timesteps=timesteps, in_pop=actor.encoder.pop,
                 out_pop=actor.decoder.pop, encoding="deterministic", act_limit=actor.act_limit,
                 output=actor.output, reset=reset, **NEURONS[neuron])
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
                factors=FACTORS, neuron: str = "lif") -> tuple[float, dict]:
    """Step 3: the factor g with the highest mean of ``evaluate(net)`` (an array of episode
    returns) over ``factors``; returns (g, {g: returns})."""
    search = {g: evaluate(convert(actor, maxima, g, timesteps, reset, neuron)) for g in factors}
    best = max(search, key=lambda g: search[g].mean())
    return best, search
