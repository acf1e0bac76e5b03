"""Solutions, notebook 12."""
import numpy as np


def standard_error(values):
    v = np.asarray(values, dtype=float)
    return float(v.std(ddof=1) / np.sqrt(len(v)))


def welch_t(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return (a.mean() - b.mean()) / np.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)
