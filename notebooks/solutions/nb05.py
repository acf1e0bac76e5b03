"""Solutions, notebook 05."""
import math

import torch


def squashed_log_prob(u, mu, log_std):
    gauss = -0.5 * ((u - mu) / log_std.exp()) ** 2 - log_std - 0.5 * math.log(2 * math.pi)
    return (gauss - torch.log(1 - torch.tanh(u) ** 2)).sum(-1)  # the change of variables a = tanh(u)


def soft_q_target(r, d, q1_targ, q2_targ, logp_next, alpha, gamma):
    return r + gamma * (1 - d) * (torch.minimum(q1_targ, q2_targ) - alpha * logp_next)


def squashed_sample(mu, log_std):
    u = mu + log_std.exp() * torch.randn_like(mu)  # the bug used Normal(...).sample(): no gradient to mu, log_std
    return torch.tanh(u), u
