"""Solutions, notebook 10."""
import numpy as np


def integer_decay(x, d):
    y = x * (4096 - d)
    return np.sign(y) * (np.abs(y) >> 12)  # multiply and shift, truncating toward zero


def weight_mapping(W, b, v_th):
    scale = 255 / max(np.abs(W).max(), np.abs(b).max())
    Wq = np.trunc(np.clip(W * scale, -255, 255)).astype(np.int64)
    bq = np.trunc(np.clip(b * scale, -255, 255)).astype(np.int64)
    return Wq, bq, np.trunc(v_th * scale)
