"""Energy per inference from operation counts (paper Table 3), and what such a model can say.

PopSAN on Loihi: operation counts from the integer simulator (``loihi.Counters``) on real
episodes, times per-operation energies published for Loihi by Davies et al., "Loihi: A
Neuromorphic Manycore Processor with On-Chip Learning", IEEE Micro 38(1), 2018, Table 2:
synaptic spike operation at least 23.6 pJ (a minimum: the figure grows with the synapse format),
neuron update 81 pJ active / 52 pJ inactive, spike delivered within a tile 1.7 pJ, one hop
between tiles 3.0-4.0 pJ (3.5 used; the number of hops depends on the placement, 1 is assumed).
"Active" is taken here as a compartment that fires in that step (an assumption; notebook 11
shows the sensitivity of the total to every figure).

The deep actor: multiply-accumulates of its three layers times Horowitz, "Computing's energy
problem (and what we can do about it)", ISSCC 2014, 45 nm: fp32 multiply 3.7 pJ, fp32 add 0.9 pJ.
That counts arithmetic only. It leaves out memory traffic (Horowitz: 5 pJ per 32-bit read from
an 8 KB SRAM, about 640 pJ from DRAM), instruction overhead, idle and static power: the things
that dominate the measured, whole-system figures of the paper's Table 3.
"""
from __future__ import annotations

LOIHI_PJ = {"synaptic_op": 23.6, "neuron_update_active": 81.0, "neuron_update_inactive": 52.0,
            "spike_in_tile": 1.7, "tile_hop": 3.5}
HOROWITZ_PJ = {"fp32_mult": 3.7, "fp32_add": 0.9, "sram_read_32bit_8kB": 5.0, "dram_read_32bit": 640.0}

# Paper Table 3 (HalfCheetah-v3), measured on whole systems: method, device, idle W, dynamic W,
# inferences per second, microjoules per inference.
PAPER_TABLE3 = [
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


LIMITS = ("An operation-count model prices the arithmetic and spike traffic of one inference; the "
          "paper's 140x is a ratio of measured dynamic power over measured throughput on two whole "
          "systems (Loihi's 226 inferences/s include the embedded-core encoder and host I/O; the "
          "TX2 figure includes memory traffic, kernel launches and the board). The model can "
          "reproduce the order of magnitude of the Loihi energy per inference, and show where it "
          "goes; it cannot reproduce a measured system ratio, which depends on memory and "
          "idle/static power that it does not count.")


def energy_report(run_dir, episodes: int = 3, seconds: float = 1.0) -> dict:
    """Table-3-style rows: the paper's measurements, then this package's modelled energies."""
    import numpy as np
    import torch

    from .envs import make_env
    from .inference import NumpyPopSAN, numpy_policy
    from .loihi import LoihiPopSAN
    from .networks import MLPActor
    from .runs import calls_per_second, evaluate
    from .train import load_popsan

    cfg, spec, net, normalizer, post = load_popsan(run_dir)
    sim = LoihiPopSAN(net, seed=cfg.seed)
    env = make_env(cfg.env, cfg.max_ep_len)

    def act(obs):
        return post(sim(normalizer.observe(obs)[0].numpy())[0]).astype(np.float32)

    returns = evaluate(act, env, episodes, cfg.seed)
    env.close()
    per_inf = sim.counters.per_inference()
    popsan_uj = loihi_energy_uj(per_inf)
    macs = mlp_macs(spec.obs_dim, spec.act_dim, cfg.hidden)
    torch.set_num_threads(1)
    mlp = MLPActor(spec.obs_dim, spec.act_dim, cfg.hidden)
    one = torch.zeros(1, spec.obs_dim)
    with torch.no_grad():
        mlp_rate = calls_per_second(lambda: mlp(one), seconds)
        popsan_torch_rate = calls_per_second(lambda: net(one), seconds)
    fast = numpy_policy(net)
    fast_path = "numpy" if isinstance(fast, NumpyPopSAN) else "torch (probabilistic encoding has no NumPy path)"
    popsan_fast_rate = calls_per_second(lambda: fast(one[0].numpy()), seconds)
    modelled = [
        {"method": "PopSAN", "model": "Loihi op counts x Davies et al. 2018", "uJ_per_inference": round(popsan_uj["total"], 3),
         "breakdown_uJ": {k: round(v, 3) for k, v in popsan_uj.items() if k != "total"}},
        {"method": "DNN", "model": "fp32 MACs x Horowitz 2014 (arithmetic only)", "uJ_per_inference": round(dnn_energy_uj(macs), 3)},
        {"method": "DNN", "model": "fp32 MACs + one SRAM weight read each", "uJ_per_inference": round(dnn_energy_uj(macs, weight_reads="sram"), 3)},
        {"method": "DNN", "model": "fp32 MACs + one DRAM weight read each", "uJ_per_inference": round(dnn_energy_uj(macs, weight_reads="dram"), 3)},
    ]
    for row in modelled[1:]:
        row["dnn_over_popsan"] = round(row["uJ_per_inference"] / popsan_uj["total"], 2)
    return {
        "run": str(run_dir), "env": cfg.env, "episodes": episodes, "loihi_mean_return": float(returns.mean()),
        "paper_table3_measured": [dict(zip(["method", "device", "idle_W", "dynamic_W", "inferences_per_s", "uJ_per_inference"], r))
                                  for r in PAPER_TABLE3],
        "paper_ratio_tx2q_over_loihi": round(PAPER_TABLE3[3][5] / PAPER_TABLE3[4][5], 1),
        "popsan_counts_per_inference": {k: round(v, 1) for k, v in per_inf.items()},
        "dnn_macs_per_inference": macs,
        "modelled": modelled,
        "this_machine_inferences_per_s_1_thread": {"dnn_torch": round(mlp_rate), "popsan_torch": round(popsan_torch_rate),
                                                    "popsan_single_observation_path": round(popsan_fast_rate),
                                                    "popsan_single_observation_path_kind": fast_path},
        "what_the_model_can_and_cannot_say": LIMITS,
    }


def format_table(report: dict) -> str:
    """The report as a Table-3-style text table."""
    lines = [f"{'method':8s} {'device / model':58s} {'inf/s':>8s} {'uJ/inf':>10s}"]
    for r in report["paper_table3_measured"]:
        lines.append(f"{r['method']:8s} {r['device'] + ' (paper, measured)':58s} {r['inferences_per_s']:8d} {r['uJ_per_inference']:10.2f}")
    for r in report["modelled"]:
        lines.append(f"{r['method']:8s} {r['model'] + ' (modelled)':58s} {'':>8s} {r['uJ_per_inference']:10.3f}")
    rates = report["this_machine_inferences_per_s_1_thread"]
    lines.append(f"this CPU, 1 thread: DNN {rates['dnn_torch']}/s; PopSAN {rates['popsan_single_observation_path']}/s "
                 f"({rates['popsan_single_observation_path_kind']} path), {rates['popsan_torch']}/s (torch, batch of one)")
    lines.append(f"paper's measured ratio TX2(Q)/Loihi = {report['paper_ratio_tx2q_over_loihi']}x; modelled DNN/PopSAN = "
                 + ", ".join(f"{r['dnn_over_popsan']}x" for r in report["modelled"][1:]) + " (arithmetic, +SRAM, +DRAM)")
    return "\n".join(lines)
