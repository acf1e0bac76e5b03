"""Solutions, notebook 01."""
import torch

D_C, D_V, V_TH = 0.5, 0.75, 0.5


def lif_step(c, v, o_prev, inp):
    c = D_C * c + inp  # Algorithm 1, line 9
    v = D_V * v * (1 - o_prev) + c  # line 10: hard reset through the previous spike
    o = (v > V_TH).to(v.dtype)  # line 11: strict threshold
    return c, v, o


def firing_count(current, T):
    c = v = o = torch.zeros(1, dtype=torch.float64)
    n = 0
    for _ in range(T):
        c, v, o = lif_step(c, v, o, torch.full((1,), current, dtype=torch.float64))
        n += int(o.item())
    return n
