"""How the spiking layers behave on a batch: dead, saturated and gradient-blocked neurons.

With the rectangular pseudo-gradient (supplementary eq. 7), a neuron passes gradient at step t
only if its voltage lies in the window ``|v_t - V_th| < a``. A layer whose neurons never fire
(dead) or fire at every step (saturated) carries no information, and an output neuron whose
voltage never enters the window passes no gradient at all: when that holds for every output
neuron, the actor stops learning (a PopSAN-TD3 Hopper run once collapsed to a constant saturated
action this way). ``spike_statistics`` measures these fractions; the training loops log them to
``metrics.csv`` (``rl/runs.py``).
"""
from __future__ import annotations

import torch


@torch.no_grad()
def layer_statistics(snn, x: torch.Tensor) -> list[dict]:
    """Per LIF layer of ``snn`` (a ``SpikingMLP``) driven by input spikes ``x`` (T, B, N_0).

    For each layer: ``dead`` = fraction of neurons that never fire (any step, any sample),
    ``saturated`` = fraction that fire at every step for every sample, ``no_gradient`` = fraction
    whose voltage never enters the pseudo-gradient window. Runs the reference step loop
    (Algorithm 1) to see the voltages; draws no random numbers.
    """
    states = [layer.init_state(x.shape[1]) for layer in snn.layers]
    fired = [torch.zeros_like(s[0], dtype=torch.bool) for s in states]  # ever fired (B, N)
    silent = [torch.zeros_like(s[0], dtype=torch.bool) for s in states]  # ever silent
    in_window = [torch.zeros_like(s[0], dtype=torch.bool) for s in states]
    for t in range(x.shape[0]):
        o = x[t]
        for k, layer in enumerate(snn.layers):
            o, states[k] = layer(o, states[k])
            v = states[k][1]
            fired[k] |= o > 0
            silent[k] |= o == 0
            in_window[k] |= (v - layer.v_th).abs() < layer.window
    return [{"dead": float((~f.any(0)).float().mean()), "saturated": float((~s.any(0)).float().mean()),
             "no_gradient": float((~w.any(0)).float().mean())}
            for f, s, w in zip(fired, silent, in_window)]


def trace_statistics(traces) -> list[dict]:
    """``layer_statistics``'s numbers from recorded traces: one ``(spikes, voltages, v_th, window)`` per layer,
    spikes and voltages (T, B, N) (what ``traces(obs)`` of ILC-SAN and MDC-SAN gives)."""
    out = []
    for o, v, v_th, window in traces:
        fired, silent, in_window = (o > 0).any(0), (o == 0).any(0), ((v - v_th).abs() < window).any(0)
        out.append({"dead": float((~fired.any(0)).float().mean()), "saturated": float((~silent.any(0)).float().mean()),
                    "no_gradient": float((~in_window.any(0)).float().mean())})
    return out


@torch.no_grad()
def spike_statistics(net, obs: torch.Tensor) -> dict:
    """``layer_statistics`` of a spiking actor (PopSAN, RateSAN; ILC-SAN and MDC-SAN through their ``traces``)
    on normalised observations,
    flattened to ``{"layer1_dead": ..., "layer1_saturated": ..., ..., "output_no_gradient": ...}``.

    The random state is restored afterwards, so monitoring never changes a training run (the
    probabilistic encoder and RateSAN draw their input spikes)."""
    devices = [obs.device] if obs.device.type == "cuda" else []
    with torch.random.fork_rng(devices=devices):
        stats = trace_statistics(net.traces(obs)) if hasattr(net, "traces") else layer_statistics(
            net.snn, net.input_spikes(obs))
    out = {}
    for k, layer in enumerate(stats, start=1):
        out[f"layer{k}_dead"], out[f"layer{k}_saturated"] = layer["dead"], layer["saturated"]
    out["output_no_gradient"] = stats[-1]["no_gradient"]
    return out


# Beyond 3, 1 - tanh^2 < 0.01: the critic's gradient reaches the network a hundredfold weakened or less
TANH_SATURATED = 3.0


@torch.no_grad()
def activation_statistics(actor, obs: torch.Tensor) -> dict:
    """How a deep actor (``MLPActor`` or ``PopMLPActor``) behaves on normalised observations.

    Per ReLU layer, ``layer{k}_dead``: the fraction of units that are zero on every sample (for a
    ``PopMLPActor`` the last layer is the output populations, and with bounded outputs
    ``layer{k}_saturated`` is the fraction at the bound 1 on every sample). Of the pre-tanh output
    a: ``pre_tanh_min`` and ``pre_tanh_max`` (its range over the batch and the action dimensions)
    and ``tanh_saturated``, the fraction of entries with |a| > 3. A collapse to a constant
    saturated action shows as ``tanh_saturated`` near 1 with the range far from zero (issue: a
    ``popmlp`` Hopper run had pre-tanh outputs 7.6-28 on every buffer state at 5k steps).
    """
    acts = actor.activations(obs)
    out = {}
    for k, h in enumerate(acts, start=1):
        out[f"layer{k}_dead"] = float((h <= 0).all(0).float().mean())
    if getattr(actor, "out_activation", "relu") == "bounded":
        out[f"layer{len(acts)}_saturated"] = float((acts[-1] >= 1).all(0).float().mean())
    a = actor.pre_output(obs)
    out["pre_tanh_min"], out["pre_tanh_max"] = float(a.min()), float(a.max())
    out["tanh_saturated"] = float((a.abs() > TANH_SATURATED).float().mean())
    return out
