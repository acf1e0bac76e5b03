"""Export PopSAN's spiking layers to NIR (the Neuromorphic Intermediate Representation), and back.

Graph: Input -> Affine_1 -> CubaLIF_1 -> ... -> Affine_K -> CubaLIF_K -> Output. The population
encoder (Gaussian receptive fields and the IF spike generator) and decoder (firing rate, one
weight vector per action) run on the host, as on Loihi; their parameters travel in the graph's
metadata under ``"popsan_lite"`` so that ``from_nir`` can rebuild the whole actor.

Decays. NIR's CubaLIF is continuous: tau_syn dI/dt = -I + w_in S and
tau_mem dv/dt = (v_leak - v) + R I, with reset to v_reset when v > v_threshold. With one PopSAN
step as the time unit (dt = 1) and forward Euler, choosing

    tau_syn = 1 / (1 - d_c) = 2,  w_in = tau_syn,  tau_mem = 1 / (1 - d_v) = 4,  R = tau_mem,
    v_leak = 0,  v_reset = 0,  v_threshold = V_th = 0.5

gives I_t = d_c I_{t-1} + S_t and v_t = d_v v_{t-1} + I_t, which is Algorithm 1 when the voltage
update uses the current of the same step (S_t is the Affine output W o_t + b). A simulator that
integrates v with the previous step's current instead will differ by that one-step ordering.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..snn.networks import PopSAN
from ..snn.neurons import check_hard_reset


def to_nir(net: PopSAN):
    import nir

    f32 = lambda t: t.detach().cpu().numpy().astype(np.float32)  # noqa: E731
    opts = net.snn.options
    check_hard_reset(opts["reset"], "NIR export (reset to v_reset = 0)")
    tau_syn, tau_mem = 1.0 / (1.0 - opts["d_c"]), 1.0 / (1.0 - opts["d_v"])
    n_in = net.snn.layers[0].fc.in_features
    nodes = {"input": nir.Input(input_type={"input": np.array([n_in])})}
    edges, prev = [], "input"
    for k, layer in enumerate(net.snn.layers, start=1):
        n = layer.fc.out_features
        nodes[f"affine{k}"] = nir.Affine(weight=f32(layer.fc.weight), bias=f32(layer.fc.bias))
        nodes[f"lif{k}"] = nir.CubaLIF(tau_syn=np.full(n, tau_syn), tau_mem=np.full(n, tau_mem),
                                       r=np.full(n, tau_mem), v_leak=np.zeros(n),
                                       v_threshold=np.full(n, opts["v_th"]), v_reset=np.zeros(n),
                                       w_in=np.full(n, tau_syn))
        edges += [(prev, f"affine{k}"), (f"affine{k}", f"lif{k}")]
        prev = f"lif{k}"
    nodes["output"] = nir.Output(output_type={"output": np.array([net.snn.layers[-1].fc.out_features])})
    edges.append((prev, "output"))
    host = {"timesteps": net.timesteps, "encoding": net.encoder.encoding, "eps": net.encoder.eps,
            "encoder_mu": f32(net.encoder.mu), "encoder_sigma": f32(net.encoder.sigma),
            "decoder_weight": f32(net.decoder.weight), "decoder_bias": f32(net.decoder.bias),
            "output": net.output, "act_limit": net.act_limit, "window": opts["window"],
            "note": "population encoder and decoder run on the host; see popsan_lite.neuromorphic.nir"}
    return nir.NIRGraph(nodes=nodes, edges=edges, metadata={"popsan_lite": host})


def export_nir(net: PopSAN, path) -> Path:
    import nir

    path = Path(path)
    nir.write(path, to_nir(net))
    return path


def from_nir(graph_or_path) -> PopSAN:
    """Rebuild a PopSAN from a graph written by ``to_nir`` (checks the decay mapping)."""
    import nir

    graph = nir.read(graph_or_path) if isinstance(graph_or_path, (str, Path)) else graph_or_path
    host = graph.metadata.get("popsan_lite")
    if host is None:
        raise ValueError("this NIR graph has no 'popsan_lite' metadata (the host-side encoder and decoder)")
    k, layers = 1, []
    while f"affine{k}" in graph.nodes:
        aff, lif = graph.nodes[f"affine{k}"], graph.nodes[f"lif{k}"]
        tau_syn, tau_mem = float(lif.tau_syn[0]), float(lif.tau_mem[0])
        if not (np.allclose(lif.w_in, tau_syn) and np.allclose(lif.r, tau_mem) and np.allclose(lif.v_leak, 0)
                and np.allclose(lif.v_reset, 0)):
            raise ValueError(f"lif{k} is not in the form popsan_lite writes (w_in = tau_syn, r = tau_mem, "
                             "v_leak = v_reset = 0)")
        layers.append((aff.weight, aff.bias, 1 - 1 / tau_syn, 1 - 1 / tau_mem, float(lif.v_threshold[0])))
        k += 1
    mu = np.asarray(host["encoder_mu"])
    dec_w = np.asarray(host["decoder_weight"])
    obs_dim, in_pop = mu.shape
    act_dim, out_pop = dec_w.shape
    _, _, d_c, d_v, v_th = layers[0]
    net = PopSAN(obs_dim, act_dim, hidden=tuple(w.shape[0] for w, *_ in layers[:-1]),
                 timesteps=int(host["timesteps"]), in_pop=in_pop, out_pop=out_pop,
                 encoding=str(host["encoding"]), act_limit=float(host["act_limit"]), output=str(host["output"]),
                 d_c=d_c, d_v=d_v, v_th=v_th, window=float(host["window"]))
    with torch.no_grad():
        net.encoder.mu.copy_(torch.as_tensor(mu))
        net.encoder.sigma.copy_(torch.as_tensor(np.asarray(host["encoder_sigma"])))
        for layer, (w, b, *_) in zip(net.snn.layers, layers):
            layer.fc.weight.copy_(torch.as_tensor(w))
            layer.fc.bias.copy_(torch.as_tensor(b))
        net.decoder.weight.copy_(torch.as_tensor(dec_w))
        net.decoder.bias.copy_(torch.as_tensor(np.asarray(host["decoder_bias"])))
    return net
