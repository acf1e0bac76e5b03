"""Rollout videos: ``python -m popsan_lite rollout RUN [RUN ...] --out FILE.gif``.

One evaluation episode of a run's deterministic policy (its seed from ``rl/evaluation.py``),
rendered by gymnasium (``render_mode="rgb_array"``), optionally acting through the simulated
Loihi chip, several runs side by side, written as an animated GIF.
"""
from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from .commands import deployed_popsan
from .errors import UsageError
from .files import atomic_write_bytes
from .neuromorphic import loihi
from .rl.evaluation import evaluation_seeds
from .rl.policy import load_run
from .rl.records import output_file


def is_mujoco(env_id: str) -> bool:
    """A MuJoCo task (its frames are sized by width and height), by its registered entry point."""
    import gymnasium as gym

    return "mujoco" in str(gym.spec(env_id).entry_point)


def rollout_frames(run_dir, policy: str = "best", chip: bool = False, episode: int = 0, max_steps: int = 300,
                   size: int = 240) -> tuple[list, float]:
    """RGB frames and the return of one evaluation episode of a run's deterministic policy, rendered
    by gymnasium (``render_mode="rgb_array"``); ``chip=True`` acts through the simulated Loihi.

    MuJoCo renders headless with ``MUJOCO_GL=egl`` (Mesa's EGL; set here unless already set) and
    the classic-control tasks with pygame (on a machine without a display, through SDL's dummy video
    driver, which draws the same frames without printing "XDG_RUNTIME_DIR is invalid")."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    pol = load_run(run_dir, policy)
    if chip:
        net, post = deployed_popsan(pol, "rollout --loihi", "deterministic")
        sim = loihi.LoihiPopSAN(net, seed=pol.cfg.seed)
        act = pol.act_fn(sim, post)
    else:
        act = pol.act
    kwargs = {"render_mode": "rgb_array"}
    if is_mujoco(pol.cfg.env):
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
                   size: int = 240, fps: int = 30, force: bool = False) -> dict:
    """One evaluation episode of each run (side by side when several) as an animated GIF at ``out``
    (a file that exists already only with ``force``, never a run folder's own file). ``rendered`` counts
    the frames rendered (the first state and one per step), ``frames`` those the GIF holds: Pillow
    writes a run of identical frames (a balanced pendulum, a clip that ended) as one longer frame."""
    run_dirs = [run_dirs] if isinstance(run_dirs, (str, Path)) else list(run_dirs)
    output_file(out, "rollout --out", force)  # before the episodes are rendered
    clips, returns = [], []
    for d in run_dirs:
        frames, ret = rollout_frames(d, policy, chip, episode, max_steps, size)
        clips.append(frames)
        returns.append(round(ret, 2))
    frames = side_by_side(*clips) if len(clips) > 1 else clips[0]
    path = write_gif(frames, out, fps, size=size * len(clips))
    from PIL import Image

    with Image.open(path) as gif:  # what the file holds: Pillow merges identical consecutive frames into one
        in_file = gif.n_frames
    return {"written": str(path), "runs": [str(d) for d in run_dirs], "rendered": len(frames), "frames": in_file,
            "returns": returns, "policy": policy, "loihi": chip, "episode": episode}
