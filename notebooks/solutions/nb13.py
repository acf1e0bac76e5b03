"""Solutions, notebook 13."""
import torch

from popsan_lite.snn.neurons import spike


def proxy_loss(proxy_actions, actor_actions):
    return ((proxy_actions - actor_actions.detach()) ** 2).mean()  # the actor is the target: no gradient into it


def membrane_readout(v, readout):
    if readout == "last-mem":
        return v[-1]
    if readout == "mean-mem":
        return v.mean(0)
    hi, lo = v.max(0).values, v.min(0).values
    return torch.where(hi.abs() > lo.abs(), hi, lo)  # the extreme of larger magnitude; the min on a tie


def dn_step(c, v, u, o_prev, inp):
    theta_v, theta_u, theta_r, theta_s = -0.172, 0.529, 0.021, 0.132
    c = 0.5 * c + inp
    v = v * (1 - o_prev) + o_prev * theta_r  # reset to theta_r after a spike
    u = u + o_prev * theta_s  # a spike raises the resistance
    v, u = v + (v * v - v - u + c), u + (theta_v * v - theta_u * u)  # both from V' and U'
    return c, v, u, spike(v)
