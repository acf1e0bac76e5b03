"""Hand-derived backpropagation through time for a stack of LIF layers (supplementary eqs. 5-9).

One ``torch.autograd.Function`` runs the whole spiking MLP over all T timesteps and gives its
backward in closed form. Because spikes reach the next layer in the same timestep (no delay),
layer k at step t needs only layer k-1 at step t, so the forward can run *layer-major*: one
matrix product ``W o^(k-1)`` for all T timesteps at once, then a short elementwise loop over t.
The backward is layer-major too. This is the fast path; ``neurons.LIFLayer`` stepped by autograd
is the reference path, and the two agree (``tests/test_bptt.py``).

Derivation (layer k, timestep t; ``g_x`` means dL/dx, summed over every path):

    v_{t+1} = d_v v_t (1 - o_t) + c_{t+1},   c_{t+1} = d_c c_t + W o_{t+1}^(k-1) + b,   o_t = H(v_t - V_th)

    g_o_t  = (from layer k+1 or the decoder)  [- d_v v_t g_v_{t+1}   if the reset is differentiated]
    g_v_t  = z(v_t) g_o_t + d_v (1 - o_t) g_v_{t+1}                            (supp. eq. 7, line 1)
    g_c_t  = g_v_t + d_c g_c_{t+1}                                              (supp. eq. 7, line 2)
    g_o_t^(k-1) = W^T g_c_t                                                     (supp. eq. 7, line 3)
    g_W = sum_t g_c_t o_t^(k-1)^T,   g_b = sum_t g_c_t                          (supp. eq. 9)

with the terms from t+1 absent at t = T. Deviation from the printed paper: supplementary eq. 7
writes ``g_c_t = g_v_{t+1} + d_c g_c_{t+1}``; Algorithm 1 puts c_t into v_t (not v_{t+1}), so the
first term must be ``g_v_t``. Autograd agrees with the corrected form (notebook 02 shows the check).

Soft reset ``v_{t+1} = d_v (v_t - V_th o_t) + c_{t+1}`` changes two terms: the carry is
``d_v g_v_{t+1}`` and the differentiated reset adds ``- d_v V_th g_v_{t+1}`` to ``g_o_t``.
"""
from __future__ import annotations

import torch


class SpikingMLPFunction(torch.autograd.Function):
    """Forward of all LIF layers over all timesteps, with the closed-form BPTT as backward.

    ``apply(x, options, W_1, b_1, ..., W_K, b_K)`` with input spikes ``x`` of shape (T, B, N_0)
    and ``options = (d_c, d_v, v_th, window, reset, detach_reset)``. Returns a tuple of the spike
    trains of every layer, each (T, B, N_k); the last one feeds the decoder.
    """

    @staticmethod
    def forward(ctx, x, options, *params):
        d_c, d_v, v_th, _window, reset, _detach = options
        T, B = x.shape[0], x.shape[1]
        inputs, volts, spikes = [x], [], []
        o_in = x
        for k in range(len(params) // 2):
            W, b = params[2 * k], params[2 * k + 1]
            # Input current W o_t + b for every timestep in one matrix product.
            drive = torch.addmm(b, o_in.reshape(T * B, -1), W.t()).view(T, B, -1)
            V = torch.empty_like(drive)
            O = torch.empty_like(drive)
            c = torch.zeros_like(drive[0])
            v = torch.zeros_like(c)
            o = torch.zeros_like(c)
            for t in range(T):
                c = c.mul_(d_c).add_(drive[t])  # c_t = d_c c_{t-1} + W o_t + b
                if reset == "hard":  # v_t = d_v v_{t-1} (1 - o_{t-1}) + c_t
                    v = torch.addcmul(c, v, 1.0 - o, value=d_v)
                else:  # v_t = d_v (v_{t-1} - V_th o_{t-1}) + c_t
                    v = torch.add(c, v - v_th * o, alpha=d_v)
                V[t] = v
                O[t] = v > v_th  # o_t = 1[v_t > V_th]
                o = O[t]
            volts.append(V)
            spikes.append(O)
            inputs.append(O)
            o_in = O
        ctx.options = options
        ctx.n_layers = len(spikes)
        ctx.save_for_backward(*inputs[:-1], *volts, *spikes, *params)
        return tuple(spikes)

    @staticmethod
    def backward(ctx, *grad_spikes):
        d_c, d_v, v_th, window, reset, detach_reset = ctx.options
        K = ctx.n_layers
        saved = ctx.saved_tensors
        inputs, volts, spikes, params = saved[:K], saved[K:2 * K], saved[2 * K:3 * K], saved[3 * K:]
        grads = [None] * len(params)
        g_o = grad_spikes[K - 1]
        g_o = torch.zeros_like(spikes[K - 1]) if g_o is None else g_o
        g_x = None
        for k in reversed(range(K)):
            V, O, W = volts[k], spikes[k], params[2 * k]
            T = V.shape[0]
            z = ((V - v_th).abs() < window).to(V.dtype)  # pseudo-gradient z(v_t), eq. 4
            G_c = torch.empty_like(V)
            g_v = g_c = None
            for t in reversed(range(T)):
                g_o_t = g_o[t]
                if g_v is None:  # t = T: no gradient from the future
                    g_v = z[t] * g_o_t
                    g_c = g_v.clone()
                else:
                    if not detach_reset:  # o_t also enters v_{t+1} through the reset
                        reset_term = V[t] if reset == "hard" else v_th
                        g_o_t = g_o_t - d_v * reset_term * g_v
                    carry = d_v * (1.0 - O[t]) if reset == "hard" else d_v
                    g_v = z[t] * g_o_t + carry * g_v  # eq. 7, line 1
                    g_c = g_v + d_c * g_c  # eq. 7, line 2 (corrected index, see module doc)
                G_c[t] = g_c
            flat_gc = G_c.reshape(-1, G_c.shape[-1])
            grads[2 * k] = flat_gc.t() @ inputs[k].reshape(flat_gc.shape[0], -1)  # eq. 9
            grads[2 * k + 1] = flat_gc.sum(0)  # eq. 9
            if k > 0 or ctx.needs_input_grad[0]:
                g_prev = (flat_gc @ W).view(T, V.shape[1], -1)  # eq. 7, line 3
                if k > 0:
                    extra = grad_spikes[k - 1]
                    g_o = g_prev if extra is None else g_prev + extra
                else:
                    g_x = g_prev
        return (g_x, None, *grads)


def spiking_mlp(x: torch.Tensor, weights, biases, d_c: float, d_v: float, v_th: float,
                window: float, reset: str = "hard", detach_reset: bool = True):
    """Run the fused spiking MLP; returns the spike trains of every layer (each (T, B, N_k))."""
    params = [p for pair in zip(weights, biases) for p in pair]
    options = (d_c, d_v, v_th, window, reset, detach_reset)
    return SpikingMLPFunction.apply(x, options, *params)
