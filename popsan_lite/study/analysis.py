"""Analyses of learned populations (paper Sec. 3.3, Fig. 5).

* ``encoder_separation``: the average pairwise L2 distance between the spike encodings of a set
  of observations (each encoding is the encoder's whole spike train, T x obs_dim x P_in values,
  flattened). The paper: the learned encoder separates observations more than the fixed one.
* ``receptive_fields``: for every output neuron of one action dimension, the joint density of
  (the neuron's firing rate, the action value) over real episodes, by kernel density estimation
  with scikit-learn's ``KernelDensity``. Bandwidth rule (stated): each coordinate is divided by
  its standard deviation, floored at ``min_scale`` = 0.1 (firing rates are multiples of 1/T, so
  a nearly silent neuron would otherwise get a kernel narrower than anything the data resolve),
  then a Gaussian kernel of bandwidth Scott's factor n^(-1/(d+4)) = n^(-1/6) for d = 2 is used;
  densities are mapped back to the original units (divided by scale_x * scale_y).
"""
from __future__ import annotations

import numpy as np
import torch


@torch.no_grad()
def encoder_separation(encoder, s: torch.Tensor, timesteps: int = 5) -> float:
    """Mean L2 distance over all pairs of observations in ``s`` (B, obs_dim) of their spike trains."""
    if s.shape[0] < 2:
        raise ValueError("encoder separation needs at least two observations")
    return l2_separation(encoder(s, timesteps).permute(1, 0, 2).reshape(s.shape[0], -1))


def l2_separation(encodings: torch.Tensor) -> float:
    """The mean L2 distance over all pairs of different rows (one flattened spike encoding per observation;
    paper Sec. 3.3; notebook 08's exercise 1)."""
    return float(torch.pdist(torch.as_tensor(encodings).double()).mean())


def standard_scales(points: np.ndarray, min_scale: float = 0.1):
    """Each column's mean and (population) standard deviation, floored at ``min_scale``: a neuron whose
    rate barely changes would otherwise be stretched without bound."""
    points = np.asarray(points, float)
    return points.mean(0), np.maximum(points.std(0), min_scale)


def standardise(points: np.ndarray, min_scale: float = 0.1) -> np.ndarray:
    """(n, 2) points, each column minus its mean over its floored standard deviation, as
    ``receptive_fields`` scales them before its KDE (notebook 09's exercise 2)."""
    mean, std = standard_scales(points, min_scale)
    return (np.asarray(points, float) - mean) / std


def kde_at(points: np.ndarray, x, h: float) -> float:
    """The 2-D Gaussian kernel density estimate of ``points`` (n, 2) at ``x`` with bandwidth ``h``: the mean
    over points of exp(-|x - p|^2 / 2 h^2) / (2 pi h^2), which ``receptive_fields`` evaluates with
    scikit-learn's ``KernelDensity`` (notebook 09's exercise 1)."""
    d2 = ((np.asarray(points, float) - np.asarray(x, float)) ** 2).sum(-1)
    return float(np.exp(-d2 / (2 * h * h)).mean() / (2 * np.pi * h * h))


def scott_bandwidth(n: int, d: int = 2) -> float:
    return float(n ** (-1.0 / (d + 4)))


def receptive_fields(activity: np.ndarray, action: np.ndarray, grid: int = 60, max_points: int = 4000,
                     seed: int = 0, min_scale: float = 0.1) -> dict:
    """KDE of (activity[:, i], action) for every neuron i; returns the grid and the densities.

    ``activity`` (n, neurons), firing rates in [0, 1]; ``action`` (n,). Densities are (neurons,
    grid, grid) over the action axis (rows) and the activity axis (columns).
    """
    from sklearn.neighbors import KernelDensity

    activity, action = np.asarray(activity, float), np.asarray(action, float)
    if activity.ndim != 2 or action.shape != (activity.shape[0],):
        raise ValueError(f"activity must be (n, neurons) and action (n,), got {activity.shape} and {action.shape}")
    if activity.shape[0] > max_points:  # KDE cost grows with n; a subsample keeps it interactive
        idx = np.random.default_rng(seed).choice(activity.shape[0], max_points, replace=False)
        activity, action = activity[idx], action[idx]
    n = activity.shape[0]
    h = scott_bandwidth(n)
    xs = np.linspace(0.0, 1.0, grid)
    ys = np.linspace(action.min(), action.max(), grid) if action.max() > action.min() else action[:1] + np.linspace(-1, 1, grid)
    gx, gy = np.meshgrid(xs, ys)
    densities = []
    for i in range(activity.shape[1]):
        pts = np.column_stack([activity[:, i], action])
        mean, std = standard_scales(pts, min_scale)
        kde = KernelDensity(kernel="gaussian", bandwidth=h).fit((pts - mean) / std)
        z = np.column_stack([gx.ravel(), gy.ravel()])
        dens = np.exp(kde.score_samples((z - mean) / std)) / (std[0] * std[1])
        densities.append(dens.reshape(grid, grid))
    return {"activity_grid": xs, "action_grid": ys, "density": np.stack(densities), "bandwidth": h, "n": n}
