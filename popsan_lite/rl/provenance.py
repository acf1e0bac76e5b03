"""Provenance: which code, on which machine, with which libraries, made a result.

A run's ``config.json`` records it when the run starts (and, for each resume, the commit and machine
that continued it); every post-step result (``evaluate --held-out``, ``loihi``, ``convert``) records
it with its own wall time. A reviewer on another machine reads from it why a float differs in the
last digits (another CPU's kernels, another library version) without having the machine.
"""
from __future__ import annotations

import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path

LIBRARIES = ("torch", "gymnasium", "mujoco", "numpy")  # the versions that change a trained run's numbers


def git_commit() -> str:
    """The commit of the package's source tree, with ``-dirty`` for uncommitted changes ("" if none)."""
    try:
        here = Path(__file__).resolve().parent
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "") if out.returncode == 0 else ""
    except (OSError, subprocess.SubprocessError):
        return ""


def cpu_model() -> str:
    """The processor's model name (``/proc/cpuinfo`` on Linux; ``platform.processor()`` elsewhere)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def library_versions() -> dict:
    out = {}
    for name in LIBRARIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def machine() -> dict:
    """The machine and libraries: CPU model and cores, torch's CPU kernels, OS, Python, library versions."""
    import torch

    try:
        capability = torch.backends.cpu.get_cpu_capability()
    except AttributeError:  # an older torch
        capability = ""
    return {"cpu": cpu_model(), "cores": os.cpu_count(), "torch_cpu_capability": capability,
            "cuda_device": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
            "platform": platform.platform(), "python": platform.python_version(), "libraries": library_versions()}


def provenance(wall_seconds: float | None = None) -> dict:
    """What a derived result records of the code and machine that made it (and how long it took)."""
    from ..version import __version__

    out = {"version": __version__, "commit": git_commit(), "machine": machine()}
    if wall_seconds is not None:
        out["wall_seconds"] = round(wall_seconds, 1)
    return out
