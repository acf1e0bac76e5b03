"""Reproduction report: ``python -m popsan_lite report RUNS_DIR --out OUT``.

Reads every run folder under RUNS_DIR (``config.json`` + ``progress.csv``, any depth), groups them
by (algorithm, variant, task) with seeds pooled, and writes

* ``table1.csv`` and ``table1.md``: the paper's Table 1 statistic per group, the maximum over
  evaluations of the across-seed average return, with the std across seeds at that evaluation,
  and the paper's number in the adjacent column where the paper has one (gymnasium -v5 tasks vs
  the paper's gym -v3: comparable in kind, not to the digit). Converted SNNs (``convert``) and
  simulated-Loihi results (``loihi``) found in run folders add their rows.
* ``curves_<algo>_<task>.png``: Fig. 3/4/5-style curves, every variant of one algorithm on one
  task, the across-seed mean with half a std shaded, smoothed by a centred moving average.

It works with one seed or many, and leaves a cell empty where a group has no runs.
"""
from __future__ import annotations

import csv
import io
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from ..rl.config import TrainConfig, UsageError, make_config
from ..rl.runs import atomic_write_bytes, read_progress

PAPER_TABLE1 = {  # paper Table 1, "Max average rewards over 10 models" (std across models)
    "PopSAN (5, H, GPU)": {"HalfCheetah": (10729, 644), "Hopper": (3599, 68), "Walker2d": (4995, 682), "Ant": (5416, 673)},
    "PopSAN (5, H, Loihi)": {"HalfCheetah": (10505, 636), "Hopper": (3289, 292), "Walker2d": (4280, 987), "Ant": (5220, 625)},
    "DNN-SNN (5, H, GPU)": {"HalfCheetah": (3991, 925), "Hopper": (996, 683), "Walker2d": (391, 359), "Ant": (-35, 743)},
    "DNN-SNN (5, S, GPU)": {"HalfCheetah": (5256, 931), "Hopper": (1129, 879), "Walker2d": (768, 786), "Ant": (-7, 719)},
    "DNN-SNN (15, H, GPU)": {"HalfCheetah": (6989, 937), "Hopper": (1704, 1215), "Walker2d": (1804, 1286), "Ant": (148, 793)},
    "DNN-SNN (15, S, GPU)": {"HalfCheetah": (9729, 859), "Hopper": (2385, 1403), "Walker2d": (4116, 724), "Ant": (1634, 1116)},
    "DNN-SNN (25, H, GPU)": {"HalfCheetah": (7913, 955), "Hopper": (1932, 1393), "Walker2d": (2475, 1318), "Ant": (347, 664)},
    "DNN-SNN (25, S, GPU)": {"HalfCheetah": (10722, 806), "Hopper": (2523, 1346), "Walker2d": (4565, 1033), "Ant": (3026, 1718)},
}


# Fields that do not make a different method: the schedule, the budget and bookkeeping.
NOT_A_VARIANT = {"algo", "actor", "env", "steps", "seed", "device", "threads", "start_steps", "update_after",
                 "eval_every", "eval_episodes", "metrics_every", "version", "commit", "command", "max_ep_len",
                 "replay_size"}
SHORT = {"timesteps": "T", "fixed_encoder": "fixed encoder"}


def variant(cfg: TrainConfig) -> str:
    """A readable label of what distinguishes a run: its actor, plus every hyperparameter that
    differs from the paper's default for its algorithm, actor and task (seed and schedule excluded).
    RateSAN always shows its T (Fig. 4 compares T = 5, 15, 25)."""
    names = {"popsan": "PopSAN", "mlp": "deep actor", "ratesan": "RateSAN", "popmlp": "DNN (PopSAN architecture)"}
    default = make_config(cfg.algo, cfg.actor, cfg.env)
    extras = []
    for name, value in cfg.to_dict().items():
        if name in NOT_A_VARIANT or value == default.to_dict()[name]:
            if not (cfg.actor == "ratesan" and name == "timesteps"):
                continue
        if name == "fixed_encoder":
            extras.append("fixed encoder") if value else None
        elif name in ("encoding",):
            extras.append(f"{value} encoding")
        else:
            extras.append(f"{SHORT.get(name, name)}={value if not isinstance(value, list) else tuple(value)}")
    return names[cfg.actor] + (f" ({', '.join(e for e in extras if e)})" if extras else "")


def find_runs(root) -> list[dict]:
    runs = []
    for cfg_path in sorted(Path(root).rglob("config.json")):
        prog = cfg_path.parent / "progress.csv"
        if not prog.exists():
            continue
        cfg = TrainConfig.from_dict(json.loads(cfg_path.read_text()))
        rows = read_progress(prog)
        if rows:
            runs.append({"dir": cfg_path.parent, "cfg": cfg, "rows": rows})
    return runs


def aggregate(runs) -> dict:
    """(algo, variant, env) -> across-seed curve and the Table 1 statistic."""
    groups = defaultdict(list)
    for r in runs:
        groups[(r["cfg"].algo, variant(r["cfg"]), r["cfg"].env)].append(r)
    out = {}
    for key, members in groups.items():
        by_step = defaultdict(list)
        for r in members:
            for row in r["rows"]:
                by_step[int(row["step"])].append(row["mean_return"])
        steps = np.array(sorted(by_step))
        mean = np.array([np.mean(by_step[s]) for s in steps])
        std = np.array([np.std(by_step[s]) for s in steps])
        n = np.array([len(by_step[s]) for s in steps])
        i = int(np.argmax(mean))
        out[key] = {"steps": steps, "mean": mean, "std": std, "n": n, "seeds": sorted(r["cfg"].seed for r in members),
                    "best_mean": float(mean[i]), "best_std": float(std[i]), "best_step": int(steps[i]), "best_n": int(n[i]),
                    "dirs": [r["dir"] for r in members]}
    return out


def _paper_row(algo: str, label: str) -> str | None:
    return "PopSAN (5, H, GPU)" if (algo == "td3" and label == "PopSAN") else None


def table(runs) -> tuple[list[str], list[dict]]:
    """Columns and rows of the Table-1-style table (one row per method, one column pair per task)."""
    agg = aggregate(runs)
    envs = sorted({k[2] for k in agg})
    rows = defaultdict(dict)
    for (algo, label, env), g in agg.items():
        rows[(f"{algo.upper()} {label}", _paper_row(algo, label))][env] = (g["best_mean"], g["best_std"], len(g["seeds"]))
    extra = defaultdict(lambda: defaultdict(list))  # converted and Loihi rows, pooled over seeds
    for r in runs:
        for p in r["dir"].glob("conversion_T*_*.json"):
            c = json.loads(p.read_text())
            extra[f"DNN-SNN ({c['timesteps']}, {c['reset'][0].upper()}, GPU)"][r["cfg"].env].append(c["mean_return"])
        p = r["dir"] / "loihi.json"
        if p.exists():
            lo = json.loads(p.read_text())
            extra["PopSAN (5, H, Loihi)"][r["cfg"].env].append(lo["loihi"]["mean_return"])
    for name, per_env in extra.items():
        for env, vals in per_env.items():
            rows[(f"TD3 {name}", name)][env] = (float(np.mean(vals)), float(np.std(vals)), len(vals))
    columns = ["method"]
    for env in envs:
        columns += [env, f"{env} seeds", f"{env} paper (-v3)"]
    out = []
    for (method, paper_key), cells in sorted(rows.items()):
        row = {"method": method}
        for env in envs:
            if env in cells:
                m, s, n = cells[env]
                row[env], row[f"{env} seeds"] = f"{m:.1f} (σ {s:.1f})", str(n)
            else:
                row[env], row[f"{env} seeds"] = "", ""
            paper = PAPER_TABLE1.get(paper_key, {}).get(env.split("-")[0]) if paper_key else None
            row[f"{env} paper (-v3)"] = f"{paper[0]} (σ {paper[1]})" if paper else ""
        out.append(row)
    return columns, out


def smooth(y: np.ndarray, window: int = 3) -> np.ndarray:
    """Centred moving average (shorter at the ends)."""
    if window <= 1 or len(y) < 3:
        return y
    half = window // 2
    return np.array([y[max(0, i - half):i + half + 1].mean() for i in range(len(y))])


def write_report(root, out, window: int = 3) -> dict:
    from matplotlib.figure import Figure  # object API: leaves the caller's backend alone

    runs = find_runs(root)
    if not runs:
        raise UsageError(f"no run folders (config.json + progress.csv) under {root}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    columns, rows = table(runs)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_bytes(out / "table1.csv", buf.getvalue().encode())
    md = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    md += ["| " + " | ".join(r[c] for c in columns) + " |" for r in rows]
    note = ("\n\nMax over evaluations of the across-seed average return (σ: std across seeds at that evaluation). "
            "gymnasium -v5 tasks here; the paper's numbers are gym -v3.\n")
    atomic_write_bytes(out / "table1.md", ("\n".join(md) + note).encode())
    agg = aggregate(runs)
    figures = []
    for algo, env in sorted({(k[0], k[2]) for k in agg}):
        fig = Figure(figsize=(6.5, 3.8))
        ax = fig.subplots()
        for (a, label, e), g in sorted(agg.items()):
            if (a, e) != (algo, env):
                continue
            m, s = smooth(g["mean"], window), smooth(g["std"], window)
            ax.plot(g["steps"], m, label=f"{label} ({len(g['seeds'])} seeds)")
            ax.fill_between(g["steps"], m - s / 2, m + s / 2, alpha=0.2)
        ax.set_title(f"{algo.upper()} on {env}")
        ax.set_xlabel("environment steps")
        ax.set_ylabel("average return (mean ± std/2, smoothed)")
        ax.legend(fontsize=7)
        fig.tight_layout()
        path = out / f"curves_{algo}_{env}.png"
        b = io.BytesIO()
        fig.savefig(b, format="png", dpi=100)
        atomic_write_bytes(path, b.getvalue())
        figures.append(str(path))
    return {"runs": len(runs), "groups": len(agg), "table_csv": str(out / "table1.csv"),
            "table_md": str(out / "table1.md"), "figures": figures}
