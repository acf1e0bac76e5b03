"""Solutions, notebook 03."""
import torch

EPS = 1e-3


def gaussian_field(s, mu, sigma):
    return torch.exp(-0.5 * ((s - mu) / sigma) ** 2)  # paper eq. 1


def deterministic_encoder(A, T):
    v, out = torch.zeros_like(A), []
    for _ in range(T):  # paper eq. 2: one-step soft-reset IF neurons
        v = v + A
        spikes = (v > 1 - EPS).to(A.dtype)
        v = v - spikes * (1 - EPS)
        out.append(spikes)
    return torch.stack(out)
