"""Solutions, notebook 08."""
import torch


def l2_separation(encodings):
    n = encodings.shape[0]
    d = torch.cdist(encodings, encodings)  # all pairwise L2 distances
    i, j = torch.triu_indices(n, n, offset=1)  # each pair of different observations once
    return float(d[i, j].mean())
