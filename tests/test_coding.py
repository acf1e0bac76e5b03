"""Population encoder and decoder (paper eqs. 1-2, supplementary Sec. 1)."""
import math

import pytest
import torch

from popsan_lite.snn.coding import (
    GaussianStimulation,
    PopulationDecoder,
    PopulationEncoder,
    deterministic_spikes,
    initial_means,
)


def test_initialisation_follows_the_reference():
    enc = PopulationEncoder(3, 10)
    assert torch.allclose(enc.mu[0], torch.linspace(-3, 3, 10))
    assert torch.allclose(enc.sigma, torch.full((3, 10), math.sqrt(0.15)))
    assert initial_means(1, 1).tolist() == [[0.0]]


def test_deterministic_if_hand_case():
    # A = 0.4: v = .4, .8, 1.2 -> spike (v = .201), .601, 1.001 -> spike; A = 1: spikes every step
    A = torch.tensor([0.4, 1.0, 0.0], dtype=torch.float64)
    spikes = deterministic_spikes(A, 5)
    assert spikes[:, 0].tolist() == [0, 0, 1, 0, 1]
    assert spikes[:, 1].tolist() == [1, 1, 1, 1, 1]
    assert spikes[:, 2].tolist() == [0] * 5


def test_encoder_exact_spikes_and_ordering():
    enc = PopulationEncoder(2, 3).double()
    s = torch.tensor([[-3.0, 0.0]], dtype=torch.float64)  # each hits one centre exactly
    x = enc(s, 5)
    assert x.shape == (5, 1, 6)
    # dimension 0 = -3 hits neuron 0 (A = 1), dimension 1 = 0 hits neuron 4 (the middle one)
    counts = x.sum(0).flatten().tolist()
    assert counts[0] == 5 and counts[4] == 5
    assert counts[1] == counts[2] == counts[3] == counts[5] == 0  # A ~ exp(-30) elsewhere


def test_probabilistic_rates_match_stimulation():
    torch.manual_seed(0)
    enc = PopulationEncoder(1, 10, encoding="probabilistic").double()
    s = torch.full((400, 1), 0.2, dtype=torch.float64)
    A = enc.stimulation(s)[0, 0].detach()
    rates = enc(s, 25).mean((0, 1))
    n = 400 * 25
    tolerance = 4 * torch.sqrt(A * (1 - A) / n) + 1e-9
    assert ((rates - A).abs() <= tolerance).all()
    assert set(enc(s, 25).unique().tolist()) <= {0.0, 1.0}


def test_straight_through_gradient_sums_over_time():
    enc = PopulationEncoder(1, 2).double()
    s = torch.tensor([[0.3]], dtype=torch.float64)
    x = enc(s, 4)
    weights = torch.arange(1.0, 5.0, dtype=torch.float64).view(4, 1, 1)  # dL/do_t = t
    (x * weights).sum().backward()
    A = enc.stimulation(s).detach()[0, 0]
    diff = s[0, 0] - enc.mu.detach()[0]
    sig = enc.sigma.detach()[0]
    expected_mu = 10.0 * A * diff / sig ** 2  # dL/dA = 1 + 2 + 3 + 4
    expected_sigma = 10.0 * A * diff ** 2 / sig ** 3
    assert torch.allclose(enc.mu.grad[0], expected_mu)
    assert torch.allclose(enc.sigma.grad[0], expected_sigma)


def test_gaussian_stimulation_matches_finite_differences():
    s = torch.randn(4, 3, 1, dtype=torch.float64, requires_grad=True)
    mu = torch.randn(3, 5, dtype=torch.float64, requires_grad=True)
    sigma = (torch.rand(3, 5, dtype=torch.float64) + 0.3).requires_grad_()
    assert torch.autograd.gradcheck(GaussianStimulation.apply, (s, mu, sigma))


def test_fixed_encoder_has_no_gradient():
    enc = PopulationEncoder(2, 4, learnable=False)
    assert not enc.mu.requires_grad and not enc.sigma.requires_grad


def test_decoder_is_grouped_linear():
    dec = PopulationDecoder(2, 3).double()
    with torch.no_grad():
        dec.weight.copy_(torch.tensor([[1.0, 2.0, 3.0], [-1.0, 0.0, 1.0]]))
        dec.bias.copy_(torch.tensor([0.5, -0.5]))
    fr = torch.tensor([[0.2, 0.4, 0.6, 1.0, 0.0, 0.4]], dtype=torch.float64)
    # a_0 = .2 + .8 + 1.8 + .5 = 3.3;  a_1 = -1 + .4 - .5 = -1.1
    assert torch.allclose(dec(fr), torch.tensor([[3.3, -1.1]], dtype=torch.float64))
    assert torch.autograd.gradcheck(dec, (fr.clone().requires_grad_(),))


@pytest.mark.parametrize("kwargs, message", [
    (dict(encoding="poisson"), "encoding must be one of"),
    (dict(pop=0), "population size"),
])
def test_invalid_encoder_options(kwargs, message):
    with pytest.raises(ValueError, match=message):
        PopulationEncoder(2, **{"pop": 3, **kwargs})
