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

    ``apply(x, stim, options, W_1, b_1, ..., W_K, b_K)`` with input spikes ``x`` of shape
    (T, B, N_0) and ``options = (d_c, d_v, v_th, window, reset, detach_reset)``. Returns a tuple
    of the spike trains of every layer, each (T, B, N_k); the last one feeds the decoder.

    ``stim`` (B, N_0) or None: the encoder's stimulation A when ``x`` are its spikes. Then the
    straight-through gradient of supplementary Sec. 1, ``dL/dA = sum_t dL/do_t^(0)``, is formed
    inside: ``sum_t W^T g_c_t = W^T (sum_t g_c_t)``, one product instead of T.

    Implementation notes. The backward folds every case into one recursion per layer,
    ``g_v_t = A_t + M_t * g_v_{t+1}`` with ``A = z(v) * g_o`` and
    ``M = d_v (1 - o)`` (hard reset, detached) or ``d_v`` (soft, detached), minus
    ``d_v * z(v) * R`` with ``R = v`` (hard) or ``V_th`` (soft) when the reset is differentiated.
    Both A and M are whole-tensor operations; the time loop is one fused op per step.
    """

    @staticmethod
    def forward(ctx, x, stim, options, *params):
        d_c, d_v, v_th, _window, reset, _detach = options
        T, B = x.shape[0], x.shape[1]
        inputs, volts = [x], []
        o_in = x
        for k in range(len(params) // 2):
            W, b = params[2 * k], params[2 * k + 1]
            # Input current W o_t + b for every timestep in one matrix product.
            drive = torch.addmm(b, o_in.reshape(T * B, -1), W.t()).view(T, B, -1)
            C, V, O = torch.empty_like(drive), torch.empty_like(drive), torch.empty_like(drive)
            keep = torch.empty_like(drive[0])
            d, c, v, o = drive.unbind(0), C.unbind(0), V.unbind(0), O.unbind(0)  # views, made once
            c[0].copy_(d[0])  # all state starts at zero: c_1 = v_1 = W o_1 + b
            v[0].copy_(d[0])
            torch.gt(v[0], v_th, out=o[0])
            # Float masks throughout: on the CPU, bool kernels (where, masked_fill) are ~20x slower.
            for t in range(1, T):
                torch.add(d[t], c[t - 1], alpha=d_c, out=c[t])  # c_t = d_c c_{t-1} + W o_t + b
                if reset == "hard":  # v_t = d_v v_{t-1} (1 - o_{t-1}) + c_t
                    torch.le(v[t - 1], v_th, out=keep)  # 1 - o_{t-1}
                    torch.addcmul(c[t], v[t - 1], keep, value=d_v, out=v[t])
                else:  # v_t = d_v (v_{t-1} - V_th o_{t-1}) + c_t
                    torch.add(v[t - 1], o[t - 1], alpha=-v_th, out=keep)
                    torch.add(c[t], keep, alpha=d_v, out=v[t])
                torch.gt(v[t], v_th, out=o[t])  # o_t = 1[v_t > V_th]
            volts.append(V)
            inputs.append(O)
            o_in = O
        ctx.options = options
        ctx.n_layers = len(volts)
        ctx.save_for_backward(*inputs, *volts, *params)
        return tuple(inputs[1:])

    @staticmethod
    def backward(ctx, *grad_spikes):
        d_c, d_v, v_th, window, reset, detach_reset = ctx.options
        K = ctx.n_layers
        saved = ctx.saved_tensors
        inputs, volts, params = saved[:K + 1], saved[K + 1:2 * K + 1], saved[2 * K + 1:]
        grads = [None] * len(params)
        g_o = grad_spikes[K - 1]
        g_o = torch.zeros_like(volts[K - 1]) if g_o is None else g_o
        g_x = g_stim = None
        for k in reversed(range(K)):
            V, O, W = volts[k], inputs[k + 1], params[2 * k]
            T, B = V.shape[0], V.shape[1]
            z = torch.lt((V - v_th).abs_(), window, out=torch.empty_like(V))  # z(v_t), eq. 4
            A = z * g_o
            if reset == "hard":
                M = torch.sub(1.0, O).mul_(d_v)  # d_v (1 - o_t)
                if not detach_reset:
                    M.sub_(z * V, alpha=d_v)  # o_t also enters v_{t+1} through the reset
            else:
                M = torch.full_like(V, d_v)
                if not detach_reset:
                    M.sub_(z, alpha=d_v * v_th)
            G_v, G_c = torch.empty_like(V), torch.empty_like(V)
            a, m, gv, gc = A.unbind(0), M.unbind(0), G_v.unbind(0), G_c.unbind(0)
            gv[T - 1].copy_(a[T - 1])  # t = T: no gradient from the future
            gc[T - 1].copy_(a[T - 1])
            for t in range(T - 2, -1, -1):
                torch.addcmul(a[t], m[t], gv[t + 1], out=gv[t])  # eq. 7, line 1
                torch.add(gv[t], gc[t + 1], alpha=d_c, out=gc[t])  # eq. 7, line 2 (corrected)
            flat_gc = G_c.view(T * B, -1)
            grads[2 * k] = flat_gc.t() @ inputs[k].reshape(T * B, -1)  # eq. 9
            grads[2 * k + 1] = flat_gc.sum(0)  # eq. 9
            if k > 0 or ctx.needs_input_grad[0]:
                g_prev = (flat_gc @ W).view(T, B, -1)  # eq. 7, line 3
                if k > 0:
                    extra = grad_spikes[k - 1]
                    g_o = g_prev if extra is None else g_prev.add_(extra)
                else:
                    g_x = g_prev
            elif ctx.needs_input_grad[1]:  # straight-through to the encoder's stimulation A
                g_stim = G_c.sum(0) @ W
        return (g_x, g_stim, None, *grads)


def spiking_mlp(x: torch.Tensor, weights, biases, d_c: float, d_v: float, v_th: float,
                window: float, reset: str = "hard", detach_reset: bool = True, stim=None):
    """Run the fused spiking MLP; returns the spike trains of every layer (each (T, B, N_k)).

    Pass the encoder's stimulation as ``stim`` to get the straight-through gradient into it."""
    params = [p for pair in zip(weights, biases) for p in pair]
    options = (d_c, d_v, v_th, window, reset, detach_reset)
    return SpikingMLPFunction.apply(x, stim, options, *params)
