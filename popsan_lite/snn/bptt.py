"""Hand-derived backpropagation through time for a stack of LIF layers (supplementary eqs. 8-10).

One ``torch.autograd.Function`` runs the whole spiking MLP over all T timesteps and gives its
backward in closed form. Because spikes reach the next layer in the same timestep (no delay),
layer k at step t needs only layer k-1 at step t, so the forward can run *layer-major*: one
matrix product ``W o^(k-1)`` for all T timesteps at once, then a short elementwise loop over t.
The backward is layer-major too. This is the fast path; ``snn.neurons.LIFLayer`` stepped by
autograd is the reference path, and the two agree (``tests/test_bptt.py``).

Derivation (layer k, timestep t; ``g_x`` means dL/dx, summed over every path):

    v_{t+1} = d_v v_t (1 - o_t) + c_{t+1},   c_{t+1} = d_c c_t + W o_{t+1}^(k-1) + b,   o_t = H(v_t - V_th)

    g_o_t  = (from layer k+1, or the decoder: supp. eq. 8)  [- d_v v_t g_v_{t+1}   if the reset is differentiated]
    g_v_t  = z(v_t) g_o_t + d_v (1 - o_t) g_v_{t+1}          (the BPTT recursion, supp. eq. 9, line 1)
    g_c_t  = g_v_t + d_c g_c_{t+1}                           (supp. eq. 9, line 2, corrected)
    g_o_t^(k-1) = W^T g_c_t                                  (supp. eq. 9, line 3)
    g_W = sum_t g_c_t o_t^(k-1)^T,   g_b = sum_t g_c_t       (weight and bias gradients, supp. eq. 10)

with the terms from t+1 absent at t = T; z is the rectangular pseudo-gradient (supp. eq. 7).
Misprint in the paper (notebooks/reference/deviations.md): the BPTT recursion, supplementary eq. 9, prints
``g_c_t = g_v_{t+1} + d_c g_c_{t+1}``; Algorithm 1 puts c_t into v_t (not v_{t+1}), so the first
term must be ``g_v_t``. Autograd agrees with the corrected form (notebook 02 shows the check).

Soft reset ``v_{t+1} = d_v (v_t - V_th o_t) + c_{t+1}`` changes two terms: the carry is
``d_v g_v_{t+1}`` and the differentiated reset adds ``- d_v V_th g_v_{t+1}`` to ``g_o_t``.
"""
from __future__ import annotations

import torch

from .neurons import D_C, D_V, V_TH, WINDOW, pseudo_gradient


class SpikingMLPFunction(torch.autograd.Function):
    """Forward of all LIF layers over all timesteps, with the closed-form BPTT as backward.

    ``apply(x, stim, options, W_1, b_1, ..., W_K, b_K)`` with input spikes ``x`` of shape
    (T, B, N_0) and ``options = (d_c, d_v, v_th, window, reset, detach_reset)``. Returns a tuple
    of the spike trains of every layer, each (T, B, N_k); the last one feeds the decoder.

    ``stim`` (B, N_0) or None: the encoder's stimulation A when ``x`` are its spikes. Then the
    straight-through gradient of supplementary Sec. 1 (eq. 11; ``coding.StraightThrough`` is the
    unfused form), ``dL/dA = sum_t dL/do_t^(0)``, is formed inside: ``sum_t W^T g_c_t = W^T (sum_t g_c_t)``, one product instead of T.

    Implementation notes. The backward folds every case into one recursion per layer,
    ``g_v_t = z(v_t) g_o_t + M_t g_v_{t+1}`` with ``M = d_v (1 - o)`` (hard reset, detached) or
    ``d_v`` (soft, detached), minus ``d_v z(v) R`` with ``R = v`` (hard) or ``V_th`` (soft) when
    the reset is differentiated. Forward and backward work on one timestep's (B, N) slice at a
    time, so that the elementwise work stays in cache; only the matrix products see all T.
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
            V, O = torch.empty_like(drive), torch.empty_like(drive)
            c = drive[0].clone()  # all state starts at zero: c_1 = v_1 = W o_1 + b
            keep = torch.empty_like(c)
            d, v, o = drive.unbind(0), V.unbind(0), O.unbind(0)  # views, made once
            v[0].copy_(c)
            torch.gt(v[0], v_th, out=o[0])
            # Float masks throughout: on the CPU, bool kernels (where, masked_fill) are ~20x slower.
            for t in range(1, T):
                torch.add(d[t], c, alpha=d_c, out=c)  # c_t = d_c c_{t-1} + W o_t + b
                if reset == "hard":  # v_t = d_v v_{t-1} (1 - o_{t-1}) + c_t
                    torch.le(v[t - 1], v_th, out=keep)  # 1 - o_{t-1}
                    torch.addcmul(c, v[t - 1], keep, value=d_v, out=v[t])
                else:  # v_t = d_v (v_{t-1} - V_th o_{t-1}) + c_t
                    torch.add(v[t - 1], o[t - 1], alpha=-v_th, out=keep)
                    torch.add(c, keep, alpha=d_v, out=v[t])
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
            # One timestep at a time on (B, N) slices that stay in cache: whole (T, B, N)
            # temporaries made this backward memory-bound on a small machine.
            G_c = torch.empty_like(V)
            v, o, go, gc = V.unbind(0), O.unbind(0), g_o.unbind(0), G_c.unbind(0)
            z, m, tmp = torch.empty_like(v[0]), torch.empty_like(v[0]), torch.empty_like(v[0])
            g_v, g_v_next = torch.empty_like(v[0]), torch.empty_like(v[0])
            for t in range(T - 1, -1, -1):
                torch.sub(v[t], v_th, out=tmp)
                torch.lt(tmp.abs_(), window, out=z)  # z(v_t), supp. eq. 7
                torch.mul(z, go[t], out=g_v)
                if t == T - 1:  # t = T: no gradient from the future
                    gc[t].copy_(g_v)
                else:
                    # g_v_t = z g_o_t + M_t g_v_{t+1}, M_t = d_v (1 - o_t) for the hard reset (d_v for
                    # soft), minus d_v z R (R = v_t, or V_th) when the reset is differentiated
                    if reset == "hard":
                        torch.mul(o[t], -d_v, out=m).add_(d_v)
                        if not detach_reset:
                            m.addcmul_(z, v[t], value=-d_v)
                    else:
                        m.fill_(d_v)
                        if not detach_reset:
                            m.add_(z, alpha=-d_v * v_th)
                    g_v.addcmul_(m, g_v_next)  # supp. eq. 9, line 1
                    torch.add(g_v, gc[t + 1], alpha=d_c, out=gc[t])  # supp. eq. 9, line 2 (corrected)
                g_v, g_v_next = g_v_next, g_v
            flat_gc = G_c.view(T * B, -1)
            grads[2 * k] = flat_gc.t() @ inputs[k].reshape(T * B, -1)  # supp. eq. 10
            grads[2 * k + 1] = flat_gc.sum(0)  # supp. eq. 10
            if k > 0:
                g_prev = (flat_gc @ W).view(T, B, -1)  # supp. eq. 9, line 3
                extra = grad_spikes[k - 1]
                g_o = g_prev if extra is None else g_prev.add_(extra)
                continue
            # Layer 1: the gradient into the input spikes, and (straight-through, supp. eq. 11)
            # into the stimulation A; each only where asked for, both when both are.
            if ctx.needs_input_grad[0]:
                g_x = (flat_gc @ W).view(T, B, -1)  # supp. eq. 9, line 3
            if ctx.needs_input_grad[1]:  # dL/dA = sum_t W^T g_c_t = W^T sum_t g_c_t
                g_stim = G_c.sum(0) @ W
        return (g_x, g_stim, None, *grads)


def bptt_step(g_o: torch.Tensor, v: torch.Tensor, o: torch.Tensor, g_v_next: torch.Tensor, g_c_next: torch.Tensor,
              d_c: float = D_C, d_v: float = D_V, v_th: float = V_TH, window: float = WINDOW):
    """One step of the recursion above, readable, for the hard reset detached (the supplementary's
    equations): ``g_v_t = z(v_t) g_o_t + d_v (1 - o_t) g_v_(t+1)``, ``g_c_t = g_v_t + d_c g_c_(t+1)``
    (zeros for the next step's gradients at t = T). ``SpikingMLPFunction.backward`` computes the same in
    place for every reset option; notebook 02 checks this form against autograd (its exercise 2)."""
    g_v = pseudo_gradient(v, v_th, window) * g_o + d_v * (1 - o) * g_v_next
    return g_v, g_v + d_c * g_c_next


def spiking_mlp(x: torch.Tensor, weights, biases, d_c: float, d_v: float, v_th: float,
                window: float, reset: str = "hard", detach_reset: bool = True, stim=None):
    """Run the fused spiking MLP; returns the spike trains of every layer (each (T, B, N_k)).

    Pass the encoder's stimulation as ``stim`` to get the straight-through gradient into it."""
    params = [p for pair in zip(weights, biases) for p in pair]
    options = (d_c, d_v, v_th, window, reset, detach_reset)
    return SpikingMLPFunction.apply(x, stim, options, *params)
