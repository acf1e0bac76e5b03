"""Solutions, notebook 08."""
import torch


def l2_separation(encodings):
    n = encodings.shape[0]
    d = torch.cdist(encodings, encodings)  # all pairwise L2 distances
    i, j = torch.triu_indices(n, n, offset=1)  # each pair of different observations once
    return float(d[i, j].mean())


def population_decoder(counts, T, weight, bias):
    fr = (counts / T).view(counts.shape[0], *weight.shape)  # (B, act_dim, pop) firing rates
    return (fr * weight).sum(-1) + bias
