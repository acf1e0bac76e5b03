"""Energy per inference from operation counts (paper Table 2, the hardware table), and what such a
model can say.

PopSAN on Loihi: operation counts from the integer simulator (``neuromorphic.loihi.Counters``) on real
episodes, times per-operation energies published for Loihi by Davies et al., "Loihi: A
Neuromorphic Manycore Processor with On-Chip Learning", IEEE Micro 38(1), 2018, Table 2:
synaptic spike operation at least 23.6 pJ (a minimum: the figure grows with the synapse format),
neuron update 81 pJ active / 52 pJ inactive, spike delivered within a tile 1.7 pJ, one hop
between tiles 3.0-4.0 pJ (3.5 used; the number of hops depends on the placement, 1 is assumed).
"Active" is taken here as a compartment that fires in that step (an assumption; notebook 11
shows the sensitivity of the total to every figure).

The deep actor: multiply-accumulates of its three layers times Horowitz, "Computing's energy
problem (and what we can do about it)", ISSCC 2014, 45 nm: fp32 multiply 3.7 pJ, fp32 add 0.9 pJ.
That counts arithmetic only. It leaves out memory traffic (5 pJ per 32-bit read from an 8 KB SRAM,
640 pJ per 32-bit read from DRAM: the 32-bit figures of Han et al., "Learning both weights and
connections for efficient neural networks", NeurIPS 2015, Table 1, which restate Horowitz's
64-bit figures), instruction overhead, idle and static power: the things that dominate the
measured, whole-system figures of the paper's Table 2.
"""
from __future__ import annotations

from ..snn.ilcsan import BIASED, ILCSAN, LATERAL_WEIGHTS, SELF_WEIGHTS
from ..snn.mdcsan import MDCSAN
from .backends import CHIP_BACKENDS

LOIHI_PJ = {"synaptic_op": 23.6, "neuron_update_active": 81.0, "neuron_update_inactive": 52.0,
            "spike_in_tile": 1.7, "tile_hop": 3.5}
# fp32 arithmetic: Horowitz 2014 (45 nm); 32-bit memory reads: Han et al. 2015, Table 1 (from Horowitz's 64-bit figures)
HOROWITZ_PJ = {"fp32_mult": 3.7, "fp32_add": 0.9, "sram_read_32bit_8kB": 5.0, "dram_read_32bit": 640.0}

# Paper Table 2 (HalfCheetah-v3), measured on whole systems: method, device, idle W, dynamic W,
# inferences per second, microjoules per inference.
PAPER_TABLE2 = [
    ("DNN", "CPU (E5-1600)", 15.51, 58.93, 7450, 7909.86),
    ("DNN", "GPU (Tesla K40)", 24.68, 46.04, 3782, 12174.46),
    ("DNN", "Jetson TX2 (N)", 1.24, 1.76, 750, 2346.71),
    ("DNN", "Jetson TX2 (Q)", 1.05, 0.73, 438, 1670.94),
    ("PopSAN", "Loihi (Nahuku 8)", 1.084, 0.003, 226, 11.98),
]


def loihi_energy_uj(per_inference: dict, figures: dict = LOIHI_PJ, hops_per_spike: float = 1.0) -> dict:
    """Microjoules per inference, by component, from per-inference operation counts."""
    parts = {
        "synaptic_ops": per_inference["synaptic_ops"] * figures["synaptic_op"],
        "neuron_updates": (per_inference["neuron_updates_active"] * figures["neuron_update_active"]
                           + per_inference["neuron_updates_inactive"] * figures["neuron_update_inactive"]),
        "spike_traffic": per_inference["spikes"] * (figures["spike_in_tile"] + hops_per_spike * figures["tile_hop"]),
    }
    parts = {k: v * 1e-6 for k, v in parts.items()}
    parts["total"] = sum(parts.values())
    return parts


def mlp_macs(obs_dim: int, act_dim: int, hidden=(256, 256)) -> int:
    """Multiply-accumulates of one deep-actor inference (biases and activations not counted)."""
    sizes = [obs_dim, *hidden, act_dim]
    return sum(i * o for i, o in zip(sizes[:-1], sizes[1:]))


def dnn_energy_uj(macs: int, figures: dict = HOROWITZ_PJ, weight_reads: str | None = None) -> float:
    """Microjoules per inference: arithmetic only, or with one 32-bit weight read per MAC."""
    pj = macs * (figures["fp32_mult"] + figures["fp32_add"])
    if weight_reads == "sram":
        pj += macs * figures["sram_read_32bit_8kB"]
    elif weight_reads == "dram":
        pj += macs * figures["dram_read_32bit"]
    return pj * 1e-6


def event_counts(net, spikes: dict) -> dict:
    """Per-inference event counts of a spiking actor's float network from its spike trains (``net(obs,
    return_spikes=True)``'s dict, each (T, B, N)): the event model, one rule for every design (PopSAN, PopSAN-LIF,
    ILC-SAN, MDC-SAN), so that their energies compare. It is not the chip simulator's count (which also counts
    the pipeline's extra steps and relay compartments, ``loihi.Counters``).

    - synaptic ops: every spike times its fan-out (the whole next layer), and every layer's bias as a bias
      neuron spiking at every step to each of the layer's neurons;
    - neuron updates: every neuron of every layer at every step, active when it fires;
    - spikes: messages on the chip: input spikes, the hidden layers', the bias neurons';
    - MDC-SAN: its first layer takes the analog stimulation, so its input is counted as T x N_0 x N_1 fp32
      multiply-accumulates (``dense_macs``) instead of synaptic ops and spikes;
    - ILC-SAN: the output spikes of steps 1..T-1 also reach their population (``pop``, 1 or ``pop - 1`` targets
      by the connections) on the chip at the next step, its intra-layer bias is a bias neuron, and every output
      spike drives one synapse of its action's integrator, updated (non-spiking) at every step with its bias.
    """
    names = ["input"] + sorted((k for k in spikes if k.startswith("layer")), key=lambda k: int(k[5:]))
    trains = [spikes[k].double() for k in names]
    T, B = trains[0].shape[:2]
    sizes = [t.shape[-1] for t in trains]
    K = len(sizes) - 1
    syn = spk = macs = 0.0
    if isinstance(net, MDCSAN):
        macs = T * sizes[0] * sizes[1]
    else:
        syn += float(trains[0].sum()) / B * sizes[1]
        spk += float(trains[0].sum()) / B
    for k in range(1, K):  # hidden layers' spikes to the next layer
        n = float(trains[k].sum()) / B
        syn, spk = syn + n * sizes[k + 1], spk + n
    syn += T * sum(sizes[1:])  # every layer's bias neuron, every step
    spk += T * K
    fired = sum(float(t.sum()) for t in trains[1:]) / B
    updates = T * sum(sizes[1:])
    out = {}
    if isinstance(net, ILCSAN):
        conn, pop = net.out.connections, net.out.pop
        targets = (pop if conn in SELF_WEIGHTS and conn in LATERAL_WEIGHTS else
                   pop - 1 if conn in LATERAL_WEIGHTS else 1 if conn in SELF_WEIGHTS else 0)
        recurring = float(trains[K][:-1].sum()) / B  # the last step's spikes have no next step
        syn += recurring * targets + (T * sizes[K] if conn in BIASED else 0)
        spk += recurring if targets else 0.0
        syn += float(trains[K].sum()) / B + T * net.act_dim  # the readout's synapses and bias
        updates += T * net.act_dim  # the integrators never fire
    out.update({"synaptic_ops": syn, "neuron_updates_active": fired, "neuron_updates_inactive": updates - fired,
                "spikes": spk, "output_spikes": float(trains[K].sum()) / B, "dense_macs": macs})
    return out


def event_energy_uj(counts: dict, loihi: dict = LOIHI_PJ, fp32: dict = HOROWITZ_PJ) -> dict:
    """Microjoules per inference of ``event_counts``: Loihi's per-operation figures for the events (a dynamic
    neuron's update priced as a Loihi compartment's, a lower bound: Loihi has no V^2 term), fp32 arithmetic for
    MDC-SAN's dense analog input layer (Horowitz 2014, arithmetic only)."""
    parts = loihi_energy_uj(counts, loihi)
    parts.pop("total")
    parts["dense_macs"] = counts["dense_macs"] * (fp32["fp32_mult"] + fp32["fp32_add"]) * 1e-6
    parts["total"] = sum(parts.values())
    return parts


LIMITS = ("An operation-count model prices the arithmetic and spike traffic of one inference; the "
          "paper's 140x is a ratio of measured dynamic power over measured throughput on two whole "
          "systems (Loihi's 226 inferences/s include the embedded-core encoder and host I/O; the "
          "TX2 figure includes memory traffic, kernel launches and the board). The model can "
          "reproduce the order of magnitude of the Loihi energy per inference, and show where it "
          "goes; it cannot reproduce a measured system ratio, which depends on memory and "
          "idle/static power that it does not count.")


def format_table(report: dict) -> str:
    """The report as a text table in the layout of the paper's Table 2."""
    lines = [f"{'method':8s} {'device / model':58s} {'inf/s':>8s} {'uJ/inf':>10s}"]
    for r in report["paper_table2_measured"]:
        lines.append(f"{r['method']:8s} {r['device'] + ' (paper, measured)':58s} {r['inferences_per_s']:8d} {r['uJ_per_inference']:10.2f}")
    for r in report["modelled"]:
        lines.append(f"{r['method']:8s} {r['model'] + ' (modelled)':58s} {'':>8s} {r['uJ_per_inference']:10.3f}")
    for name, backend in CHIP_BACKENDS.items():  # each chip backend's own lines (backends.py)
        if name in report:
            lines += backend.table_lines(report[name])
    rates = report["this_machine_inferences_per_s_1_thread"]
    lines.append(f"this CPU, 1 thread: DNN {rates['dnn_torch']}/s; PopSAN {rates['popsan_single_observation_path']}/s "
                 f"({rates['popsan_single_observation_path_kind']} path), {rates['popsan_torch']}/s (torch, batch of one)")
    lines.append(f"paper's measured ratio TX2(Q)/Loihi = {report['paper_ratio_tx2q_over_loihi']}x; modelled DNN/PopSAN = "
                 + ", ".join(f"{r['dnn_over_popsan']}x" for r in report["modelled"][1:]) + " (arithmetic, +SRAM, +DRAM)")
    return "\n".join(lines)
