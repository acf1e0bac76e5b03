"""popsan_lite: a minimal, readable PyTorch reference for PopSAN (Tang et al., CoRL 2020).

Population-coded spiking actor networks trained with deep RL; see README.md and notebooks/.
"""
from .coding import PopulationDecoder, PopulationEncoder
from .networks import MLPActor, ObsNormalizer, PopSAN, QCritic, SpikingMLP, VCritic
from .neurons import LIFLayer, spike

__version__ = "0.1.0"
__all__ = ["PopSAN", "SpikingMLP", "LIFLayer", "spike", "PopulationEncoder", "PopulationDecoder",
           "MLPActor", "QCritic", "VCritic", "ObsNormalizer"]
