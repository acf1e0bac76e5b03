"""Run-folder glue for the commands that act on a trained run: evaluate, loihi, energy, convert,
export-nir and the analyses' episode recordings.

Each loads the run with ``rl.policy.load_run`` (the best policy by default, ``policy="final"``
for the last one), hands the network to a domain module (``neuromorphic/``, ``study/``), runs
the evaluation protocol where returns are needed, and returns a JSON-ready dict that records
which policy it used. The domain modules never see a run folder.
"""
from __future__ import annotations

import io
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import torch

from .neuromorphic import energy, loihi, nir
from .rl.artifacts import POLICY, conversion_result, loihi_result
from .rl.config import UsageError, make_config
from .rl.evaluation import evaluation_seeds, held_out_seeds
from .rl.policy import load_run
from .rl.runs import CHECKPOINT, atomic_write_bytes, load_checkpoint, write_json
from .rl.train import train
from .snn.inference import NumpyPopSAN, calls_per_second, numpy_policy
from .snn.networks import MLPActor
from .study import conversion


def evaluate_run(run_dir, episodes: int = 10, seed: int | None = None, policy: str = "best") -> dict:
    """Mean and std return of a run's deterministic policy over ``episodes`` evaluation episodes."""
    pol = load_run(run_dir, policy)
    returns = pol.evaluate(episodes, seed)
    return {"run": str(run_dir), "env": pol.cfg.env, "algo": pol.cfg.algo, "actor": pol.cfg.actor,
            "episodes": episodes, "mean_return": float(returns.mean()), "std_return": float(returns.std()),
            **pol.describe()}


def deployed_popsan(pol, command: str, encoder: str):
    """(PopSAN, post) of a run as deployed: with the chip's ``encoder`` ("deterministic", the default of
    ``loihi`` and ``energy`` as the authors deployed every policy, or "probabilistic": Bernoulli spikes)."""
    if encoder not in ("deterministic", "probabilistic"):
        raise UsageError(f"--encoder must be deterministic or probabilistic, got {encoder!r}")
    net, post = pol.popsan(command)
    net.encoder.encoding = encoder  # the float network runs with the same encoder as the chip
    return net, post


def loihi_report(run_dir, episodes: int = 10, options: loihi.LoihiOptions | None = None, policy: str = "best",
                 encoder: str = "deterministic") -> dict:
    """Float PopSAN vs simulated Loihi on the same evaluation episodes (paper Table 1, rows 1-2)."""
    pol = load_run(run_dir, policy)
    trained_encoding = pol.cfg.encoding
    net, post = deployed_popsan(pol, "loihi", encoder)
    cfg = pol.cfg
    sim = loihi.LoihiPopSAN(net, options, seed=cfg.seed)

    torch.manual_seed(cfg.seed)
    float_returns = pol.evaluate(episodes, act=pol.act_fn(net, post))
    loihi_returns = pol.evaluate(episodes, act=pol.act_fn(sim, post))
    env = pol.make_env()
    obs, _ = env.reset(seed=0)
    speed = sim.inferences_per_second(pol.observe(obs)[0].numpy(), seconds=1.0)
    env.close()
    c = sim.counters
    result = {"run": str(run_dir), "env": cfg.env, "algo": cfg.algo, "episodes": episodes, **pol.describe(),
              "options": vars(sim.opt), "encoder": encoder, "trained_encoding": trained_encoding,
              "float": {"mean_return": float(float_returns.mean()), "std_return": float(float_returns.std())},
              "loihi": {"mean_return": float(loihi_returns.mean()), "std_return": float(loihi_returns.std())},
              "timesteps": net.timesteps, "reset": net.snn.options["reset"],
              "layer_scales": [round(layer.scale, 2) for layer in sim.layers],
              "overflows": {"current_wraps": c.current_wraps, "voltage_saturations": c.voltage_saturations},
              "simulator_inferences_per_second": round(speed, 1)}
    if sim.opt == loihi.LoihiOptions() and encoder == "deterministic":  # the deployed chip: kept for `report`
        write_json(Path(run_dir) / loihi_result(policy), result)
    return result


def energy_report(run_dir, episodes: int = 3, seconds: float = 1.0, policy: str = "best",
                  encoder: str = "deterministic", backend: str = "opcount", inferences: int | None = None) -> dict:
    """Rows in the layout of the paper's Table 2: its measurements, then this package's modelled energies.

    ``backend="sanafe"`` adds SANA-FE's Loihi model (``neuromorphic/sanafe_chip.py``) on the encoder
    spikes of the same episodes' inferences (``inferences`` of them, evenly spaced; all by default),
    beside the op-count model on exactly those inferences."""
    if backend not in energy.BACKENDS:
        raise UsageError(f"--backend must be one of {', '.join(energy.BACKENDS)}, got {backend!r}")
    if inferences is not None and backend != "sanafe":
        raise UsageError("--inferences sets how many inferences SANA-FE simulates; add --backend sanafe, or leave it out")
    if inferences is not None and inferences < 1:
        raise UsageError(f"--inferences must be at least 1, got {inferences}")
    if backend == "sanafe":
        try:
            from .neuromorphic import sanafe_chip
            sanafe_chip.require_sanafe()
        except ImportError as exc:
            raise UsageError(str(exc)) from None
    pol = load_run(run_dir, policy)
    net, post = deployed_popsan(pol, "energy", encoder)
    cfg, spec = pol.cfg, pol.spec
    sim = loihi.LoihiPopSAN(net, seed=cfg.seed)
    recorded = []  # the encoder spikes of every inference, for the second model

    def chip(s):  # the simulated chip, keeping each inference's encoder spikes for SANA-FE
        x = sim.encode(s[None])
        if backend == "sanafe":
            recorded.append(x[:, 0])
        return sim.run(s, spikes=x)["actions"]

    returns = pol.evaluate(episodes, act=pol.act_fn(chip, post))
    per_inf = sim.counters.per_inference()
    popsan_uj = energy.loihi_energy_uj(per_inf)
    macs = energy.mlp_macs(spec.obs_dim, spec.act_dim, cfg.hidden)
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
        {"method": "PopSAN", "model": "Loihi op counts x Davies et al. 2018",
         "uJ_per_inference": round(popsan_uj["total"], 3),
         "breakdown_uJ": {k: round(v, 3) for k, v in popsan_uj.items() if k != "total"}},
        {"method": "DNN", "model": "fp32 MACs x Horowitz 2014 (arithmetic only)",
         "uJ_per_inference": round(energy.dnn_energy_uj(macs), 3)},
        {"method": "DNN", "model": "fp32 MACs + one SRAM weight read each",
         "uJ_per_inference": round(energy.dnn_energy_uj(macs, weight_reads="sram"), 3)},
        {"method": "DNN", "model": "fp32 MACs + one DRAM weight read each",
         "uJ_per_inference": round(energy.dnn_energy_uj(macs, weight_reads="dram"), 3)},
    ]
    for row in modelled[1:]:
        row["dnn_over_popsan"] = round(row["uJ_per_inference"] / popsan_uj["total"], 2)
    table = energy.PAPER_TABLE2
    return {
        "run": str(run_dir), "env": cfg.env, "episodes": episodes, **pol.describe(), "encoder": encoder,
        "loihi_mean_return": float(returns.mean()),
        "paper_table2_measured": [dict(zip(["method", "device", "idle_W", "dynamic_W", "inferences_per_s",
                                            "uJ_per_inference"], r)) for r in table],
        "paper_ratio_tx2q_over_loihi": round(table[3][5] / table[4][5], 1),
        "popsan_counts_per_inference": {k: round(v, 1) for k, v in per_inf.items()},
        "dnn_macs_per_inference": macs,
        "modelled": modelled,
        "this_machine_inferences_per_s_1_thread": {"dnn_torch": round(mlp_rate), "popsan_torch": round(popsan_torch_rate),
                                                    "popsan_single_observation_path": round(popsan_fast_rate),
                                                    "popsan_single_observation_path_kind": fast_path},
        "what_the_model_can_and_cannot_say": energy.LIMITS,
        **({"sanafe": sanafe_comparison(net, cfg.seed, np.stack(recorded, axis=1), inferences)}
           if backend == "sanafe" else {}),
    }


def sanafe_comparison(net, seed: int, spikes: np.ndarray, inferences: int | None = None) -> dict:
    """SANA-FE's Loihi and the op-count model on the same encoder spikes (T, N, N_in) of N inferences."""
    from .neuromorphic import sanafe_chip
    n = spikes.shape[1]
    pick = np.unique(np.linspace(0, n - 1, min(inferences or n, n)).round().astype(int))
    x = spikes[:, pick]
    sim = loihi.LoihiPopSAN(net, seed=seed)  # fresh counters: exactly these inferences
    ref = sim.run(np.zeros((x.shape[1], net.obs_dim)), spikes=x)
    chip = sanafe_chip.SanafeLoihi(sim)
    start = time.perf_counter()
    trains = chip.run(x)
    wall = time.perf_counter() - start
    same = [float((np.moveaxis(tr, 1, 0) == r).mean()) for tr, r in zip(trains, ref["chip_steps"])]
    per = chip.result.per_inference()
    opcount = energy.loihi_energy_uj(sim.counters.per_inference())
    return {"inferences": int(x.shape[1]), "of_inferences": n, "cores_used": chip.cores_used,
            "spike_agreement_per_layer": [round(v, 6) for v in same],
            "energy_uJ_per_inference": {k: round(v, 4) for k, v in per["energy_uJ"].items()},
            "op_count_model_uJ_same_inferences": {k: round(v, 4) for k, v in opcount.items()},
            "sim_time_us_per_inference": round(per["sim_time_us"], 2),
            "modelled_inferences_per_s": round(per["modelled_inferences_per_s"], 1),
            "synaptic_events_per_inference": round(per["synaptic_events"], 1),
            "op_count_synaptic_ops_per_inference": round(sim.counters.per_inference()["synaptic_ops"], 1),
            "messages_per_inference": round(per["messages"], 1), "hops_per_inference": round(per["hops"], 1),
            "post_window_spikes_per_inference": [round(v, 2) for v in per["post_window_spikes"]],
            "wall_s": round(wall, 1), "note": sanafe_chip.DIFFERENCES}


def training_observations(run_dir, normalizer, limit: int = 20_000) -> torch.Tensor:
    """Normalised training observations: the replay buffer of an off-policy run's checkpoint."""
    ckpt = load_checkpoint(Path(run_dir) / CHECKPOINT)
    replay = ckpt.get("replay") or {}
    if "obs" not in replay or replay["obs"].numel() == 0:
        raise UsageError(f"{run_dir} has no replay buffer in its checkpoint to record activation maxima from")
    return normalizer(replay["obs"][-limit:])


def convert_run(run_dir, timesteps: int = 5, reset: str = "hard", episodes: int = 10,
                factors=conversion.FACTORS, policy: str = "best") -> dict:
    """Convert a ``--actor popmlp`` TD3/DDPG run, grid-search the factor, report returns (JSON-ready)."""
    pol = load_run(run_dir, policy)
    cfg = pol.cfg
    if cfg.actor != "popmlp":
        raise UsageError(f"{run_dir} was trained with --actor {cfg.actor}; conversion needs a deep actor with "
                         "PopSAN's architecture (train with --actor popmlp)")
    if cfg.algo not in ("td3", "ddpg"):
        raise UsageError(f"{run_dir} was trained with {cfg.algo}; conversion needs a td3 or ddpg run (its "
                         "deterministic actor is converted, and its replay buffer gives the activation maxima)")
    if reset not in ("hard", "soft"):
        raise UsageError(f"--reset must be hard or soft, got {reset!r}")
    actor = pol.agent.actor
    maxima = conversion.activation_maxima(actor, training_observations(run_dir, pol.normalizer))

    def returns(net, seeds=None):  # the factor is chosen on the evaluation seeds, reported on held-out ones
        return pol.evaluate(episodes, seeds=seeds, act=pol.act_fn(net))

    dnn = returns(actor)
    best, search = conversion.grid_search(actor, maxima, returns, timesteps, reset, factors)
    held = returns(conversion.convert(actor, maxima, best, timesteps, reset), held_out_seeds(cfg.seed, episodes))
    result = {"run": str(run_dir), "env": cfg.env, "algo": cfg.algo, "timesteps": timesteps, "reset": reset,
              "episodes": episodes, **pol.describe(), "activation_maxima": [round(m, 4) for m in maxima],
              "factor": best, "mean_return": float(search[best].mean()), "std_return": float(search[best].std()),
              "held_out_mean_return": float(held.mean()), "held_out_std_return": float(held.std()),
              "dnn_mean_return": float(dnn.mean()),
              "grid": {str(g): round(float(r.mean()), 2) for g, r in search.items()}}
    write_json(Path(run_dir) / conversion_result(timesteps, reset, policy), result)
    return result


def export_nir_run(run_dir, out, policy: str = "best", dt: float = nir.DEFAULT_DT) -> dict:
    if not dt > 0:
        raise UsageError(f"--dt must be a positive number of seconds, got {dt}")
    pol = load_run(run_dir, policy)
    net, _ = pol.popsan("export-nir")
    return {"written": str(nir.export_nir(net, out, dt)), "layers": len(net.snn.layers), "dt_seconds": dt,
            **pol.describe(),
            "host": "population encoder and decoder stay on the host (graph metadata 'popsan_lite')"}


@torch.no_grad()
def episode_activity(run_dir, episodes: int = 3, policy: str = "best") -> dict:
    """Output-population firing rates (steps, act_dim, out_pop) and actions (steps, act_dim) of a
    PopSAN run on its evaluation episodes (the data of the receptive fields, paper Fig. 5b)."""
    pol = load_run(run_dir, policy)
    net, post = pol.popsan("episode_activity")
    env = pol.make_env()
    rates, actions = [], []
    for seed in evaluation_seeds(pol.cfg.seed, episodes):
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            a, spikes = net(pol.observe(obs), return_spikes=True)
            out = spikes[f"layer{len(net.snn.layers)}"].mean(0)[0]  # firing rate of every output neuron
            act = post(a[0].numpy())
            rates.append(out.view(net.act_dim, -1).numpy())
            actions.append(act)
            obs, _, terminated, truncated, _ = env.step(act)
            done = terminated or truncated
    env.close()
    return {"rates": np.array(rates), "actions": np.array(actions)}


# The small checkpoints shipped in notebooks/checkpoints/ (seed 0), by name -> how to train them
# again; each config.json records the exact command and commit that trained it, and
# notebooks/checkpoints/README.md says where each comes from.
CHECKPOINTS = Path(__file__).resolve().parents[1] / "notebooks" / "checkpoints"
_IP = {"env": "InvertedPendulum-v5", "steps": 20_000, "eval_every": 2_000, "start_steps": 1_000, "update_after": 1_000,
       "time": "several minutes"}
SHIPPED = {"ip_td3_popsan": _IP, "ip_td3_popsan_fixed": {**_IP, "fixed_encoder": True},
           "ip_td3_popsan_out2": {**_IP, "out_pop": 2},
           # the reduced-scale sweep's TD3-PopSAN HalfCheetah-v5 run (100k steps, eval every 10k)
           "hc_td3_popsan": {"env": "HalfCheetah-v5", "steps": 100_000, "eval_every": 10_000,
                             "time": "about 40 minutes on one core"}}


def shipped_run(name: str, retrain: bool = False, smoke: bool = False, out_root="runs/retrained") -> Path:
    """The shipped run folder ``name``, or, with ``retrain`` (or when it is missing), a fresh run
    trained with the same options into ``out_root/name`` (300 steps in smoke mode); says loudly
    that it retrains, and how long that takes."""
    if name not in SHIPPED:
        raise UsageError(f"no shipped checkpoint named {name!r}; the shipped ones are {', '.join(SHIPPED)}")
    path = CHECKPOINTS / name
    if not retrain and (path / POLICY).exists():
        return path
    opts = dict(SHIPPED[name])
    env, time_needed = opts.pop("env"), opts.pop("time")
    if smoke:
        opts.update(steps=300, eval_every=100, start_steps=100, update_after=100)
    steps = opts["steps"]
    out = Path(out_root) / name
    why = "RETRAIN is set" if retrain else f"{path} is missing"
    print(f"WARNING: {why}: training {name} again into {out} ({steps:,} steps of {env}"
          + ("" if smoke else f"; {time_needed}") + ")", file=sys.stderr, flush=True)
    shutil.rmtree(out, ignore_errors=True)
    train(make_config("td3", "popsan", env, eval_episodes=1 if smoke else 10, seed=0, **opts), out, progress=not smoke)
    return out


# -- rollout videos -------------------------------------------------------------------------------
def rollout_frames(run_dir, policy: str = "best", chip: bool = False, episode: int = 0, max_steps: int = 300,
                   size: int = 240) -> tuple[list, float]:
    """RGB frames and the return of one evaluation episode of a run's deterministic policy, rendered
    by gymnasium (``render_mode="rgb_array"``); ``chip=True`` acts through the simulated Loihi.

    MuJoCo renders headless with ``MUJOCO_GL=egl`` (Mesa's EGL; set here unless already set) and
    the classic-control tasks with pygame."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    pol = load_run(run_dir, policy)
    if chip:
        net, post = deployed_popsan(pol, "rollout --loihi", "deterministic")
        sim = loihi.LoihiPopSAN(net, seed=pol.cfg.seed)
        act = pol.act_fn(sim, post)
    else:
        act = pol.act
    kwargs = {"render_mode": "rgb_array"}
    if pol.cfg.env.split("-")[0] in ("HalfCheetah", "Hopper", "Walker2d", "Ant", "InvertedPendulum",
                                     "InvertedDoublePendulum", "Humanoid", "Swimmer", "Reacher", "Pusher"):
        kwargs.update(width=size, height=size)
    env = pol.make_env(**kwargs)
    obs, _ = env.reset(seed=evaluation_seeds(pol.cfg.seed, episode + 1)[episode])
    try:
        frames, total = [env.render()], 0.0
    except (ImportError, RuntimeError, OSError, AttributeError) as exc:  # no GL context, no pygame, ...
        raise UsageError(f"cannot render {pol.cfg.env} here ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}); "
                         "MuJoCo tasks need OpenGL: on a headless machine set MUJOCO_GL=egl (Mesa) or osmesa; "
                         "classic-control tasks need pygame") from None
    for _ in range(max_steps):
        obs, rew, terminated, truncated, _ = env.step(act(obs))
        total += float(rew)
        frames.append(env.render())
        if terminated or truncated:
            break
    env.close()
    return frames, total


def write_gif(frames: list, path, fps: int = 30, size: int | None = None) -> Path:
    """An animated GIF (Pillow, matplotlib's own dependency) from RGB frames, written atomically."""
    from PIL import Image

    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    if size:
        images = [im.resize((size, round(size * im.height / im.width))) for im in images]
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, buf.getvalue())
    return path


def side_by_side(*clips: list) -> list:
    """Frames of several clips placed side by side (the shorter ones hold their last frame)."""
    n = max(len(c) for c in clips)
    height = max(np.asarray(c[0]).shape[0] for c in clips)
    out = []
    for i in range(n):
        row = []
        for c in clips:
            f = np.asarray(c[min(i, len(c) - 1)], dtype=np.uint8)
            if f.shape[0] != height:  # pad to a common height
                f = np.pad(f, ((0, height - f.shape[0]), (0, 0), (0, 0)))
            row.append(f)
        out.append(np.concatenate(row, axis=1))
    return out


def render_rollout(run_dirs, out, policy: str = "best", chip: bool = False, episode: int = 0, max_steps: int = 300,
                   size: int = 240, fps: int = 30) -> dict:
    """One evaluation episode of each run (side by side when several) as an animated GIF at ``out``."""
    run_dirs = [run_dirs] if isinstance(run_dirs, (str, Path)) else list(run_dirs)
    clips, returns = [], []
    for d in run_dirs:
        frames, ret = rollout_frames(d, policy, chip, episode, max_steps, size)
        clips.append(frames)
        returns.append(round(ret, 2))
    frames = side_by_side(*clips) if len(clips) > 1 else clips[0]
    path = write_gif(frames, out, fps, size=size * len(clips))
    return {"written": str(path), "runs": [str(d) for d in run_dirs], "frames": len(frames), "returns": returns,
            "policy": policy, "loihi": chip, "episode": episode}
