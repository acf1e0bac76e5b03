"""Solutions, notebook 12."""
import numpy as np


def standard_error(values):
    v = np.asarray(values, dtype=float)
    return float(v.std(ddof=1) / np.sqrt(len(v)))
