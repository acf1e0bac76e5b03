"""The actor kinds (``--actor``): each declared once, here, and registered by the last line.

An ``ActorKind`` (``rl/spec.py``) says how to build the actor from a config and what it is
(spiking, population-coded, deployable on the simulated chip, convertible), which config options
it reads and its defaults per algorithm family. A new design is a module declaring its kind and
one line in ``register`` below.
"""
from __future__ import annotations

from ..snn.ilcsan import ILCSAN
from ..snn.mdcsan import DEPLOY_REFUSAL, MDCSAN
from ..snn.networks import MLPActor, PopMLPActor, PopSAN
from ..snn.ratesan import RateSAN
from .spec import OFF_POLICY, ActorKind, register

SPIKING_OPTIONS = frozenset({"timesteps", "backward", "detach_reset"})  # every spiking actor's
POPULATION_OPTIONS = frozenset({"in_pop", "out_pop", "fixed_encoder"})  # every population-coded actor's


def learning_rate(off_policy: float, on_policy: float):
    """An actor learning rate per algorithm family (supplementary Sec. 2)."""
    return lambda algo, env: off_policy if algo.family == OFF_POLICY else on_policy


def _popsan(cfg, spec, output="tanh", **neuron):
    return PopSAN(spec.obs_dim, spec.act_dim, hidden=cfg.hidden, timesteps=cfg.timesteps, in_pop=cfg.in_pop,
                  out_pop=cfg.out_pop, encoding=cfg.encoding, learnable_encoder=not cfg.fixed_encoder,
                  act_limit=spec.act_limit, output=output, backward=cfg.backward, detach_reset=cfg.detach_reset,
                  **neuron)


def _lif(cfg, spec, output="tanh"):
    return _popsan(cfg, spec, output, d_c=0.0)  # no current decay: c_t = W o_t + b (Proxy Target's Table 3)


def _ilcsan(cfg, spec, output="tanh"):
    return ILCSAN(spec.obs_dim, spec.act_dim, hidden=cfg.hidden, timesteps=cfg.timesteps, in_pop=cfg.in_pop,
                  out_pop=cfg.out_pop, learnable_encoder=not cfg.fixed_encoder, act_limit=spec.act_limit,
                  output=output, backward=cfg.backward, detach_reset=cfg.detach_reset, connections=cfg.connections,
                  readout=cfg.readout)


def _mdcsan(cfg, spec, output="tanh"):
    return MDCSAN(spec.obs_dim, spec.act_dim, hidden=cfg.hidden, timesteps=cfg.timesteps, in_pop=cfg.in_pop,
                  out_pop=cfg.out_pop, learnable_encoder=not cfg.fixed_encoder, act_limit=spec.act_limit,
                  output=output, detach_reset=cfg.detach_reset)


def _mlp(cfg, spec, output="tanh"):
    return MLPActor(spec.obs_dim, spec.act_dim, cfg.hidden, act_limit=spec.act_limit, output=output)


def _ratesan(cfg, spec, output="tanh"):
    return RateSAN(spec.obs_dim, spec.act_dim, hidden=cfg.hidden, timesteps=cfg.timesteps, act_limit=spec.act_limit,
                   output=output, backward=cfg.backward, detach_reset=cfg.detach_reset, rate_output=cfg.rate_output)


def _popmlp(cfg, spec, output="tanh"):
    return PopMLPActor(spec.obs_dim, spec.act_dim, cfg.hidden, cfg.in_pop, cfg.out_pop, act_limit=spec.act_limit,
                       output=output, learnable_encoder=not cfg.fixed_encoder, out_activation=cfg.popmlp_output)


# Proxy Target's Table 5: the proxy network per neuron (current-based LIF: PopSAN's; LIF; dynamic neurons)
PROXY_CLIF = {"proxy_hidden": (800, 600), "proxy_lr": 3e-3}
PROXY_LIF = {"proxy_hidden": (512, 512), "proxy_lr": 1e-3}
PROXY_DN = {"proxy_hidden": (512, 512), "proxy_lr": 3e-3}

POPSAN = ActorKind("popsan", "PopSAN", "the population-coded spiking actor (paper Sec. 2.2)", _popsan,
                   spiking=True, population=True, deploys=True,
                   options=SPIKING_OPTIONS | POPULATION_OPTIONS | {"encoding"},
                   defaults={"actor_lr": learning_rate(1e-4, 5e-6), **PROXY_CLIF})
MLP = ActorKind("mlp", "the deep actor", "the deep actor (an MLP)", _mlp,
                defaults={"actor_lr": learning_rate(1e-3, 1e-4)}, label="deep actor")
# Tang et al. 2020's train_sddpg.py trains RateSAN at 1e-5
RATESAN = ActorKind("ratesan", "RateSAN", "rate-coded spiking actor (Tang et al. 2020)", _ratesan, spiking=True,
                    options=SPIKING_OPTIONS | {"rate_output"},
                    defaults={"actor_lr": learning_rate(1e-5, 5e-6), **PROXY_CLIF}, labelled=frozenset({"timesteps"}),
                    not_deployable="RateSAN's Bernoulli input neurons and single-neuron readout have no chip mapping here")
# popmlp trains at PopSAN's rates: at the deep actor's 1e-3 it collapsed to a saturated constant action on every
# Hopper-v5 seed (study popmlp_study, notebooks/reference/deviations.md)
POPMLP = ActorKind("popmlp", "popmlp", "deep actor with PopSAN's architecture, for conversion", _popmlp,
                   population=True, converts=True, options=POPULATION_OPTIONS | {"popmlp_output"},
                   defaults={"actor_lr": learning_rate(1e-4, 5e-6)}, label="DNN (PopSAN architecture)")

# The successors of PopSAN (issue "After PopSAN"): PopSAN with Proxy Target's plain LIF neurons; ILC-SAN; MDC-SAN
LIF = ActorKind("lif", "PopSAN-LIF", "PopSAN with plain LIF neurons, no current decay (Proxy Target's LIF actor)",
                _lif, spiking=True, population=True, deploys=True,
                options=SPIKING_OPTIONS | POPULATION_OPTIONS | {"encoding"},
                defaults={"actor_lr": learning_rate(1e-4, 5e-6), **PROXY_LIF})
ILC_SAN = ActorKind("ilcsan", "ILC-SAN", "PopSAN with intra-layer connections and a membrane readout (Chen et al. 2024)",
                    _ilcsan, spiking=True, population=True, deploys=True,
                    options=SPIKING_OPTIONS | POPULATION_OPTIONS | {"connections", "readout"},
                    defaults={"actor_lr": learning_rate(1e-4, 5e-6), **PROXY_CLIF})
MDC_SAN = ActorKind("mdcsan", "MDC-SAN", "population currents into second-order dynamic neurons (Zhang et al. 2022)",
                    _mdcsan, spiking=True, population=True,
                    options=frozenset({"timesteps", "detach_reset"}) | POPULATION_OPTIONS,
                    defaults={"actor_lr": learning_rate(1e-4, 5e-6), **PROXY_DN}, not_deployable=DEPLOY_REFUSAL)

register(POPSAN, MLP, RATESAN, POPMLP, LIF, ILC_SAN, MDC_SAN)
