"""Loihi mapping and integer simulator, energy counters and model, NIR export (issue: Loihi)."""
import json

import numpy as np
import pytest
import torch

from popsan_lite import PopSAN
from popsan_lite.neuromorphic.energy import dnn_energy_uj, loihi_energy_uj, mlp_macs
from popsan_lite.neuromorphic.loihi import (UV_LIMIT, LoihiOptions, LoihiPopSAN, MappedLayer, integer_decay,
                               map_layer)
from popsan_lite.neuromorphic.nir import from_nir, to_nir


def trained_like(seed=0, obs_dim=5, act_dim=2, hidden=(48, 40), dyadic=False):
    torch.manual_seed(seed)
    net = PopSAN(obs_dim, act_dim, hidden=hidden)
    with torch.no_grad():
        for layer in net.snn.layers:
            layer.fc.weight.mul_(3.0)  # livelier than the initialisation
            layer.fc.bias.add_(0.1)
            if dyadic:  # exactly representable: multiples of 1/64, sums are exact in float
                layer.fc.weight.copy_(torch.round(layer.fc.weight * 64) / 64)
                layer.fc.bias.copy_(torch.round(layer.fc.bias * 64) / 64)
    return net


def test_integer_decay_truncates_toward_zero():
    x = np.array([7, -7, 5, -5, 1, -1, 0], dtype=np.int64)
    assert integer_decay(x, 2048).tolist() == [3, -3, 2, -2, 0, 0, 0]  # x / 2, toward zero
    assert integer_decay(x, 1024).tolist() == [5, -5, 3, -3, 0, 0, 0]  # 0.75 x, toward zero


def test_mapping_scale_weights_and_threshold():
    W = np.array([[0.3, -0.15], [0.05, -0.299]])
    b = np.array([0.1, -0.02])
    layer = map_layer(W, b, 0.5)
    assert layer.scale == pytest.approx(850.0)  # 255 / max(|W|, |b|) = 255 / 0.3
    assert layer.threshold == 425  # trunc(0.5 * 850)
    assert layer.weight.tolist() == [[255, -127], [42, -254]]  # trunc toward zero: -127.5 -> -127
    assert layer.bias.tolist() == [85, -17]
    assert (layer.w_exc >= 0).all() and (layer.w_inh <= 0).all()
    assert layer.w_exc.tolist() == [[255, 0], [42, 0]] and layer.w_inh.tolist() == [[0, -127], [0, -254]]


def test_integer_step_hand_case():
    # one neuron, weight 10, bias 0, threshold 20 (scaled by 64 on the chip); input spike at every step
    sim = LoihiPopSAN(trained_like(), LoihiOptions(bit_widths=False))
    layer = MappedLayer(np.array([[10]]), np.array([[0]]), np.array([0]), 20.0, 1.0)
    state = sim._zero_state(1, 1)
    volts, spikes = [], []
    for _ in range(4):
        state, o = sim._step(layer, state, np.ones((1, 1)))
        volts.append(int(state[1][0, 0])), spikes.append(int(o[0, 0]))
    # u: 640, 320+640=960, 480+640=1120, 560+640=1200; v: 640, 480+960=1440 (> 1280: spike, reset),
    # then 0 + 1120 = 1120, then 840 + 1200 = 2040 (spike)
    assert spikes == [0, 1, 0, 1] and volts == [640, 0, 1120, 0]


def test_current_wraps_and_voltage_saturates_and_are_reported():
    sim = LoihiPopSAN(trained_like())
    big = MappedLayer(np.full((1, 600), 255), np.zeros((1, 600), dtype=np.int64), np.array([0]), 1e12, 1.0)
    state = sim._zero_state(1, 1)
    state, _ = sim._step(big, state, np.ones((1, 600)))
    drive = 600 * 255 * 64  # 9,792,000 > 2^23 - 1
    assert state[0][0, 0] == drive - 2 * UV_LIMIT  # wrapped like a 24-bit register
    assert sim.counters.current_wraps == 1
    state = (np.array([[UV_LIMIT - 10]]), np.array([[UV_LIMIT - 10]]))
    small = MappedLayer(np.zeros((1, 1), dtype=np.int64), np.zeros((1, 1), dtype=np.int64), np.array([0]), 1e12, 1.0)
    state, _ = sim._step(small, state, np.zeros((1, 1)))
    assert state[1][0, 0] == UV_LIMIT - 1 and sim.counters.voltage_saturations == 1


@pytest.mark.parametrize("seed", [0, 1])
def test_all_effects_off_reproduces_float_popsan_exactly(seed):
    net = trained_like(seed, dyadic=True)
    sim = LoihiPopSAN(net, LoihiOptions.float_reference())
    s = torch.randn(64, 5) * 1.5
    with torch.no_grad():
        a, spikes = net(s, return_spikes=True)
    out = sim.run(s.numpy())
    assert np.array_equal(out["input"], spikes["input"].numpy())
    for k, train in enumerate(out["layers"]):
        assert np.array_equal(train, spikes[f"layer{k + 1}"].numpy()), k
    assert np.allclose(out["actions"], a.numpy(), atol=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pipelined_run_equals_undelayed_integer_run(seed):
    net = trained_like(seed)
    s = np.random.default_rng(seed).normal(size=(64, 5))
    piped = LoihiPopSAN(net, LoihiOptions()).run(s)
    flat = LoihiPopSAN(net, LoihiOptions(delays=False)).run(s)
    assert np.array_equal(piped["counts"], flat["counts"])
    for a, b in zip(piped["layers"], flat["layers"]):
        assert np.array_equal(a, b)
    assert piped["counts"].sum() > 0


def test_quantised_simulation_stays_close_to_float():
    net = trained_like(3)
    s = np.random.default_rng(3).normal(size=(200, 5))
    with torch.no_grad():
        a_float = net(torch.as_tensor(s, dtype=torch.float32)).numpy()
    a_chip = LoihiPopSAN(net)(s)
    assert np.abs(a_chip - a_float).mean() < 0.15  # quantisation changes some spikes, not the policy


def test_integer_encoder_hand_case():
    net = trained_like()
    sim = LoihiPopSAN(net)
    with torch.no_grad():
        net.encoder.mu.zero_()
        net.encoder.sigma.fill_(1.0)
    sim = LoihiPopSAN(net)
    s = np.full((1, 5), np.sqrt(-2 * np.log(0.505)))  # A = 0.505 -> int(50.5) = 50
    x = sim.encode(s)
    assert x[:, 0, 0].tolist() == [0, 1, 0, 1, 0]  # v = 50, 100 > 99 (spike, 0), 50, 100 (spike), 50


def test_operation_counters_hand_case():
    net = trained_like(obs_dim=1, act_dim=1, hidden=(3,))
    sim = LoihiPopSAN(net, LoihiOptions(delays=False))
    out = sim.run(np.zeros((1, 1)))
    c = sim.counters
    n_h, n_out = 3, 10
    x, h, o = out["input"], out["layers"][0], out["layers"][1]
    T = 5
    expected_syn = (x.sum() + T) * n_h + (h.sum() + T) * n_out  # every spike x fan-out, bias neuron each step
    assert c.synaptic_ops == expected_syn
    assert c.neuron_updates_active == h.sum() + o.sum()
    assert c.neuron_updates_active + c.neuron_updates_inactive == T * (n_h + n_out)
    assert c.spikes == x.sum() + h.sum() + 2 * T  # encoder, hidden layer and the two bias neurons
    assert c.output_spikes == o.sum()  # the output layer's spikes go to the host


def test_energy_model_arithmetic():
    counts = {"synaptic_ops": 1000, "neuron_updates_active": 10, "neuron_updates_inactive": 90, "spikes": 100}
    e = loihi_energy_uj(counts)
    assert e["synaptic_ops"] == pytest.approx(1000 * 23.6e-6)
    assert e["neuron_updates"] == pytest.approx((10 * 81 + 90 * 52) * 1e-6)
    assert e["spike_traffic"] == pytest.approx(100 * (1.7 + 3.5) * 1e-6)
    assert mlp_macs(17, 6) == 17 * 256 + 256 * 256 + 256 * 6
    assert dnn_energy_uj(1_000_000) == pytest.approx(4.6)


def test_nir_round_trip_gives_the_same_actions(tmp_path):
    import nir
    net = trained_like(4)
    path = tmp_path / "popsan.nir"
    nir.write(path, to_nir(net))
    graph = nir.read(path)
    assert [type(graph.nodes[n]).__name__ for n in ("affine1", "lif1", "affine3", "lif3")] == ["Affine", "CubaLIF"] * 2
    assert np.allclose(graph.nodes["lif1"].tau_syn, 2.0) and np.allclose(graph.nodes["lif1"].tau_mem, 4.0)
    back = from_nir(path)
    s = torch.randn(128, 5)
    with torch.no_grad():
        assert torch.equal(back(s), net(s))
    sim_actions = LoihiPopSAN(back, LoihiOptions.float_reference())(s.numpy())
    assert np.allclose(sim_actions, net(s).detach().numpy(), atol=1e-5)


def test_commands_on_a_trained_run(tmp_path, capsys):
    from popsan_lite.cli import main
    from popsan_lite.rl.config import make_config
    from popsan_lite.rl.train import train
    train(make_config("td3", "popsan", "Pendulum-v1", steps=300, start_steps=100, update_after=100,
                      eval_every=300, eval_episodes=1, hidden=(32, 32)), tmp_path / "run", progress=False)
    assert main(["loihi", str(tmp_path / "run"), "--episodes", "1"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report) >= {"float", "loihi", "simulator_inferences_per_second", "overflows"}
    assert main(["energy", str(tmp_path / "run"), "--episodes", "1"]) == 0
    assert "Loihi op counts" in capsys.readouterr().out
    assert main(["export-nir", str(tmp_path / "run"), str(tmp_path / "a.nir")]) == 0
    assert (tmp_path / "a.nir").stat().st_size > 0
    train(make_config("td3", "mlp", "Pendulum-v1", steps=300, start_steps=100, update_after=100,
                      eval_every=300, eval_episodes=1, hidden=(32, 32)), tmp_path / "mlp", progress=False)
    capsys.readouterr()
    assert main(["loihi", str(tmp_path / "mlp")]) == 2
    assert "needs a PopSAN run" in capsys.readouterr().err
