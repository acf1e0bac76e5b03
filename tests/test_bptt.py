"""The hand-derived BPTT (supplementary eqs. 5-9) equals autograd through the unrolled graph."""
import pytest
import torch

from popsan_lite import PopSAN
from popsan_lite.snn.bptt import spiking_mlp
from popsan_lite.snn.networks import SpikingMLP


def pair(seed, **kwargs):
    torch.manual_seed(seed)
    fast = PopSAN(5, 3, hidden=(32, 24), backward="manual", **kwargs).double()
    ref = PopSAN(5, 3, hidden=(32, 24), backward="autograd", **kwargs).double()
    ref.load_state_dict(fast.state_dict())
    return fast, ref


@pytest.mark.parametrize("detach_reset", [True, False])
@pytest.mark.parametrize("reset", ["hard", "soft"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_manual_backward_equals_autograd(seed, reset, detach_reset):
    fast, ref = pair(seed, reset=reset, detach_reset=detach_reset)
    obs = torch.randn(16, 5, dtype=torch.float64) * 1.5
    target = torch.randn(16, 3, dtype=torch.float64)
    out_f, sp_f = fast(obs, return_spikes=True)
    out_r, sp_r = ref(obs, return_spikes=True)
    for key in sp_f:
        assert torch.equal(sp_f[key], sp_r[key]), key
    assert torch.allclose(out_f, out_r, atol=1e-12)
    ((out_f - target) ** 2).sum().backward()
    ((out_r - target) ** 2).sum().backward()
    spiking = 0
    for (name, p_f), p_r in zip(fast.named_parameters(), ref.parameters()):
        assert torch.allclose(p_f.grad, p_r.grad, atol=1e-5, rtol=1e-5), name
        spiking += int(name.startswith("snn") and p_f.grad.abs().sum() > 0)
    assert spiking == 6  # every W and b of the three LIF layers received gradient
    assert fast.encoder.mu.grad.abs().sum() > 0 and fast.encoder.sigma.grad.abs().sum() > 0


def test_detaching_the_reset_changes_the_gradient():
    a, _ = pair(3, detach_reset=True)
    b, _ = pair(3, detach_reset=False)
    obs = torch.randn(16, 5, dtype=torch.float64)
    a(obs).sum().backward()
    b(obs).sum().backward()
    assert not torch.allclose(a.snn.layers[0].fc.weight.grad, b.snn.layers[0].fc.weight.grad)


def test_float32_agreement():
    torch.manual_seed(4)
    fast = PopSAN(17, 6)
    ref = PopSAN(17, 6, backward="autograd")
    ref.load_state_dict(fast.state_dict())
    obs = torch.randn(64, 17)
    fast(obs).pow(2).sum().backward()
    ref(obs).pow(2).sum().backward()
    for p_f, p_r in zip(fast.parameters(), ref.parameters()):
        assert torch.allclose(p_f.grad, p_r.grad, atol=1e-5, rtol=1e-4)


def test_gradient_wrt_input_spikes_and_hidden_outputs():
    torch.manual_seed(5)
    net = SpikingMLP([6, 8, 4]).double()
    x = (torch.rand(5, 3, 6, dtype=torch.float64) < 0.5).double().requires_grad_()
    x_ref = x.detach().clone().requires_grad_()
    w = [torch.randn(5, 3, 8, dtype=torch.float64), torch.randn(5, 3, 4, dtype=torch.float64)]
    h, out = net(x)
    ((h * w[0]).sum() + (out * w[1]).sum()).backward()
    net_ref_grads = [l.fc.weight.grad.clone() for l in net.layers]
    for l in net.layers:
        l.fc.weight.grad = None
    h_r, out_r = net.reference_forward(x_ref)
    ((h_r * w[0]).sum() + (out_r * w[1]).sum()).backward()
    assert torch.allclose(x.grad, x_ref.grad, atol=1e-10)
    for g, l in zip(net_ref_grads, net.layers):
        assert torch.allclose(g, l.fc.weight.grad, atol=1e-10)


def test_single_neuron_gradient_by_hand():
    # One LIF neuron, weight w = 1, bias 0, input spike only at t = 1, T = 2, loss = v-window sum.
    # t1: c = 1, v = 1 (spike, z = 0 since |1 - .5| = .5 is not < .5);  t2: c = .5, v = .5 (z = 1)
    # dL/do_2 = 1 -> g_v2 = 1, g_c2 = 1; g_o1 = 0 -> g_v1 = 0 + .75 * (1 - 1) * 1 = 0, g_c1 = .5
    # g_W = g_c1 * x1 + g_c2 * x2 = .5;  g_b = 1.5
    W = torch.ones(1, 1, dtype=torch.float64, requires_grad=True)
    b = torch.zeros(1, dtype=torch.float64, requires_grad=True)
    x = torch.tensor([[[1.0]], [[0.0]]], dtype=torch.float64)
    (out,) = spiking_mlp(x, [W], [b], 0.5, 0.75, 0.5, 0.5)
    assert out.flatten().tolist() == [1.0, 0.0]
    out[1].sum().backward()
    assert W.grad.item() == pytest.approx(0.5) and b.grad.item() == pytest.approx(1.5)


def test_smooth_parameters_match_finite_differences():
    """The action is smooth in the decoder's parameters (spikes do not depend on them)."""
    torch.manual_seed(6)
    net = PopSAN(4, 2, hidden=(16, 16)).double()
    obs = torch.randn(8, 4, dtype=torch.float64)

    def action(weight, bias):
        params = {"decoder.weight": weight, "decoder.bias": bias}
        return torch.func.functional_call(net, params, (obs,))
    w0 = net.decoder.weight.detach().clone().requires_grad_()
    b0 = net.decoder.bias.detach().clone().requires_grad_()
    assert torch.autograd.gradcheck(action, (w0, b0))


def test_the_readable_bptt_step_gives_autograds_weight_gradient():
    """bptt_step (supp. eq. 9, corrected; hard reset detached), iterated from t = T down, gives the same
    weight gradient as autograd through the reference LIF layer: the form notebook 02's exercise asks for."""
    from popsan_lite.snn.bptt import bptt_step
    torch.manual_seed(1)
    layer = SpikingMLP([7, 5], backward="autograd").double()
    x = (torch.rand(6, 9, 7, dtype=torch.float64) < 0.4).double()
    g_out = torch.randn(6, 9, 5, dtype=torch.float64)
    (out,) = layer(x)
    (out * g_out).sum().backward()
    W, b = layer.layers[0].fc.weight.detach(), layer.layers[0].fc.bias.detach()
    c = v = o = torch.zeros(9, 5, dtype=torch.float64)
    V, O = [], []
    for t in range(6):
        c = 0.5 * c + x[t] @ W.T + b
        v = 0.75 * v * (1 - o) + c
        o = (v > 0.5).double()
        V.append(v), O.append(o)
    g_v = g_c = torch.zeros_like(c)
    g_W = torch.zeros_like(W)
    for t in reversed(range(6)):
        g_v, g_c = bptt_step(g_out[t], V[t], O[t], g_v, g_c)
        g_W += g_c.T @ x[t]
    assert torch.allclose(g_W, layer.layers[0].fc.weight.grad, atol=1e-12)
