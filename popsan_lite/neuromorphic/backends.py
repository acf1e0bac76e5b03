"""One interface for the chip models: encoder spikes in; actions, per-layer spikes and counts out.

A backend is built from the mapped network (``loihi.LoihiPopSAN``: the per-layer scales, 8-bit
weights, thresholds and decays that the deployment computes once) and runs
``infer(spikes) -> ChipRun`` on encoder spikes (T, B, N_in), the same spikes for every backend.
The two here:

* ``opcount``: the package's integer simulator itself (``loihi.py``), whose operation counts
  ``energy.py`` prices with Davies et al. 2018's per-operation energies;
* ``sanafe``: SANA-FE's Loihi architecture model (``sanafe_chip.py``, the optional GPL-3 extra),
  which measures energy by category and chip time.

``energy RUN --backend NAME`` runs the chosen backend beside ``opcount`` on the same inferences
(``commands.backend_comparison``). A third backend is one module with a class whose ``infer``
returns a ``ChipRun``, and one line in ``CHIP_BACKENDS``.
"""
from __future__ import annotations

from .chip import ChipBackend, ChipRun  # noqa: F401  (the interface, re-exported here)


def _opcount(sim):
    return sim


def _sanafe(sim):
    from .sanafe_chip import SanafeLoihi  # the optional extra: imported only when asked for
    return SanafeLoihi(sim)


def _sanafe_available() -> None:
    from .sanafe_chip import require_sanafe
    require_sanafe()


# name -> (build(sim) -> ChipBackend, check() raising ImportError with the install sentence, or None)
CHIP_BACKENDS = {"opcount": (_opcount, None), "sanafe": (_sanafe, _sanafe_available)}


def require(name: str) -> None:
    """Raise ImportError (one sentence: what to install) if backend ``name`` cannot run here."""
    check = CHIP_BACKENDS[name][1]
    if check is not None:
        check()


def build(name: str, sim) -> ChipBackend:
    return CHIP_BACKENDS[name][0](sim)
