"""Fast single-observation inference for a trained PopSAN, in NumPy (the deployment path).

A batch of one is dominated by per-operation overhead in PyTorch (a few microseconds per call,
about a hundred calls per forward). ``NumpyPopSAN`` runs the same arithmetic as ``PopSAN`` with
NumPy's far cheaper small-array calls, and is *event-driven*: each layer's input current
``W o_t + b`` is computed only from the inputs that spiked at some timestep (rows of W that no
spike reaches are never read), all T timesteps in one small matrix product.

It computes ``PopSAN.forward``'s equations in float32 with the current recursion summed in closed
form, so results agree to rounding: the tests check identical spike trains and actions to float
tolerance against the torch path on many observations. Deterministic encoding
only: probabilistic encoding draws random numbers, which is what the torch path is for.
"""
from __future__ import annotations

import numpy as np
import torch

from .networks import PopSAN


class NumpyPopSAN:
    """``NumpyPopSAN(popsan)(s) -> action``: one normalised observation (obs_dim,) -> (act_dim,)."""

    def __init__(self, net: PopSAN):
        if net.encoder.encoding != "deterministic":
            raise ValueError("NumpyPopSAN supports deterministic encoding only; use PopSAN itself "
                             "for probabilistic encoding")
        opts = net.snn.options
        if opts["reset"] != "hard":
            raise ValueError("NumpyPopSAN implements the hard reset of PopSAN only")
        f32 = lambda t: t.detach().cpu().numpy().astype(np.float32)  # noqa: E731
        self.obs_dim, self.T = net.obs_dim, net.timesteps
        self.mu, self.sigma = f32(net.encoder.mu), f32(net.encoder.sigma)
        self.theta = np.float32(1.0 - net.encoder.eps)
        self.d_c, self.d_v, self.v_th = np.float32(opts["d_c"]), np.float32(opts["d_v"]), np.float32(opts["v_th"])
        t = np.arange(self.T)
        self.L = np.tril(float(opts["d_c"]) ** (t[:, None] - t[None, :])).astype(np.float32)
        self.layers = [(f32(l.fc.weight).T.copy(), f32(l.fc.bias), self.L.sum(1, keepdims=True) * f32(l.fc.bias))
                       for l in net.snn.layers]
        self.dec_w, self.dec_b = f32(net.decoder.weight), f32(net.decoder.bias)
        self.act_dim, self.out_pop = net.decoder.act_dim, net.decoder.pop
        self.tanh, self.act_limit = net.output == "tanh", np.float32(net.act_limit)

    def spikes(self, s: np.ndarray) -> list[np.ndarray]:
        """Spike trains (T, N_k) of the encoder and of every LIF layer for one observation."""
        s = np.asarray(s, dtype=np.float32).reshape(self.obs_dim, 1)
        A = np.exp(np.float32(-0.5) * ((s - self.mu) / self.sigma) ** 2).ravel()  # paper eq. 1
        fired = np.empty((self.T, A.size), dtype=bool)
        v = np.zeros_like(A)
        for t in range(self.T):  # paper eq. 2: soft-reset IF, threshold 1 - eps
            v += A
            np.greater(v, self.theta, out=fired[t])
            np.subtract(v, self.theta, out=v, where=fired[t])
        x = fired.astype(np.float32)
        trains = [x]
        for W_t, b, Lb in self.layers:  # Algorithm 1, layer-major
            # The current recursion c_t = d_c c_{t-1} + W o_t + b is linear: C = (L X) W + L b with
            # L[t, s] = d_c^(t-s) for s <= t. Event-driven: only rows of W reached by a spike are read.
            active = np.flatnonzero(x.any(axis=0))
            C = (self.L @ x[:, active]) @ W_t[active] + Lb if active.size else Lb.copy()
            fired = np.empty(C.shape, dtype=bool)
            w = np.zeros(C.shape[1], dtype=np.float32)  # d_v v_{t-1} (1 - o_{t-1})
            for t in range(self.T):
                v = np.add(w, C[t])  # v_t = d_v v_{t-1} (1 - o_{t-1}) + c_t
                np.greater(v, self.v_th, out=fired[t])  # o_t
                w = np.where(fired[t], np.float32(0.0), v * self.d_v)  # hard reset, then decay
            x = fired.astype(np.float32)
            trains.append(x)
        return trains

    def __call__(self, s: np.ndarray) -> np.ndarray:
        fr = self.spikes(s)[-1].mean(axis=0).reshape(self.act_dim, self.out_pop)
        a = (fr * self.dec_w).sum(axis=1) + self.dec_b
        return self.act_limit * np.tanh(a) if self.tanh else a


def numpy_policy(net: PopSAN):
    """A convenience: ``NumpyPopSAN`` when it applies, else a torch single-observation wrapper."""
    try:
        return NumpyPopSAN(net)
    except ValueError:
        def act(s):
            with torch.no_grad():
                return net(torch.as_tensor(s, dtype=torch.float32).unsqueeze(0))[0].numpy()
        return act
