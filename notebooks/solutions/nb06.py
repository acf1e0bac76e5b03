"""Solutions, notebook 06."""
import torch


def gae(rew, val, next_val, ended, gamma, lam):
    adv, running = torch.zeros_like(rew), torch.zeros_like(rew[0])
    for t in reversed(range(rew.shape[0])):
        delta = rew[t] + gamma * next_val[t] - val[t]  # bootstraps from V(final obs) when truncated, 0 when terminal
        running = delta + gamma * lam * (1 - ended[t]) * running  # the chain is cut at every episode end
        adv[t] = running
    return adv


def clipped_surrogate(logp, logp_old, adv, clip):
    ratio = torch.exp(logp - logp_old)
    return -torch.min(ratio * adv, ratio.clamp(1 - clip, 1 + clip) * adv).mean()


def bootstrap_values(v_step, v_reset, terminated, truncated):
    return torch.where(terminated, torch.zeros_like(v_step), v_step)  # the bug zeroed truncated steps too
