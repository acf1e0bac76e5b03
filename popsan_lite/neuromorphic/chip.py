"""What a chip backend returns (``backends.py`` has the backends): a data type, imported by every
backend and by the registry alike."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass
class ChipRun:
    """What a backend returns for a batch of B inferences."""

    actions: np.ndarray  # (B, act_dim): the output population's spike counts decoded on the host
    layers: list  # per LIF layer, its spikes (T, B, n_k) in its own T-step window
    counts: dict  # per inference: this backend's operation counts or measurements (energies, time)
    chip_steps: list | None = None  # per layer, spikes (T + K, B, n_k) over every chip step, where modelled
    notes: dict = field(default_factory=dict)  # what the backend reports beside (cores used, what differs)


class ChipBackend(Protocol):
    def infer(self, spikes: np.ndarray) -> ChipRun: ...
