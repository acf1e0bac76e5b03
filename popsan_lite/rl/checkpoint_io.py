"""Checkpoint files as data: written atomically, read with ``torch.load(..., weights_only=True)``.

A checkpoint (``checkpoint.pt``, ``policy.pt``, ``best_policy.pt``, and the shipped ones) is plain
tensors, numbers, strings and containers tagged with ``FORMAT``: loading one never runs code. A file
that is not such data is refused in one sentence; a damaged one (truncated, overwritten) is named
as damaged, with the intact files of the same folder that still serve (``damaged_message``).
"""
from __future__ import annotations

import io
import pickle
import zipfile
from pathlib import Path

import torch

from ..files import atomic_write_bytes
from .artifacts import BEST_POLICY, CHECKPOINT, POLICY, POLICY_FILES
from .config import UsageError

FORMAT = "popsan_lite/1"


def save_checkpoint(path: Path, payload: dict) -> None:
    buf = io.BytesIO()
    torch.save({"format": FORMAT, **payload}, buf)
    atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path: Path, map_location="cpu") -> dict:
    """Load a checkpoint as data only. Refuses anything that is not plain tensors and containers,
    and says so separately when the file is damaged (with the intact files that remain)."""
    path = Path(path)
    if not path.exists():
        raise UsageError(f"no checkpoint at {path}; is this a run folder written by `popsan_lite train`?")
    if not looks_like_torch_file(path):  # random bytes are damage, not an attack
        raise UsageError(damaged_message(path, ValueError("neither a torch.save archive nor a pickle")))
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        if "weights only" in str(exc).lower() or "weights_only" in str(exc).lower():
            raise UsageError(f"refusing to load {path}: it is not a plain-data popsan_lite checkpoint "
                             f"(it holds objects that would run code when unpickled)") from None
        raise UsageError(damaged_message(path, exc)) from None
    except (RuntimeError, EOFError, OSError, ValueError, zipfile.BadZipFile) as exc:
        raise UsageError(damaged_message(path, exc)) from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise UsageError(f"{path} is not a {FORMAT} checkpoint")
    return ckpt


def looks_like_torch_file(path: Path) -> bool:
    """A zip archive (``torch.save``) or a pickle stream (protocol 2-5 header: the legacy format)."""
    if zipfile.is_zipfile(path):
        return True
    with open(path, "rb") as f:
        head = f.read(2)
    return len(head) == 2 and head[0] == 0x80 and 2 <= head[1] <= 5


def damaged_message(path: Path, exc: Exception) -> str:
    """One sentence: the file is damaged, and which files of the same folder are intact."""
    reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    others = [name for name in (BEST_POLICY, POLICY, CHECKPOINT)
              if name != path.name and (path.parent / name).exists() and zipfile.is_zipfile(path.parent / name)]
    if path.name == CHECKPOINT:
        hint = (f"training cannot resume from it, but {' and '.join(others)} in the same folder "
                f"{'look' if len(others) > 1 else 'looks'} intact and still serve{'' if len(others) > 1 else 's'} "
                "evaluate, loihi, convert and energy") if others else \
            "no intact policy file is left in the folder; train the run again"
    elif others:
        option = {v: k for k, v in POLICY_FILES.items()}.get(others[0])
        hint = f"use {others[0]} from the same folder instead" + (f" (--policy {option})" if option else "")
    else:
        hint = "no intact checkpoint is left in the folder; train the run again"
    return f"{path} is damaged ({type(exc).__name__}: {reason}); {hint}"
