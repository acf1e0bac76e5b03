"""LIF neuron: exact spike trains on hand-computed cases (Algorithm 1, lines 9-11)."""
import pytest
import torch

from popsan_lite.snn.neurons import LIFLayer, simulate_lif, spike


def drive(values):
    return torch.tensor(values, dtype=torch.float64).view(-1, 1)


def test_hard_reset_hand_case():
    # constant current 0.2, d_c = 0.5, d_v = 0.75, V_th = 0.5:
    # c = .2 .3 .35 .375 .3875;  v = .2 .45 .6875 (spike) .375 (reset) .66875 (spike)
    c, v, o = simulate_lif(drive([0.2] * 5))
    assert torch.allclose(c.flatten(), torch.tensor([.2, .3, .35, .375, .3875], dtype=torch.float64))
    assert torch.allclose(v.flatten(), torch.tensor([.2, .45, .6875, .375, .66875], dtype=torch.float64))
    assert o.flatten().tolist() == [0, 0, 1, 0, 1]


def test_soft_reset_hand_case():
    # soft reset: v_t = d_v (v_{t-1} - V_th o_{t-1}) + c_t; after the spike at t=3 (v=.6875):
    # v_4 = .75 * .1875 + .375 = .515625 (spike), v_5 = .75 * .015625 + .3875 = .39921875
    _, v, o = simulate_lif(drive([0.2] * 5), reset="soft")
    assert torch.allclose(v.flatten()[3:], torch.tensor([.515625, .39921875], dtype=torch.float64))
    assert o.flatten().tolist() == [0, 0, 1, 1, 0]


def test_threshold_is_strict():
    _, v, o = simulate_lif(drive([0.5]))
    assert v.item() == 0.5 and o.item() == 0.0


def test_layer_matches_simulation_and_propagates_in_the_same_step():
    layer = LIFLayer(1, 1).double()
    with torch.no_grad():
        layer.fc.weight.fill_(1.0)
        layer.fc.bias.fill_(0.0)
    state = layer.init_state(1)
    out = []
    for x in [0.2] * 5:
        o, state = layer(torch.tensor([[x]], dtype=torch.float64), state)
        out.append(o.item())
    assert out == [0, 0, 1, 0, 1]


def test_pseudo_gradient_is_the_rectangle():
    v = torch.tensor([-0.01, 0.0, 0.001, 0.5, 0.999, 1.0, 1.2], requires_grad=True)
    o = spike(v)
    assert o.tolist() == [0, 0, 0, 0, 1, 1, 1]
    o.sum().backward()
    # z(v) = 1 iff |v - 0.5| < 0.5 (open window)
    assert v.grad.tolist() == [0, 0, 1, 1, 1, 0, 0]


def test_window_parameter():
    v = torch.tensor([0.3, 0.45], requires_grad=True)
    spike(v, 0.5, 0.1).sum().backward()
    assert v.grad.tolist() == [0, 1]


@pytest.mark.parametrize("kwargs, message", [
    (dict(reset="bogus"), "reset must be one of"),
    (dict(d_c=1.5), "d_c is a decay factor"),
    (dict(window=0.0), "window must be positive"),
    (dict(v_th=-1.0), "threshold"),
])
def test_invalid_options(kwargs, message):
    with pytest.raises(ValueError, match=message):
        LIFLayer(2, 2, **kwargs)
