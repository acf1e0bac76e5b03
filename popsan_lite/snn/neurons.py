"""Current-based LIF neurons and the rectangular pseudo-gradient.

This is the *reference* (teaching) path: one layer, one timestep at a time, differentiated by
autograd. The fused, hand-derived backward over all timesteps lives in ``snn/bptt.py``; both share
the constants below and give identical spikes and gradients (``tests/test_bptt.py``).

Paper Algorithm 1, lines 9-11, for layer k at timestep t::

    c_t = d_c * c_{t-1} + W o_t^(k-1) + b
    v_t = d_v * v_{t-1} * (1 - o_{t-1}) + c_t          (hard reset through the previous spike)
    o_t = 1[v_t > V_th]                                 (strict threshold)

Soft reset (used by DNN-to-SNN conversion, supplementary Sec. 3) subtracts the threshold
instead of zeroing: ``v_t = d_v * (v_{t-1} - V_th * o_{t-1}) + c_t``.
"""
from __future__ import annotations

import torch
from torch import nn

D_C = 0.5  # current decay d_c (the authors' reference code; the paper gives no value)
D_V = 0.75  # voltage decay d_v
V_TH = 0.5  # firing threshold V_th
WINDOW = 0.5  # pseudo-gradient window a (the rectangular pseudo-gradient, supplementary eq. 7)
RESETS = ("hard", "soft")  # the one list of reset rules


def pseudo_gradient(v: torch.Tensor, v_th: float = V_TH, window: float = WINDOW) -> torch.Tensor:
    """The rectangular pseudo-gradient of supplementary eq. 7, z(v) = 1 if |v - V_th| < a else 0, as
    ``v``'s float type (notebook 02's exercise 1)."""
    return ((v - v_th).abs() < window).to(v.dtype)


class SpikeFunction(torch.autograd.Function):
    """Heaviside spike with the rectangular pseudo-gradient z(v) (supplementary eq. 7).

    forward:  o = 1[v > v_th]
    backward: do/dv := z(v) = 1 if |v - v_th| < a else 0
    """

    @staticmethod
    def forward(ctx, v, v_th: float, window: float):
        ctx.save_for_backward(v)
        ctx.v_th, ctx.window = v_th, window
        return (v > v_th).to(v.dtype)

    @staticmethod
    def backward(ctx, grad_out):
        (v,) = ctx.saved_tensors
        return grad_out * pseudo_gradient(v, ctx.v_th, ctx.window).to(grad_out.dtype), None, None


def spike(v: torch.Tensor, v_th: float = V_TH, window: float = WINDOW) -> torch.Tensor:
    """Spikes of voltages ``v`` with the rectangular pseudo-gradient of half-width ``window``."""
    return SpikeFunction.apply(v, v_th, window)


def check_hard_reset(reset: str, who: str) -> None:
    """Raise a ValueError if ``reset`` is not PopSAN's hard reset (``who`` implements no other)."""
    if reset != "hard":
        raise ValueError(f"{who} implements PopSAN's hard reset only, got reset={reset!r}")


def check_lif_options(d_c: float, d_v: float, v_th: float, window: float, reset: str) -> None:
    """Raise a clear ValueError for an invalid neuron option."""
    if reset not in RESETS:
        raise ValueError(f"reset must be one of {RESETS}, got {reset!r}")
    for name, value in (("d_c", d_c), ("d_v", d_v)):
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"{name} is a decay factor and must lie in [0, 1], got {value}")
    if window <= 0:
        raise ValueError(f"the pseudo-gradient window must be positive, got {window}")
    if v_th <= 0:
        raise ValueError(f"the threshold v_th must be positive, got {v_th}")


class LIFLayer(nn.Module):
    """A fully connected layer of current-based LIF neurons, stepped one timestep per call.

    ``forward(x_t, state) -> (o_t, state)`` implements Algorithm 1 lines 9-11 for one t.
    ``detach_reset=True`` (the default) treats the reset factor ``(1 - o_{t-1})`` as a constant,
    as the BPTT equations do (supplementary eqs. 8-10); ``False`` lets autograd differentiate through it, as the
    authors' reference code does.
    """

    def __init__(self, in_features: int, out_features: int, d_c: float = D_C, d_v: float = D_V,
                 v_th: float = V_TH, window: float = WINDOW, reset: str = "hard",
                 detach_reset: bool = True):
        super().__init__()
        check_lif_options(d_c, d_v, v_th, window, reset)
        self.fc = nn.Linear(in_features, out_features)
        self.d_c, self.d_v, self.v_th, self.window = d_c, d_v, v_th, window
        self.reset, self.detach_reset = reset, detach_reset

    def init_state(self, batch: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Zero current, voltage and previous spikes (state starts at zero every forward call)."""
        w = self.fc.weight
        z = torch.zeros(batch, self.fc.out_features, dtype=w.dtype, device=w.device)
        return z, z, z

    def synaptic_input(self, x_t: torch.Tensor, o_prev: torch.Tensor) -> torch.Tensor:
        """W o_t^(k-1) + b: what the layer's current receives at this step (ILC-SAN adds its own previous
        spikes, ``snn/ilcsan.py``)."""
        return self.fc(x_t)

    def forward(self, x_t: torch.Tensor, state):
        c, v, o = state
        o_prev = o.detach() if self.detach_reset else o
        c = self.d_c * c + self.synaptic_input(x_t, o)
        if self.reset == "hard":
            v = self.d_v * v * (1.0 - o_prev) + c
        else:
            v = self.d_v * (v - self.v_th * o_prev) + c
        o = spike(v, self.v_th, self.window)
        return o, (c, v, o)


def lif_step(c: torch.Tensor, v: torch.Tensor, o_prev: torch.Tensor, inp: torch.Tensor, d_c: float = D_C,
             d_v: float = D_V, v_th: float = V_TH, reset: str = "hard"):
    """One step of Algorithm 1, lines 9-11, without gradients: ``c_t = d_c c_(t-1) + inp``, then
    ``v_t = d_v v_(t-1) (1 - o_(t-1)) + c_t`` (hard reset; soft: ``d_v (v_(t-1) - V_th o_(t-1)) + c_t``),
    then ``o_t = 1[v_t > V_th]``. Returns ``(c, v, o)``: notebook 01's exercise 1."""
    c = d_c * c + inp
    v = d_v * v * (1 - o_prev) + c if reset == "hard" else d_v * (v - v_th * o_prev) + c
    return c, v, (v > v_th).to(v.dtype)


def simulate_lif(current: torch.Tensor, d_c: float = D_C, d_v: float = D_V, v_th: float = V_TH,
                 reset: str = "hard", step=None):
    """Drive one population of LIF neurons with an input current sequence ``current`` (T, ...).

    ``current[t]`` plays the role of ``W o_t + b`` in Algorithm 1. Returns the traces
    ``(c, v, o)``, each shaped like ``current``: what notebook 01 plots. No gradients. ``step``,
    a function ``(c, v, o_prev, inp) -> (c, v, o)``, replaces ``lif_step`` (notebook 01 passes the
    student's own; it has PopSAN's constants and hard reset written into it).
    """
    check_lif_options(d_c, d_v, v_th, WINDOW, reset)
    if step is None:
        step = lambda c, v, o, inp: lif_step(c, v, o, inp, d_c, d_v, v_th, reset)
    cs, vs, os_ = [], [], []
    c = v = o = torch.zeros_like(current[0])
    for inp in current:
        c, v, o = step(c, v, o, inp)
        cs.append(c), vs.append(v), os_.append(o)
    return torch.stack(cs), torch.stack(vs), torch.stack(os_)
