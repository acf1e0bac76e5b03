"""One interface for the chip models: encoder spikes in; actions, per-layer spikes and counts out.

A backend is built from a ``Deployment``: the float network and its mapping (``loihi.LoihiPopSAN``:
the per-layer scales, 8-bit weights, thresholds and decays that the deployment computes once), so
that a backend may run either. It runs ``infer(spikes) -> ChipRun`` on encoder spikes (T, B, N_in),
the same spikes for every backend. Each is declared once, as a ``Backend``: how to build it, what it
needs installed, which networks it maps, and its own lines of the energy table. The two here:

* ``opcount``: the package's integer simulator itself (``loihi.py``), whose operation counts
  ``energy.py`` prices with Davies et al. 2018's per-operation energies (the reference every other
  backend is compared with);
* ``sanafe``: SANA-FE's Loihi architecture model (``sanafe_chip.py``, the optional GPL-3 extra),
  which measures energy by category and chip time.

``energy RUN --backend NAME`` runs the chosen backend beside ``opcount`` on the same inferences
(``commands.backend_comparison``). A third backend is one module with a class whose ``infer``
returns a ``ChipRun``, and one ``Backend`` line in ``CHIP_BACKENDS`` (``tests/test_extension.py``
registers a float reference this way). No other module names a backend.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from ..snn.ilcsan import ILCSAN
from .chip import ChipBackend, ChipRun  # noqa: F401  (the interface, re-exported here)


@dataclass(frozen=True)
class Deployment:
    """What a backend is built from: the float network (``net``) and its mapping (``sim``, a
    ``loihi.LoihiPopSAN`` of it)."""

    net: object
    sim: object


@dataclass(frozen=True)
class Backend:
    """A chip model, declared once."""

    name: str
    help: str  # one clause for the command line's help
    build: Callable[[Deployment], ChipBackend]
    check: Callable[[], None] | None = None  # raises ImportError with the install sentence where it cannot run
    refuses: Callable[[object], str | None] = lambda net: None  # why it cannot map ``net``, or None
    table_lines: Callable[[dict], list[str]] = lambda result: []  # its lines of energy's Table 2 layout


def _sanafe(d: Deployment):
    from .sanafe_chip import SanafeLoihi  # the optional extra: imported only when asked for
    return SanafeLoihi(d.sim)


def _sanafe_check() -> None:
    from .sanafe_chip import require_sanafe
    require_sanafe()


def _sanafe_refuses(net) -> str | None:
    if isinstance(net, ILCSAN):
        return ("SANA-FE is given PopSAN's feed-forward layers; an ILC-SAN's intra-layer synapses only the op-count "
                "model simulates")
    return None


def _sanafe_lines(result: dict) -> list[str]:
    from .sanafe_chip import table_lines
    return table_lines(result)


REFERENCE = "opcount"
CHIP_BACKENDS = {b.name: b for b in (
    Backend("opcount", "operation counts x published per-operation energies (the default)", lambda d: d.sim),
    Backend("sanafe", "also SANA-FE's Loihi model (energy by category and chip time per inference; needs the "
                      'optional, GPL-3 sanafe package: pip install "popsan_lite[sanafe]")',
            _sanafe, _sanafe_check, _sanafe_refuses, _sanafe_lines),
)}


def require(name: str) -> None:
    """Raise ImportError (one sentence: what to install) if backend ``name`` cannot run here."""
    check = CHIP_BACKENDS[name].check
    if check is not None:
        check()


def build(name: str, deployment: Deployment) -> ChipBackend:
    return CHIP_BACKENDS[name].build(deployment)


def options_help() -> str:
    """The backends for ``--backend``'s help, from their declarations."""
    return "; ".join(f"{b.name}: {b.help}" for b in CHIP_BACKENDS.values())
