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

ILC-SAN (``snn/ilcsan.py``) adds one recurrent edge: its output layer's spikes of step t reach the same
layer's current at step t + 1 through ``rec{K}``, a NIR Linear holding W_c as one block-diagonal matrix
(each action's population to itself), ``lif{K} -> rec{K} -> lif{K}``; b_c adds to the same current at
every step, so it is folded into ``affine{K}``'s bias. Its readout, the non-spiking integrator
V_t = V_(t-1) + W_d o_t + b_d read as last-mem, mean-mem or max-mem, runs on the host from the output
spikes of every step, as on the chip (``neuromorphic/loihi.py``): it is a linear function of the spike
train that no spiking node needs to compute, and a NIR integrator node would not carry the max-mem
readout; its parameters travel in the metadata with the decoder's.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..files import atomic_path
from ..snn.ilcsan import ILCSAN
from ..snn.networks import PopSAN, SpikingMLP
from ..snn.neurons import check_hard_reset

DEFAULT_DT = 1e-4  # seconds per PopSAN timestep: snnTorch's and SpikingJelly's default
INTEGRATION = ("forward Euler at step dt; the voltage update uses this step's current "
               "(I_t = d_c I_(t-1) + W o_t + b; v_t = d_v v_(t-1) (1 - o_(t-1)) + I_t); "
               "hard reset to v_reset = 0; spike when v > v_threshold (strict)")


def to_nir(net: PopSAN | ILCSAN, dt: float = DEFAULT_DT):
    """The spiking layers of ``net`` (a PopSAN or an ILC-SAN) as a NIR graph with time constants in
    seconds for step ``dt``."""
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
    ilc = isinstance(net, ILCSAN)
    layers = [*net.snn.layers, *([net.out] if ilc else [])]
    for k, layer in enumerate(layers, start=1):
        n = layer.fc.out_features
        bias = layer.fc.bias
        if ilc and layer is net.out:
            rec_w, rec_b = layer.dense()
            bias = bias if rec_b is None else bias + rec_b  # b_c enters the same current at every step
            if rec_w is not None:
                nodes[f"rec{k}"] = nir.Linear(weight=f32(rec_w))
                edges += [(f"lif{k}", f"rec{k}"), (f"rec{k}", f"lif{k}")]
        nodes[f"affine{k}"] = nir.Affine(weight=f32(layer.fc.weight), bias=f32(bias))
        nodes[f"lif{k}"] = nir.CubaLIF(tau_syn=np.full(n, tau_syn), tau_mem=np.full(n, tau_mem),
                                       r=np.full(n, tau_mem / dt), v_leak=np.zeros(n),
                                       v_threshold=np.full(n, opts["v_th"]), v_reset=np.zeros(n),
                                       w_in=np.full(n, tau_syn / dt))
        edges += [(prev, f"affine{k}"), (f"affine{k}", f"lif{k}")]
        prev = f"lif{k}"
    nodes["output"] = nir.Output(output_type={"output": np.array([layers[-1].fc.out_features])})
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
    if ilc:
        host.update({"design": "ilcsan", "connections": net.out.connections, "readout": net.readout,
                     "recurrent": f"lif{len(layers)} -> rec{len(layers)} -> lif{len(layers)}: the output layer's "
                                  "spikes of step t reach its current at step t + 1 (W_c, block-diagonal per "
                                  "action); b_c folded into the affine's bias",
                     "decoder": "V_t = V_(t-1) + W_d[j] . (spikes of population j at step t) + b_d[j]; a_j = "
                                f"act_limit * tanh({net.readout} of V_1..V_T), on the host"})
    return nir.NIRGraph(nodes=nodes, edges=edges, metadata={"popsan_lite": host})


def export_nir(net: PopSAN | ILCSAN, path, dt: float = DEFAULT_DT) -> Path:
    import nir

    path = Path(path)
    graph = to_nir(net, dt)
    with atomic_path(path) as tmp:  # never half a graph, nor an old one destroyed by a failed write
        nir.write(tmp, graph)
    return path


def recurrent_nodes(graph) -> dict:
    """{CubaLIF node name: name of the Linear or Affine node that feeds its own spikes back to it}: the
    recurrent edges ``lif -> rec -> lif`` (ILC-SAN's intra-layer connections)."""
    edges = set(map(tuple, graph.edges))
    return {b: a for a, b in edges if (b, a) in edges and a != b and type(graph.nodes[a]).__name__ in ("Linear", "Affine")}


def spiking_layers(graph) -> list:
    """(Affine, CubaLIF) pairs in the order the graph's edges connect them, from its Input (a recurrent
    edge's node, ``recurrent_nodes``, is not part of the chain)."""
    import nir

    loops = set(recurrent_nodes(graph).values())
    succ = {}
    for a, b in graph.edges:
        if a not in loops and b not in loops:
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
    recurrent = recurrent_nodes(graph)
    design = str(host.get("design", "popsan")) if host is not None else None
    if recurrent and design != "ilcsan":
        raise ValueError("the NIR graph has a recurrent edge; popsan_lite reads one only in an ILC-SAN's output layer "
                         "as export-nir writes it")
    if design == "ilcsan":
        return _ilcsan_from_nir(graph, host, weights, recurrent, (d_c, d_v, v_th))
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


def _ilcsan_from_nir(graph, host, weights, recurrent, consts) -> ILCSAN:
    """The ILC-SAN of a graph ``to_nir`` wrote: b_c comes back folded into the output layer's bias."""
    d_c, d_v, v_th = consts
    mu, dec_w = np.asarray(host["encoder_mu"]), np.asarray(host["decoder_weight"])
    (obs_dim, in_pop), (act_dim, out_pop) = mu.shape, dec_w.shape
    net = ILCSAN(obs_dim, act_dim, hidden=tuple(w.shape[0] for w, _ in weights[:-1]), timesteps=int(host["timesteps"]),
                 in_pop=in_pop, out_pop=out_pop, act_limit=float(host["act_limit"]), output=str(host["output"]),
                 connections=str(host["connections"]), readout=str(host["readout"]), d_c=d_c, d_v=d_v, v_th=v_th,
                 window=float(host["window"]))
    with torch.no_grad():
        net.encoder.mu.copy_(torch.as_tensor(mu))
        net.encoder.sigma.copy_(torch.as_tensor(np.asarray(host["encoder_sigma"])))
        net.decoder.weight.copy_(torch.as_tensor(dec_w))
        net.decoder.bias.copy_(torch.as_tensor(np.asarray(host["decoder_bias"])))
        for layer, (w, b) in zip([*net.snn.layers, net.out], weights):
            layer.fc.weight.copy_(torch.as_tensor(w))
            layer.fc.bias.copy_(torch.as_tensor(b))
        if net.out.conn_bias is not None:
            net.out.conn_bias.zero_()  # folded into fc.bias by to_nir
        if net.out.conn_weight is not None:
            rec = np.asarray(graph.nodes[next(iter(recurrent.values()))].weight)
            P = out_pop
            blocks = np.stack([rec[j * P:(j + 1) * P, j * P:(j + 1) * P] for j in range(act_dim)])
            net.out.conn_weight.copy_(torch.as_tensor(blocks))
    return net
