"""Solutions, notebook 04."""
import torch


def target_action(mu_targ, noise, sigma, c, limit):
    return (mu_targ + (sigma * noise).clamp(-c, c)).clamp(-limit, limit)  # target policy smoothing


def td3_target(r, d, q1_targ, q2_targ, gamma):
    return r + gamma * (1 - d) * torch.minimum(q1_targ, q2_targ)  # clipped double-Q, no bootstrap at terminals


def polyak_average(target, online, polyak):
    return polyak * target + (1 - polyak) * online  # the bug swapped the weights: the target moves slowly
