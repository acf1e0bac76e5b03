"""Export PopSAN's spiking layers to NIR (the Neuromorphic Intermediate Representation), and back.

Graph: Input -> Affine_1 -> CubaLIF_1 -> ... -> Affine_K -> CubaLIF_K -> Output. The population
encoder (Gaussian receptive fields and the IF spike generator) and decoder (firing rate, one
weight vector per action) run on the host, as on Loihi; their parameters travel in the graph's
metadata under ``"popsan_lite"`` so that ``from_nir`` can rebuild the whole actor.

Time in seconds, with dt stated. NIR's CubaLIF is continuous,

    tau_syn dI/dt = -I + w_in S,      tau_mem dv/dt = (v_leak - v) + r I,

and the libraries that import NIR (snnTorch, SpikingJelly, Norse) discretise it with forward
Euler at a step dt given in seconds. One PopSAN timestep is one such step; choosing, as
snnTorch's own exporter does,

    tau_syn = dt / (1 - d_c),   tau_mem = dt / (1 - d_v),   r = tau_mem / dt,   w_in = tau_syn / dt,
    v_leak = 0,   v_reset = 0,   v_threshold = V_th

gives I_t = d_c I_{t-1} + S_t and v_t = d_v v_{t-1} + I_t with both gains 1: Algorithm 1, when
the voltage update uses the current of the same step (S_t is the Affine output W o_t + b), the
reset is to 0 (hard) and the threshold strict. ``dt`` defaults to 1e-4 s (snnTorch's and
SpikingJelly's default); the metadata records it with the integration rule. A simulator that
integrates v with the previous step's current, resets by subtraction or emits several spikes per
step differs (the interoperability table of notebooks/reference/nir.md says which libraries do).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..files import atomic_path
from ..snn.networks import PopSAN, SpikingMLP
from ..snn.neurons import check_hard_reset

DEFAULT_DT = 1e-4  # seconds per PopSAN timestep: snnTorch's and SpikingJelly's default
INTEGRATION = ("forward Euler at step dt; the voltage update uses this step's current "
               "(I_t = d_c I_(t-1) + W o_t + b; v_t = d_v v_(t-1) (1 - o_(t-1)) + I_t); "
               "hard reset to v_reset = 0; spike when v > v_threshold (strict)")


def to_nir(net: PopSAN, dt: float = DEFAULT_DT):
    """The spiking layers of ``net`` as a NIR graph with time constants in seconds for step ``dt``."""
    import nir

    if not dt > 0:
        raise ValueError(f"dt must be a positive number of seconds, got {dt}")
    f32 = lambda t: t.detach().cpu().numpy().astype(np.float32)
    opts = net.snn.options
    check_hard_reset(opts["reset"], "NIR export (reset to v_reset = 0)")
    tau_syn, tau_mem = dt / (1.0 - opts["d_c"]), dt / (1.0 - opts["d_v"])
    n_in = net.snn.layers[0].fc.in_features
    nodes = {"input": nir.Input(input_type={"input": np.array([n_in])})}
    edges, prev = [], "input"
    for k, layer in enumerate(net.snn.layers, start=1):
        n = layer.fc.out_features
        nodes[f"affine{k}"] = nir.Affine(weight=f32(layer.fc.weight), bias=f32(layer.fc.bias))
        nodes[f"lif{k}"] = nir.CubaLIF(tau_syn=np.full(n, tau_syn), tau_mem=np.full(n, tau_mem),
                                       r=np.full(n, tau_mem / dt), v_leak=np.zeros(n),
                                       v_threshold=np.full(n, opts["v_th"]), v_reset=np.zeros(n),
                                       w_in=np.full(n, tau_syn / dt))
        edges += [(prev, f"affine{k}"), (f"affine{k}", f"lif{k}")]
        prev = f"lif{k}"
    nodes["output"] = nir.Output(output_type={"output": np.array([net.snn.layers[-1].fc.out_features])})
    edges.append((prev, "output"))
    host = {"dt": float(dt), "timesteps": net.timesteps, "integration": INTEGRATION,
            "encoding": net.encoder.encoding, "eps": net.encoder.eps,
            "encoder": "Gaussian receptive fields A = exp(-((s - mu) / sigma)^2 / 2) (paper eq. 1), then "
                       "deterministic soft-reset IF spikes (eq. 2) or Bernoulli(A), on the host",
            "encoder_mu": f32(net.encoder.mu), "encoder_sigma": f32(net.encoder.sigma),
            "decoder": "a_j = W_d[j] . (spike count of population j / T) + b_d[j], then act_limit * tanh(a) "
                       "when output is tanh, on the host",
            "decoder_weight": f32(net.decoder.weight), "decoder_bias": f32(net.decoder.bias),
            "output": net.output, "act_limit": net.act_limit, "window": opts["window"]}
    return nir.NIRGraph(nodes=nodes, edges=edges, metadata={"popsan_lite": host})


def export_nir(net: PopSAN, path, dt: float = DEFAULT_DT) -> Path:
    import nir

    path = Path(path)
    graph = to_nir(net, dt)
    with atomic_path(path) as tmp:  # never half a graph, nor an old one destroyed by a failed write
        nir.write(tmp, graph)
    return path


def spiking_layers(graph) -> list:
    """(Affine, CubaLIF) pairs in the order the graph's edges connect them, from its Input."""
    import nir

    succ = {}
    for a, b in graph.edges:
        succ.setdefault(a, []).append(b)
    start = [name for name, node in graph.nodes.items() if isinstance(node, nir.Input)]
    if len(start) != 1:
        raise ValueError("the NIR graph must have exactly one Input node")
    chain, name = [], start[0]
    while succ.get(name):
        if len(succ[name]) != 1:
            raise ValueError(f"node {name!r} branches; popsan_lite reads feed-forward chains only")
        name = succ[name][0]
        chain.append(graph.nodes[name])
    pairs = []
    nodes = [n for n in chain if not isinstance(n, nir.Output)]
    for i in range(0, len(nodes), 2):
        aff, lif = nodes[i], nodes[i + 1] if i + 1 < len(nodes) else None
        if not isinstance(aff, nir.Affine) or not isinstance(lif, nir.CubaLIF):
            raise ValueError("the NIR graph must alternate Affine and CubaLIF nodes (the layers of a spiking MLP)")
        pairs.append((aff, lif))
    if not pairs:
        raise ValueError("the NIR graph holds no Affine -> CubaLIF layer")
    return pairs


def _decays(lif, dt: float | None) -> tuple[float, float, float, float]:
    """(d_c, d_v, v_th, dt) of a CubaLIF written for step dt (read from r = tau_mem / dt if not given)."""
    tau_syn, tau_mem, r = float(lif.tau_syn.flat[0]), float(lif.tau_mem.flat[0]), float(np.asarray(lif.r).flat[0])
    dt = tau_mem / r if dt is None else dt
    if not (np.allclose(lif.w_in, tau_syn / dt) and np.allclose(lif.r, tau_mem / dt) and np.allclose(lif.v_leak, 0)
            and np.allclose(lif.v_reset, 0) and np.allclose(lif.tau_syn, tau_syn) and np.allclose(lif.tau_mem, tau_mem)):
        raise ValueError("a CubaLIF node is not in the discretisable form popsan_lite reads (uniform tau_syn and "
                         "tau_mem, w_in = tau_syn / dt, r = tau_mem / dt, v_leak = v_reset = 0)")
    return 1.0 - dt / tau_syn, 1.0 - dt / tau_mem, float(np.asarray(lif.v_threshold).flat[0]), dt


def from_nir(graph_or_path):
    """Rebuild a network from a NIR graph with time constants for any dt.

    A graph written by ``to_nir`` (it carries the host-side encoder and decoder) gives the whole
    ``PopSAN``; any other chain of Affine -> CubaLIF nodes, such as snnTorch's exporter writes,
    gives the ``SpikingMLP`` of its layers (dt read from r = tau_mem / dt)."""
    import nir

    graph = nir.read(graph_or_path) if isinstance(graph_or_path, (str, Path)) else graph_or_path
    host = graph.metadata.get("popsan_lite")
    dt = float(host["dt"]) if host is not None and "dt" in host else None
    pairs = spiking_layers(graph)
    consts = [_decays(lif, dt) for _, lif in pairs]
    d_c, d_v, v_th, _ = consts[0]
    if any(not np.allclose(c[:3], (d_c, d_v, v_th)) for c in consts):
        raise ValueError("the CubaLIF layers have different decays or thresholds; popsan_lite uses one set")
    weights = [(np.asarray(aff.weight), np.asarray(aff.bias)) for aff, _ in pairs]
    if host is None:
        sizes = [weights[0][0].shape[1], *(w.shape[0] for w, _ in weights)]
        net = SpikingMLP(sizes, d_c=d_c, d_v=d_v, v_th=v_th)
        layers = net.layers
    else:
        mu, dec_w = np.asarray(host["encoder_mu"]), np.asarray(host["decoder_weight"])
        (obs_dim, in_pop), (act_dim, out_pop) = mu.shape, dec_w.shape
        net = PopSAN(obs_dim, act_dim, hidden=tuple(w.shape[0] for w, _ in weights[:-1]),
                     timesteps=int(host["timesteps"]), in_pop=in_pop, out_pop=out_pop,
                     encoding=str(host["encoding"]), act_limit=float(host["act_limit"]), output=str(host["output"]),
                     d_c=d_c, d_v=d_v, v_th=v_th, window=float(host["window"]))
        with torch.no_grad():
            net.encoder.mu.copy_(torch.as_tensor(mu))
            net.encoder.sigma.copy_(torch.as_tensor(np.asarray(host["encoder_sigma"])))
            net.decoder.weight.copy_(torch.as_tensor(dec_w))
            net.decoder.bias.copy_(torch.as_tensor(np.asarray(host["decoder_bias"])))
        layers = net.snn.layers
    with torch.no_grad():
        for layer, (w, b) in zip(layers, weights):
            layer.fc.weight.copy_(torch.as_tensor(w))
            layer.fc.bias.copy_(torch.as_tensor(b))
    return net
