"""Solutions, notebook 09."""
import numpy as np


def kde_at(points, x, h):
    sq = ((points - x) ** 2).sum(1)  # squared distances to every (standardised) point
    return float(np.mean(np.exp(-sq / (2 * h * h))) / (2 * np.pi * h * h))  # each kernel a unit-mass 2-D Gaussian


def standardise(points, min_scale):
    return (points - points.mean(0)) / np.maximum(points.std(0), min_scale)
