"""popsan_lite: a minimal, readable PyTorch reference for PopSAN (Tang et al., CoRL 2020).

Population-coded spiking actor networks trained with deep RL; see README.md and notebooks/.
The package is layered, and imports only go down:

    snn/           neurons, BPTT, population coding, networks (PopSAN, deep actors), RateSAN, NumPy path
    rl/            config, envs, replay, run folders, TD3/DDPG, SAC, PPO and their loops, load_run
    neuromorphic/  simulated Loihi, energy models, NIR export (take a PopSAN, never a run folder)
    study/         conversion, analyses, report, benchmarks
    commands.py    run-folder glue for evaluate / loihi / energy / convert / export-nir
    cli.py         the command line (python -m popsan_lite ...)
"""
from .snn.coding import PopulationDecoder, PopulationEncoder
from .snn.networks import MLPActor, ObsNormalizer, PopMLPActor, PopSAN, QCritic, SpikingMLP, VCritic
from .snn.neurons import LIFLayer, spike
from .version import __version__

__all__ = ["PopSAN", "SpikingMLP", "LIFLayer", "spike", "PopulationEncoder", "PopulationDecoder",
           "MLPActor", "PopMLPActor", "QCritic", "VCritic", "ObsNormalizer", "__version__"]
