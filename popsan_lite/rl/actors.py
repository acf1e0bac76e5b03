"""The actor kinds (``--actor``): each declared once, here, and registered by the last line.

An ``ActorKind`` (``rl/spec.py``) says how to build the actor from a config and what it is
(spiking, population-coded, deployable on the simulated chip, convertible), which config options
it reads and its defaults per algorithm family. A new design is a module declaring its kind and
one line in ``register`` below.
"""
from __future__ import annotations

from ..snn.networks import MLPActor, PopMLPActor, PopSAN
from ..snn.ratesan import RateSAN
from .spec import OFF_POLICY, ActorKind, register

SPIKING_OPTIONS = frozenset({"timesteps", "backward", "detach_reset"})  # every spiking actor's
POPULATION_OPTIONS = frozenset({"in_pop", "out_pop", "fixed_encoder"})  # every population-coded actor's


def learning_rate(off_policy: float, on_policy: float):
    """An actor learning rate per algorithm family (supplementary Sec. 2)."""
    return lambda algo, env: off_policy if algo.family == OFF_POLICY else on_policy


def _popsan(cfg, spec, output="tanh"):
    return PopSAN(spec.obs_dim, spec.act_dim, hidden=cfg.hidden, timesteps=cfg.timesteps, in_pop=cfg.in_pop,
                  out_pop=cfg.out_pop, encoding=cfg.encoding, learnable_encoder=not cfg.fixed_encoder,
                  act_limit=spec.act_limit, output=output, backward=cfg.backward, detach_reset=cfg.detach_reset)


def _mlp(cfg, spec, output="tanh"):
    return MLPActor(spec.obs_dim, spec.act_dim, cfg.hidden, act_limit=spec.act_limit, output=output)


def _ratesan(cfg, spec, output="tanh"):
    return RateSAN(spec.obs_dim, spec.act_dim, hidden=cfg.hidden, timesteps=cfg.timesteps, act_limit=spec.act_limit,
                   output=output, backward=cfg.backward, detach_reset=cfg.detach_reset, rate_output=cfg.rate_output)


def _popmlp(cfg, spec, output="tanh"):
    return PopMLPActor(spec.obs_dim, spec.act_dim, cfg.hidden, cfg.in_pop, cfg.out_pop, act_limit=spec.act_limit,
                       output=output, learnable_encoder=not cfg.fixed_encoder, out_activation=cfg.popmlp_output)


POPSAN = ActorKind("popsan", "PopSAN", "the population-coded spiking actor (paper Sec. 2.2)", _popsan,
                   spiking=True, population=True, deploys=True,
                   options=SPIKING_OPTIONS | POPULATION_OPTIONS | {"encoding"},
                   defaults={"actor_lr": learning_rate(1e-4, 5e-6)})
MLP = ActorKind("mlp", "the deep actor", "the deep actor (an MLP)", _mlp,
                defaults={"actor_lr": learning_rate(1e-3, 1e-4)}, label="deep actor")
# Tang et al. 2020's train_sddpg.py trains RateSAN at 1e-5
RATESAN = ActorKind("ratesan", "RateSAN", "rate-coded spiking actor (Tang et al. 2020)", _ratesan, spiking=True,
                    options=SPIKING_OPTIONS | {"rate_output"}, defaults={"actor_lr": learning_rate(1e-5, 5e-6)},
                    labelled=frozenset({"timesteps"}))
# popmlp trains at PopSAN's rates: at the deep actor's 1e-3 it collapsed to a saturated constant action on every
# Hopper-v5 seed (study popmlp_study, README Deviations)
POPMLP = ActorKind("popmlp", "popmlp", "deep actor with PopSAN's architecture, for conversion", _popmlp,
                   population=True, converts=True, options=POPULATION_OPTIONS | {"popmlp_output"},
                   defaults={"actor_lr": learning_rate(1e-4, 5e-6)}, label="DNN (PopSAN architecture)")

register(POPSAN, MLP, RATESAN, POPMLP)
