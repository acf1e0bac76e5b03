"""Solutions, notebook 11."""
import numpy as np


def synaptic_ops(spikes, W):
    reach = np.count_nonzero(W, axis=0)  # synapses each input reaches with a non-zero weight
    return int(spikes.sum(0) @ reach)


def compartment_updates(n_in, sizes, T):
    K = len(sizes)
    return (T + K) * (n_in + K + sum(sizes))  # relays, bias neurons, LIF neurons, every chip step
