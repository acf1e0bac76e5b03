"""Run folders: config, progress log, checkpoints, learning curve, and the evaluation loop.

A run folder holds ``config.json``, ``progress.csv`` (one row per evaluation), ``checkpoint.pt``
(everything needed to resume: networks, optimisers, normaliser, replay buffer, RNG state,
environment log, progress rows), ``policy.pt`` (the actor alone, small) and ``curve.png``.
Every file is written to a temporary name and renamed into place (``os.replace`` is atomic), and
``progress.csv`` is rewritten from the rows stored in the checkpoint, so a run killed at any
moment resumes with nothing lost or duplicated. Checkpoints are plain tensors and numbers and
load with ``torch.load(..., weights_only=True)``: a checkpoint is data, never code.
"""
from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

import numpy as np
import torch

from .config import UsageError
from .envs import EVAL_STREAM, episode_seed

PROGRESS_FIELDS = ["step", "mean_return", "std_return", "episodes", "wall_seconds"]
FORMAT = "popsan_lite/1"


def atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def write_json(path: Path, obj) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2) + "\n").encode())


def write_progress(path: Path, rows: list[list]) -> None:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(PROGRESS_FIELDS)
    for step, mean, std, episodes, wall in rows:
        writer.writerow([int(step), f"{mean:.4f}", f"{std:.4f}", int(episodes), f"{wall:.2f}"])
    atomic_write_bytes(path, buf.getvalue().encode())


def read_progress(path: Path) -> list[dict]:
    with open(path) as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def save_checkpoint(path: Path, payload: dict) -> None:
    buf = io.BytesIO()
    torch.save({"format": FORMAT, **payload}, buf)
    atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path: Path, map_location="cpu") -> dict:
    """Load a checkpoint as data only; refuses anything that is not plain tensors and containers."""
    path = Path(path)
    if not path.exists():
        raise UsageError(f"no checkpoint at {path}; is this a run folder written by `popsan_lite train`?")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # pickle.UnpicklingError for anything that would run code
        raise UsageError(f"refusing to load {path}: it is not a plain-data popsan_lite checkpoint "
                         f"({type(exc).__name__}: {str(exc).splitlines()[0]})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise UsageError(f"{path} is not a {FORMAT} checkpoint")
    return ckpt


def plot_curve(path: Path, rows: list[list], title: str) -> None:
    """``curve.png``, drawn with matplotlib's object API: no pyplot, so the caller's backend (a
    notebook's inline figures, say) is left alone."""
    from matplotlib.figure import Figure

    steps = np.array([r[0] for r in rows])
    mean = np.array([r[1] for r in rows])
    std = np.array([r[2] for r in rows])
    fig = Figure(figsize=(6, 3.5))
    ax = fig.subplots()
    ax.plot(steps, mean, marker="o", ms=3)
    ax.fill_between(steps, mean - 0.5 * std, mean + 0.5 * std, alpha=0.3, label="mean +- std/2")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("evaluation return")
    ax.set_title(title)
    ax.legend(loc="lower right")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    atomic_write_bytes(path, buf.getvalue())


def calls_per_second(fn, seconds: float = 1.0, min_calls: int = 3) -> float:
    """How often ``fn()`` runs per second (after one warm-up call), timed for at least ``seconds``."""
    import time

    fn()
    n, start = 0, time.perf_counter()
    while n < min_calls or time.perf_counter() - start < seconds:
        fn()
        n += 1
    return n / (time.perf_counter() - start)


def evaluate(act, env, episodes: int, run_seed: int, seeds=None) -> np.ndarray:
    """Returns of ``episodes`` episodes of the deterministic policy ``act(obs) -> action``.

    Episode i is reset with ``episode_seed(run_seed, EVAL_STREAM, i)`` (or ``seeds[i]``), so every
    evaluation of a run, and every policy evaluated on the same seeds, sees the same start states.
    """
    returns = []
    for i in range(episodes):
        seed = seeds[i] if seeds is not None else episode_seed(run_seed, EVAL_STREAM, i)
        obs, _ = env.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            obs, rew, terminated, truncated, _ = env.step(act(obs))
            total += float(rew)
            done = terminated or truncated
        returns.append(total)
    return np.array(returns)
