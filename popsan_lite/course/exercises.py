"""Checkers for the notebooks' coding exercises.

Each ``check_*`` runs a student's function on hidden cases against the library's own
implementation and either prints one line of praise or raises ``ExerciseError`` with one
sentence saying what is wrong. A starter that still raises ``NotImplementedError`` is reported
as not done yet. The solutions live apart, in ``notebooks/solutions/`` (``solution(name)`` loads
one; the notebooks' smoke runs use them, so CI checks every exercise end to end).
"""
from __future__ import annotations

import importlib.util

import numpy as np
import torch

from ..neuromorphic.loihi import integer_decay as reference_integer_decay
from ..neuromorphic.loihi import map_layer
from ..rl.ppo import gae as reference_gae
from ..snn.coding import EPS, PopulationDecoder, deterministic_spikes
from ..snn.neurons import D_C, D_V, V_TH, WINDOW, simulate_lif
from ..snn.ratesan import RateSAN
from .paths import SOLUTIONS


class ExerciseError(AssertionError):
    """What is wrong with an exercise, in one sentence."""


def solution(name: str):
    """The reference solution ``name`` (``"01.lif_step"``: the function ``lif_step`` of
    ``notebooks/solutions/nb01.py``)."""
    module, func = name.split(".")
    path = SOLUTIONS / f"nb{module}.py"
    spec = importlib.util.spec_from_file_location(f"popsan_solutions_nb{module}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return getattr(mod, func)


def _call(fn, *args, what: str, returns: str | None = None):
    """Call the student's ``fn``; ``returns`` names the tuple it must give back, e.g. ``"(c, v, o)"``."""
    try:
        got = fn(*args)
    except NotImplementedError:
        raise ExerciseError(f"{what} is not done yet: replace the `raise NotImplementedError` with your code") from None
    except Exception as exc:  # the student's code crashed: say where, in one sentence
        raise ExerciseError(f"{what} raised {type(exc).__name__}: {exc}") from None
    if returns is not None and (not isinstance(got, tuple) or len(got) != returns.count(",") + 1):
        raise ExerciseError(f"{what} must return the tuple {returns}, got {type(got).__name__}")
    return got


def _close(got, want, atol=1e-6) -> bool:
    try:
        return torch.allclose(torch.as_tensor(got, dtype=torch.float64), torch.as_tensor(want, dtype=torch.float64), atol=atol)
    except (TypeError, RuntimeError, ValueError):
        return False


def _shape(got) -> tuple | None:
    """The shape of what the student returned, or None where it is not array-like."""
    try:
        return tuple(torch.as_tensor(got).shape)
    except (TypeError, RuntimeError, ValueError):
        return None


def _ok(what: str) -> None:
    print(f"{what}: correct on every hidden case.")


# -- notebook 01 ---------------------------------------------------------------------------------
def check_lif_step(fn) -> None:
    """``fn(c, v, o_prev, inp) -> (c, v, o)``: one step of Algorithm 1 lines 9-11 with hard reset."""
    what = "lif_step"
    rng = np.random.default_rng(1)
    for case in range(40):
        c, v = torch.tensor(rng.normal(0.3, 0.4, 6)), torch.tensor(rng.normal(0.3, 0.5, 6))
        o_prev = torch.tensor((rng.random(6) < 0.5).astype(float))
        inp = torch.tensor(rng.normal(0.2, 0.3, 6))
        if case == 0:  # the boundary: exactly at threshold does not fire
            c, v, o_prev, inp = torch.zeros(6), torch.zeros(6), torch.zeros(6), torch.full((6,), V_TH)
        want_c = D_C * c + inp
        want_v = D_V * v * (1 - o_prev) + want_c
        want_o = (want_v > V_TH).double()
        gc, gv, go = _call(fn, c.clone(), v.clone(), o_prev.clone(), inp.clone(), what=what, returns="(c, v, o)")
        if not _close(gc, want_c):
            raise ExerciseError(f"{what}: the current is wrong; c_t = d_c c_(t-1) + input, with d_c = {D_C}")
        if not _close(gv, D_V * v + want_c) and not _close(gv, want_v):
            raise ExerciseError(f"{what}: the voltage is wrong; v_t = d_v v_(t-1) (1 - o_(t-1)) + c_t, with d_v = {D_V}")
        if not _close(gv, want_v):
            raise ExerciseError(f"{what}: the voltage ignores the reset; multiply the decayed voltage by (1 - o_(t-1))")
        if not _close(go, want_o):
            raise ExerciseError(f"{what}: the spikes are wrong; o_t = 1 exactly when v_t > V_th = {V_TH} (strictly)")
    _ok(what)


def check_firing_count(fn) -> None:
    """``fn(current, T) -> int``: spikes of one hard-reset LIF neuron driven by a constant current."""
    what = "firing_count"
    for current in np.linspace(0.0, 1.2, 49):
        for T in (1, 5, 15):
            want = int(simulate_lif(torch.full((T, 1), float(current), dtype=torch.float64))[2].sum())
            got = _call(fn, float(current), T, what=what)
            if got != want:
                raise ExerciseError(f"{what}({current:.3f}, T={T}) returned {got}, but the neuron spikes {want} times")
    _ok(what)


# -- notebook 02 ---------------------------------------------------------------------------------
def check_pseudo_gradient(fn) -> None:
    """``fn(v) -> z(v)``: the rectangular pseudo-gradient (supplementary eq. 7), V_th = a = 0.5."""
    what = "pseudo_gradient"
    v = torch.tensor([-1.0, -0.01, 0.0, 1e-6, 0.25, 0.5, 0.75, 0.999999, 1.0, 1.5], dtype=torch.float64)
    want = ((v - V_TH).abs() < WINDOW).double()
    got = _call(fn, v.clone(), what=what)
    if not _close(got, want):
        edges = _close(torch.as_tensor(got, dtype=torch.float64)[[2, 8]], torch.ones(2))
        raise ExerciseError(f"{what}: the window is open, |v - V_th| < a: z must be 0 at v = 0 and v = 1"
                            if edges else f"{what}: z(v) must be 1 inside |v - V_th| < a = {WINDOW} and 0 outside")
    _ok(what)


def check_bptt_step(fn) -> None:
    """``fn(g_o, v, o, g_v_next, g_c_next) -> (g_v, g_c)``: one step of the BPTT recursion
    (supplementary eq. 9, corrected), reset detached."""
    what = "bptt_step"
    rng = np.random.default_rng(2)
    for _ in range(30):
        g_o, g_v_next, g_c_next = (torch.tensor(rng.normal(size=5)) for _ in range(3))
        v = torch.tensor(rng.normal(0.5, 0.5, 5))
        o = (v > V_TH).double()
        z = ((v - V_TH).abs() < WINDOW).double()
        want_gv = z * g_o + D_V * (1 - o) * g_v_next
        want_gc = want_gv + D_C * g_c_next
        gv, gc = _call(fn, g_o, v, o, g_v_next, g_c_next, what=what, returns="(g_v, g_c)")
        if not _close(gv, want_gv):
            raise ExerciseError(f"{what}: g_v is wrong; g_v_t = z(v_t) g_o_t + d_v (1 - o_t) g_v_(t+1)")
        if _close(gc, g_v_next + D_C * g_c_next) and not _close(gc, want_gc):
            raise ExerciseError(f"{what}: that is the printed eq. 9; c_t enters v_t, so g_c_t = g_v_t + d_c g_c_(t+1)")
        if not _close(gc, want_gc):
            raise ExerciseError(f"{what}: g_c is wrong; g_c_t = g_v_t + d_c g_c_(t+1)")
    _ok(what)


# -- notebook 03 ---------------------------------------------------------------------------------
def check_gaussian_field(fn) -> None:
    """``fn(s, mu, sigma) -> A``: paper eq. 1, broadcasting s (B, N, 1) against mu, sigma (N, P)."""
    what = "gaussian_field"
    g = torch.Generator().manual_seed(3)
    s = torch.randn(7, 4, 1, generator=g, dtype=torch.float64)
    mu = torch.randn(4, 5, generator=g, dtype=torch.float64)
    sigma = torch.rand(4, 5, generator=g, dtype=torch.float64) + 0.2
    want = torch.exp(-0.5 * ((s - mu) / sigma) ** 2)
    got = _call(fn, s, mu, sigma, what=what)
    if _shape(got) != (7, 4, 5):
        raise ExerciseError(f"{what} must return shape (batch, obs_dim, pop) = (7, 4, 5), got {_shape(got)}")
    if _close(got, torch.exp(-((s - mu) / sigma) ** 2)):
        raise ExerciseError(f"{what}: missing the factor 1/2 in the exponent of eq. 1")
    if not _close(got, want):
        raise ExerciseError(f"{what}: A = exp(-1/2 ((s - mu) / sigma)^2), the Gaussian of paper eq. 1")
    _ok(what)


def check_deterministic_encoder(fn) -> None:
    """``fn(A, T) -> spikes (T, *A.shape)``: the one-step soft-reset IF encoder of paper eq. 2."""
    what = "deterministic_encoder"
    A = torch.tensor([0.0, 0.2, 0.4, 0.5, 0.999, 1.0, 0.7], dtype=torch.float64)
    for T in (1, 5, 12):
        want = deterministic_spikes(A, T)
        got = _call(fn, A.clone(), T, what=what)
        if _shape(got) != (T, A.numel()):
            raise ExerciseError(f"{what} must return shape (T, ...) = ({T}, {A.numel()})")
        if not _close(got, want):
            hard = torch.zeros_like(A)
            out = []
            for _ in range(T):  # the usual mistake: a hard reset instead of subtracting 1 - eps
                hard = hard + A
                fire = (hard > 1 - EPS).double()
                out.append(fire)
                hard = hard * (1 - fire)
            if _close(got, torch.stack(out)):
                raise ExerciseError(f"{what}: after a spike subtract 1 - eps (soft reset), do not zero v")
            raise ExerciseError(f"{what}: v += A; spike when v > 1 - eps (eps = {EPS}); then v -= 1 - eps for the spikers")
    _ok(what)


# -- notebook 04 ---------------------------------------------------------------------------------
def check_td3_target(fn) -> None:
    """``fn(r, d, q1_targ, q2_targ, gamma) -> y``: TD3's target from the twin target critics'
    values at (s', a'(s'))."""
    what = "td3_target"
    r, d = torch.tensor([1.0, -1.0, 0.5]), torch.tensor([0.0, 1.0, 0.0])
    q1, q2 = torch.tensor([2.5, 3.8, -1.0]), torch.tensor([2.0, 1.4, 4.0])
    got = _call(fn, r, d, q1, q2, 0.99, what=what)
    if _close(got, r + 0.99 * (1 - d) * torch.maximum(q1, q2)):
        raise ExerciseError(f"{what}: use the min of the two target critics (clipped double-Q), not the max")
    if _close(got, r + 0.99 * torch.minimum(q1, q2)):
        raise ExerciseError(f"{what}: a terminal transition (d = 1) must not bootstrap: multiply by (1 - d)")
    if not _close(got, r + 0.99 * (1 - d) * torch.minimum(q1, q2)):
        raise ExerciseError(f"{what}: y = r + gamma (1 - d) min(Q_targ,1, Q_targ,2)")
    _ok(what)


def check_target_action(fn) -> None:
    """``fn(mu_targ, noise, sigma, c, limit) -> a'``: TD3's smoothed target action, where ``noise``
    is a standard normal draw."""
    what = "target_action"
    mu = torch.tensor([0.0, 0.9, -0.95, 0.3])
    noise = torch.tensor([3.0, 1.0, -1.0, -0.5])
    want = (mu + (0.2 * noise).clamp(-0.5, 0.5)).clamp(-1.0, 1.0)
    got = _call(fn, mu, noise, 0.2, 0.5, 1.0, what=what)
    if _close(got, (mu + 0.2 * noise).clamp(-1.0, 1.0)) and not _close(got, want):
        raise ExerciseError(f"{what}: clip the noise itself to [-c, c] before adding it")
    if _close(got, mu + (0.2 * noise).clamp(-0.5, 0.5)) and not _close(got, want):
        raise ExerciseError(f"{what}: clip the target action to the action bounds [-limit, limit]")
    if not _close(got, want):
        raise ExerciseError(f"{what}: a' = clip(mu_targ + clip(sigma * noise, -c, c), -limit, limit)")
    _ok(what)


# -- notebook 05 ---------------------------------------------------------------------------------
def check_squashed_log_prob(fn) -> None:
    """``fn(u, mu, log_std) -> log pi``: the log-density of a = tanh(u), u ~ N(mu, exp(log_std)),
    summed over the last dimension."""
    what = "squashed_log_prob"
    g = torch.Generator().manual_seed(5)
    mu, log_std = torch.randn(6, 3, generator=g, dtype=torch.float64), torch.randn(6, 3, generator=g, dtype=torch.float64) * 0.3
    u = mu + log_std.exp() * torch.randn(6, 3, generator=g, dtype=torch.float64)
    gauss = torch.distributions.Normal(mu, log_std.exp()).log_prob(u)
    want = (gauss - torch.log(1 - torch.tanh(u) ** 2)).sum(-1)
    got = _call(fn, u, mu, log_std, what=what)
    if _close(got, gauss.sum(-1)):
        raise ExerciseError(f"{what}: add the change of variables: subtract sum_j log(1 - tanh(u_j)^2)")
    if _shape(got) != (6,):
        raise ExerciseError(f"{what} must sum over the action dimension: shape (batch,) = (6,)")
    if not _close(got, want):
        raise ExerciseError(f"{what}: log N(u; mu, sigma) - sum_j log(1 - tanh(u_j)^2), summed over actions")
    _ok(what)


def check_soft_q_target(fn) -> None:
    """``fn(r, d, q1_targ, q2_targ, logp_next, alpha, gamma) -> y``: SAC's soft target
    y = r + gamma (1 - d) (min(Q1', Q2') - alpha log pi(a'|s')) (``rl/sac.py``, compute_target)."""
    what = "soft_q_target"
    g = torch.Generator().manual_seed(15)
    r, q1, q2, logp = (torch.randn(8, generator=g, dtype=torch.float64) for _ in range(4))
    d = torch.tensor([0, 0, 1, 0, 0, 1, 0, 0], dtype=torch.float64)
    alpha, gamma = 0.2, 0.99
    want = r + gamma * (1 - d) * (torch.minimum(q1, q2) - alpha * logp)
    got = _call(fn, r.clone(), d.clone(), q1.clone(), q2.clone(), logp.clone(), alpha, gamma, what=what)
    if _close(got, r + gamma * (1 - d) * torch.minimum(q1, q2)):
        raise ExerciseError(f"{what}: that is TD3's target; the soft target also subtracts alpha log pi(a'|s')")
    if _close(got, r + gamma * (1 - d) * (torch.minimum(q1, q2) + alpha * logp)):
        raise ExerciseError(f"{what}: the entropy bonus is -alpha log pi(a'|s'): subtract it, do not add it")
    if _close(got, r + gamma * (1 - d) * (torch.maximum(q1, q2) - alpha * logp)):
        raise ExerciseError(f"{what}: use the min of the two target critics, as TD3 does")
    if not _close(got, want):
        raise ExerciseError(f"{what}: y = r + gamma (1 - d) (min(Q1', Q2') - alpha log pi(a'|s'))")
    _ok(what)


# -- notebook 06 ---------------------------------------------------------------------------------
def check_gae(fn) -> None:
    """``fn(rew, val, next_val, ended, gamma, lam) -> advantages`` over (steps, envs), where
    ``next_val`` is V(s_(t+1)) (V of the final observation when truncated, 0 when terminal)."""
    what = "gae"
    g = torch.Generator().manual_seed(6)
    rew, val = torch.randn(9, 3, generator=g), torch.randn(9, 3, generator=g)
    next_val = torch.randn(9, 3, generator=g)
    ended = torch.zeros(9, 3)
    ended[3, 0] = ended[6, 1] = ended[8, 2] = 1.0
    next_val[3, 0] = 0.0  # a terminal step; (6, 1) is a truncation that bootstraps from next_val
    want, _ = reference_gae(rew, val, next_val, ended, 0.9, 0.8)
    got = _call(fn, rew, val, next_val, ended, 0.9, 0.8, what=what)
    no_cut, _ = reference_gae(rew, val, next_val, torch.zeros_like(ended), 0.9, 0.8)
    if _close(got, no_cut):
        raise ExerciseError(f"{what}: the advantage chain must be cut where an episode ended: (1 - ended_t)")
    if not _close(got, want, atol=1e-5):
        raise ExerciseError(f"{what}: delta_t = r_t + gamma next_val_t - val_t; A_t = delta_t + gamma lam (1 - ended_t) A_(t+1), from the last step back")
    _ok(what)


def check_clipped_surrogate(fn) -> None:
    """``fn(logp, logp_old, adv, clip) -> loss``: PPO's clipped surrogate as a loss to minimise,
    -mean(min(rho A, clip(rho, 1 - eps, 1 + eps) A)), rho = exp(logp - logp_old) (``rl/ppo.py``)."""
    what = "clipped_surrogate"
    g = torch.Generator().manual_seed(16)
    logp_old = torch.randn(32, generator=g, dtype=torch.float64) - 1.0
    logp = logp_old + 0.5 * torch.randn(32, generator=g, dtype=torch.float64)  # ratios well outside [0.8, 1.2]
    adv = torch.randn(32, generator=g, dtype=torch.float64)
    eps = 0.2
    rho = torch.exp(logp - logp_old)
    want = -torch.min(rho * adv, rho.clamp(1 - eps, 1 + eps) * adv).mean()
    got = _call(fn, logp.clone(), logp_old.clone(), adv.clone(), eps, what=what)
    if torch.as_tensor(got).numel() != 1:
        raise ExerciseError(f"{what} must return one number: the mean over the minibatch")
    if _close(got, -want):
        raise ExerciseError(f"{what}: the optimiser minimises, so return minus the mean of the surrogate")
    if _close(got, -(rho.clamp(1 - eps, 1 + eps) * adv).mean()):
        raise ExerciseError(f"{what}: take the min of the unclipped and the clipped term, so the clip only ever removes incentive")
    if _close(got, -(rho * adv).mean()):
        raise ExerciseError(f"{what}: clip the ratio to [1 - eps, 1 + eps] in the second term")
    if not _close(got, want):
        raise ExerciseError(f"{what}: rho = exp(logp - logp_old); -mean(min(rho A, clip(rho, 1 - eps, 1 + eps) A))")
    _ok(what)


# -- notebook 07 ---------------------------------------------------------------------------------
def check_conversion_factors(fn) -> None:
    """``fn(weights, biases, maxima, g) -> (weights, biases)``: layer-wise rescaling of DNN-to-SNN
    conversion (supplementary Sec. 3), lambda_0 = 1: W_k g lambda_(k-1) / lambda_k, b_k g / lambda_k."""
    what = "conversion_factors"
    g_ = torch.Generator().manual_seed(7)
    weights = [torch.randn(4, 3, generator=g_), torch.randn(2, 4, generator=g_)]
    biases = [torch.randn(4, generator=g_), torch.randn(2, generator=g_)]
    maxima, g = [2.0, 2.5], 0.5
    want_w = [g * weights[0] * 1.0 / 2.0, g * weights[1] * 2.0 / 2.5]
    want_b = [g * biases[0] / 2.0, g * biases[1] / 2.5]
    gw, gb = _call(fn, [w.clone() for w in weights], [b.clone() for b in biases], list(maxima), g, what=what,
                   returns="(weights, biases)")
    if all(_close(a, b) for a, b in zip(gw, [g * w / m for w, m in zip(weights, maxima)])) and not _close(gw[1], want_w[1]):
        raise ExerciseError(f"{what}: the weights also take the previous layer's maximum: W_k g lambda_(k-1) / lambda_k")
    if not all(_close(a, b) for a, b in zip(gw, want_w)):
        raise ExerciseError(f"{what}: W_k^SNN = g W_k lambda_(k-1) / lambda_k, with lambda_0 = 1")
    if not all(_close(a, b) for a, b in zip(gb, want_b)):
        raise ExerciseError(f"{what}: b_k^SNN = g b_k / lambda_k")
    _ok(what)


def check_ratesan_probabilities(fn) -> None:
    """``fn(s) -> p`` (B, 2 obs_dim): RateSAN's input firing probabilities, s / 3 clipped to [-1, 1]
    and split by sign, interleaved [pos_0, neg_0, pos_1, neg_1, ...] (``snn/ratesan.py``)."""
    what = "ratesan_probabilities"
    s = torch.tensor([[1.5, -0.3, 4.0], [-6.0, 0.0, 2.4]], dtype=torch.float64)
    want = RateSAN.firing_probabilities(s)
    got = _call(fn, s.clone(), what=what)
    if _shape(got) != (2, 6):
        raise ExerciseError(f"{what} must return (B, 2 obs_dim) = (2, 6): one positive and one negative neuron per dimension")
    x = (s / 3).clamp(-1, 1)
    if _close(got, torch.cat([x.clamp(min=0), (-x).clamp(min=0)], dim=1)):
        raise ExerciseError(f"{what}: interleave the pairs, [pos_0, neg_0, pos_1, neg_1, ...], not all positives first")
    if _close(got, torch.stack([(s / 3).clamp(min=0), (-s / 3).clamp(min=0)], -1).flatten(1)):
        raise ExerciseError(f"{what}: clip s / 3 to [-1, 1] first: a probability cannot exceed 1")
    if not _close(got, want):
        raise ExerciseError(f"{what}: p_(2i) = max(s_i / 3, 0), p_(2i+1) = max(-s_i / 3, 0), with s / 3 clipped to [-1, 1]")
    _ok(what)


# -- notebook 08 ---------------------------------------------------------------------------------
def check_l2_separation(fn) -> None:
    """``fn(encodings) -> float``: the mean L2 distance over all pairs of rows (paper Sec. 3.3)."""
    what = "l2_separation"
    x = torch.tensor([[1.0, 0.0, 1.0], [0.0, 1.0, 1.0], [1.0, 0.0, 1.0], [0.0, 0.0, 0.0]], dtype=torch.float64)
    want = float(torch.pdist(x).mean())
    got = _call(fn, x.clone(), what=what)
    with_self = float(torch.cdist(x, x).mean())
    if abs(float(got) - with_self) < 1e-9:
        raise ExerciseError(f"{what}: average over pairs of different observations only (i < j), not the zero self-distances")
    if abs(float(got) - float((torch.pdist(x) ** 2).mean())) < 1e-9 and abs(float(got) - want) > 1e-9:
        raise ExerciseError(f"{what}: use the L2 distance itself, not its square")
    if abs(float(got) - want) > 1e-9:
        raise ExerciseError(f"{what}: the mean over all pairs i < j of ||e_i - e_j||_2")
    _ok(what)


def check_population_decoder(fn) -> None:
    """``fn(counts, T, weight, bias) -> actions``: paper eq. 5, fr = counts / T over (B, act_dim * pop),
    a_j = sum_k w_jk fr_jk + b_j (``snn/coding.py``, PopulationDecoder)."""
    what = "population_decoder"
    rng = np.random.default_rng(18)
    T, act_dim, pop = 5, 3, 4
    counts = torch.as_tensor(rng.integers(0, T + 1, size=(6, act_dim * pop)), dtype=torch.float64)
    weight = torch.as_tensor(rng.normal(size=(act_dim, pop)))
    bias = torch.as_tensor(rng.normal(size=act_dim))
    decoder = PopulationDecoder(act_dim, pop).double()
    with torch.no_grad():
        decoder.weight.copy_(weight)
        decoder.bias.copy_(bias)
        want = decoder(counts / T)
    got = _call(fn, counts.clone(), T, weight.clone(), bias.clone(), what=what)
    if _shape(got) != (6, act_dim):
        raise ExerciseError(f"{what} must return (B, act_dim) = (6, 3): one action per population")
    if _close(got, (counts.view(6, act_dim, pop) * weight).sum(-1) + bias):
        raise ExerciseError(f"{what}: decode firing rates, not counts: divide the counts by T")
    if _close(got, ((counts / T).view(6, act_dim, pop) * weight).sum(-1)):
        raise ExerciseError(f"{what}: add each action's bias b_j")
    if not _close(got, want):
        raise ExerciseError(f"{what}: a_j = sum_k w_jk (counts_jk / T) + b_j, population j holding neurons j*pop .. (j+1)*pop - 1")
    _ok(what)


# -- notebook 09 ---------------------------------------------------------------------------------
def check_kde_at(fn) -> None:
    """``fn(points, x, h) -> density``: a 2-D Gaussian kernel density estimate at ``x`` with
    bandwidth ``h`` on already standardised ``points`` (n, 2)."""
    what = "kde_at"
    rng = np.random.default_rng(9)
    pts = rng.normal(size=(40, 2))
    for x in (np.zeros(2), np.array([0.5, -1.0]), np.array([2.0, 2.0])):
        for h in (0.3, 0.8):
            want = float(np.mean(np.exp(-((pts - x) ** 2).sum(1) / (2 * h * h))) / (2 * np.pi * h * h))
            got = float(_call(fn, pts.copy(), x.copy(), h, what=what))
            if np.isclose(got, want * 2 * np.pi * h * h, rtol=1e-7, atol=0) and not np.isclose(got, want, rtol=1e-7, atol=0):
                raise ExerciseError(f"{what}: normalise each 2-D Gaussian kernel by 1 / (2 pi h^2)")
            if not np.isclose(got, want, rtol=1e-7, atol=1e-300):
                raise ExerciseError(f"{what}: the mean over points of exp(-|x - p|^2 / (2 h^2)) / (2 pi h^2)")
    _ok(what)


def check_standardise(fn) -> None:
    """``fn(points, min_scale) -> scaled``: each column of (n, 2) minus its mean, divided by its
    standard deviation floored at ``min_scale`` (``study/analysis.py``, receptive_fields)."""
    what = "standardise"
    rng = np.random.default_rng(19)
    pts = np.column_stack([np.full(30, 0.4), rng.normal(size=30)])  # a neuron that always fires at 0.4
    pts[:5, 0] = 0.6  # ... almost always: std 0.07, below the floor
    want = (pts - pts.mean(0)) / np.maximum(pts.std(0), 0.1)
    got = np.asarray(_call(fn, pts.copy(), 0.1, what=what), dtype=float)
    if got.shape != pts.shape:
        raise ExerciseError(f"{what} must return an array shaped like points, (30, 2)")
    if np.allclose(got, (pts - pts.mean(0)) / pts.std(0)):
        raise ExerciseError(f"{what}: floor the standard deviation at min_scale, or a nearly constant rate is blown up")
    if np.allclose(got, (pts - pts.mean(0)) / np.maximum(pts.std(0, ddof=1), 0.1)):
        raise ExerciseError(f"{what}: use the population standard deviation (ddof = 0), as the library does")
    if not np.allclose(got, want):
        raise ExerciseError(f"{what}: (points - mean) / max(std, min_scale), column by column")
    _ok(what)


# -- notebook 12 ---------------------------------------------------------------------------------
def check_standard_error(fn) -> None:
    """``fn(values) -> float``: the standard error of the mean of per-seed results (sample std,
    ddof = 1, over sqrt(n))."""
    what = "standard_error"
    for values in ([4243.0, 4505.0, 4706.0], [1.0, 2.0], [5.0, 5.0, 5.0, 9.0]):
        v = np.array(values)
        want = float(v.std(ddof=1) / np.sqrt(len(v)))
        got = float(_call(fn, list(values), what=what))
        if abs(got - float(v.std(ddof=0) / np.sqrt(len(v)))) < 1e-9 and abs(got - want) > 1e-9:
            raise ExerciseError(f"{what}: use the sample standard deviation (ddof = 1) for a handful of seeds")
        if abs(got - float(v.std(ddof=1))) < 1e-9 and abs(got - want) > 1e-9:
            raise ExerciseError(f"{what}: divide the standard deviation by sqrt(number of seeds)")
        if abs(got - want) > 1e-9:
            raise ExerciseError(f"{what}: std(values, ddof=1) / sqrt(len(values))")
    _ok(what)


def check_welch_t(fn) -> None:
    """``fn(a, b) -> t``: Welch's t statistic of two sets of per-seed results,
    (mean(a) - mean(b)) / sqrt(var(a) / n_a + var(b) / n_b) with sample variances (ddof = 1)."""
    what = "welch_t"
    for a, b in (([5326.0, 4975.0, 4800.0], [3100.0, 4200.0, 2500.0]), ([1.0, 2.0, 4.0, 8.0], [3.0, 3.5]),
                 ([10.0, 11.0], [12.0, 9.0, 13.0, 14.0, 8.0])):
        x, y = np.array(a), np.array(b)
        want = float((x.mean() - y.mean()) / np.sqrt(x.var(ddof=1) / x.size + y.var(ddof=1) / y.size))
        got = float(_call(fn, list(a), list(b), what=what))
        if abs(got + want) < 1e-9 and abs(want) > 1e-9:
            raise ExerciseError(f"{what}: mean(a) - mean(b), in that order")
        if abs(got - float((x.mean() - y.mean()) / np.sqrt(x.var() / x.size + y.var() / y.size))) < 1e-9:
            raise ExerciseError(f"{what}: use the sample variances (ddof = 1)")
        if abs(got - want) > 1e-9:
            raise ExerciseError(f"{what}: (mean(a) - mean(b)) / sqrt(var(a) / n_a + var(b) / n_b), var with ddof = 1")
    _ok(what)


# -- notebook 10 ---------------------------------------------------------------------------------
def check_integer_decay(fn) -> None:
    """``fn(x, d) -> x (4096 - d) / 4096`` by multiply and right shift, truncating toward zero
    (Loihi's 12-bit decay), on an int64 array."""
    what = "integer_decay"
    x = np.array([7, -7, 5, -5, 1, -1, 0, 4095, -4095, 123456, -98765], dtype=np.int64)
    for d in (2048, 1024, 0, 4096, 1):
        got = np.asarray(_call(fn, x.copy(), d, what=what))
        want = reference_integer_decay(x, d)
        if not np.array_equal(got, want):
            floor = (x * (4096 - d)) >> 12
            if np.array_equal(got, floor):
                raise ExerciseError(f"{what}: a right shift of a negative number rounds down (-7 -> -6 at d = 2048); "
                                    "Loihi truncates toward zero: shift |x (4096 - d)| and restore the sign")
            raise ExerciseError(f"{what}: sign(y) (|y| >> 12) with y = x (4096 - d), for d = {d}")
    _ok(what)


def check_weight_mapping(fn) -> None:
    """``fn(W, b, v_th) -> (W_q, b_q, threshold)``: the reference mapping, scale = 255 / max(|W|, |b|)."""
    what = "weight_mapping"
    W = np.array([[0.3, -0.15], [0.05, -0.299]])
    b = np.array([0.1, -0.02])
    want = map_layer(W, b, 0.5)
    Wq, bq, thr = (np.asarray(v) for v in _call(fn, W.copy(), b.copy(), 0.5, what=what, returns="(W_q, b_q, threshold)"))
    if np.array_equal(Wq, np.round(W * want.scale)) and not np.array_equal(Wq, want.weight):
        raise ExerciseError(f"{what}: truncate toward zero (np.trunc), do not round: -127.5 becomes -127")
    if not np.array_equal(Wq, want.weight) or not np.array_equal(bq, want.bias):
        raise ExerciseError(f"{what}: scale = 255 / max(|W|, |b|); W_q = trunc(clip(W scale, -255, 255)), b_q likewise")
    if float(thr) != want.threshold:
        raise ExerciseError(f"{what}: the threshold is trunc(V_th scale) = {int(want.threshold)} here")
    _ok(what)


# -- notebook 11 ---------------------------------------------------------------------------------
def check_synaptic_ops(fn) -> None:
    """``fn(spikes, W) -> int``: synaptic operations of a spike raster (T, N_in) through integer
    weights W (N_out, N_in): every spike times the synapses it reaches with a non-zero weight."""
    what = "synaptic_ops"
    rng = np.random.default_rng(11)
    spikes = (rng.random((5, 6)) < 0.4).astype(float)
    W = rng.integers(-3, 4, size=(4, 6))
    W[:, 2] = 0  # an input whose synapses all quantised to zero
    want = int(spikes.sum(0) @ np.count_nonzero(W, axis=0))
    got = _call(fn, spikes.copy(), W.copy(), what=what)
    if int(got) == int(spikes.sum() * W.shape[0]) and int(got) != want:
        raise ExerciseError(f"{what}: a synapse of weight 0 sends nothing: count only the non-zero weights each spike reaches")
    if int(got) != want:
        raise ExerciseError(f"{what}: sum over spikes of the number of non-zero weights in that input's column")
    _ok(what)

def check_compartment_updates(fn) -> None:
    """``fn(n_in, sizes, T) -> int``: compartment updates of one pipelined Loihi inference: every
    compartment (n_in relays, one bias neuron per layer, every LIF neuron) at each of T + K chip steps."""
    what = "compartment_updates"
    for n_in, sizes, T in ((170, (256, 256, 60), 5), (10, (3, 10), 5), (40, (64, 10), 8)):
        K = len(sizes)
        want = (T + K) * (n_in + K + sum(sizes))
        got = int(_call(fn, n_in, tuple(sizes), T, what=what))
        if got == T * (n_in + K + sum(sizes)) and got != want:
            raise ExerciseError(f"{what}: the pipelined chip runs T + K steps, one more per layer, not T")
        if got == (T + K) * sum(sizes) and got != want:
            raise ExerciseError(f"{what}: count the encoder's relay compartments and the bias neurons too")
        if got != want:
            raise ExerciseError(f"{what}: (T + K) x (n_in + K + sum(sizes)), K = number of layers")
    _ok(what)



CHECKERS = {"01.lif_step": check_lif_step, "01.firing_count": check_firing_count,
            "02.pseudo_gradient": check_pseudo_gradient, "02.bptt_step": check_bptt_step,
            "03.gaussian_field": check_gaussian_field, "03.deterministic_encoder": check_deterministic_encoder,
            "04.target_action": check_target_action, "04.td3_target": check_td3_target,
            "05.squashed_log_prob": check_squashed_log_prob, "06.gae": check_gae,
            "07.conversion_factors": check_conversion_factors, "08.l2_separation": check_l2_separation,
            "10.integer_decay": check_integer_decay, "10.weight_mapping": check_weight_mapping,
            "11.synaptic_ops": check_synaptic_ops, "09.kde_at": check_kde_at, "12.standard_error": check_standard_error,
            "05.soft_q_target": check_soft_q_target, "06.clipped_surrogate": check_clipped_surrogate,
            "07.ratesan_probabilities": check_ratesan_probabilities, "08.population_decoder": check_population_decoder,
            "09.standardise": check_standardise, "11.compartment_updates": check_compartment_updates,
            "12.welch_t": check_welch_t}


def exercise(name: str, fn, smoke: bool = False) -> bool:
    """Check the student's ``fn`` for exercise ``name``. In smoke mode (the tests and CI) the
    reference solution is checked instead and any failure raises; otherwise a wrong or unfinished
    function prints its one-sentence diagnosis, so that the rest of the notebook still runs."""
    check = CHECKERS[name]
    if smoke:
        check(solution(name))
        return True
    try:
        check(fn)
        return True
    except ExerciseError as err:
        print(f"Not yet: {err}")
        return False
