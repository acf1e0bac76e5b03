"""SANA-FE as a second energy and timing model (optional, GPL-3 extra ``sanafe``; skips without it)."""
import json

import numpy as np
import pytest

from popsan_lite.neuromorphic.loihi import LoihiOptions, LoihiPopSAN

pytest.importorskip("sanafe")
from test_loihi import strong_single_neuron_net, trained_like

from popsan_lite.neuromorphic.sanafe_chip import SanafeLoihi, unit_costs


def test_hand_case_fires_after_its_window_on_sanafe_too():
    # the integer simulator's hand case (test_loihi): the hidden neuron fires at chip steps 1-6
    sim = LoihiPopSAN(strong_single_neuron_net())
    x = sim.encode(np.zeros((1, 1)))
    chip = SanafeLoihi(sim)
    hidden, out = chip.run(x)
    assert hidden[0, :, 0].tolist() == [0, 1, 1, 1, 1, 1, 1]
    assert out[0].sum(1).tolist() == [0, 0, 10, 10, 10, 10, 10]  # the output window: chip steps 2-6
    assert chip.result.synaptic_events == 50 + 6 * 10
    assert chip.result.post_window_spikes == [1, 0]


@pytest.mark.parametrize("seed,encoding", [(0, "deterministic"), (1, "deterministic"), (2, "probabilistic")])
def test_spike_trains_equal_the_integer_simulator_at_every_layer_and_step(seed, encoding):
    net = trained_like(seed, hidden=(48, 40))
    sim = LoihiPopSAN(net, seed=seed, encoding=encoding)
    s = np.random.default_rng(seed).normal(size=(12, 5))
    x = sim.encode(s)
    ref = sim.run(s, spikes=x)
    chip = SanafeLoihi(sim)
    trains = chip.run(x)
    for k, (tr, r) in enumerate(zip(trains, ref["chip_steps"])):
        assert np.array_equal(np.moveaxis(tr, 1, 0), r), f"layer {k + 1}"
    for w, r in zip(chip.windows(trains), ref["layers"]):  # and so the windows the next layer reads
        assert np.array_equal(w, r)
    assert sum(r.sum() for r in ref["layers"]) > 100  # a lively network, not a silent one
    assert sim.counters.current_wraps == sim.counters.voltage_saturations == 0  # SANA-FE has no 24-bit registers


def test_energy_is_the_architectures_unit_costs_times_the_counts():
    net = trained_like(5, hidden=(48, 40))
    sim = LoihiPopSAN(net, seed=5)
    s = np.random.default_rng(5).normal(size=(10, 5))
    x = sim.encode(s)
    ref = sim.run(s, spikes=x)
    chip = SanafeLoihi(sim)
    chip.run(x)
    res, cost, c = chip.result, unit_costs(), sim.counters
    assert cost["synaptic_event"] == pytest.approx(35.5e-12) and cost["message_out"] == pytest.approx(111e-12)
    B, steps = 10, sim.T + len(sim.layers)
    # counts from popsan_lite's integer simulator
    assert res.synaptic_events == c.synaptic_ops
    assert res.messages == c.spikes  # every spike sent across cores: encoder, bias neurons, hidden layers
    lif_fired = int(sum(r.sum() for r in ref["chip_steps"]))
    input_fired = int(x.sum()) + B * sim.T * len(sim.layers)  # relays and bias neurons
    assert res.neurons_fired == lif_fired + input_fired
    n_lif = sum(layer.bias.size for layer in sim.layers)
    lif_updated = res.neurons_updated - input_fired  # SANA-FE counts an input unit as updated when it fires
    assert lif_fired <= lif_updated <= B * steps * n_lif
    e = res.energy_j
    assert e["synapse"] == pytest.approx(c.synaptic_ops * cost["synaptic_event"], rel=1e-9)
    assert e["network"] == pytest.approx(c.spikes * cost["message_out"] + res.hops * cost["hop_east_west"], rel=1e-9)
    assert res.hops == 0  # one tile: cores 0-3
    assert e["soma"] == pytest.approx(B * steps * n_lif * cost["access_neuron"] + lif_updated * cost["update_neuron"]
                                      + lif_fired * cost["spike_out"], rel=1e-9)
    assert e["dendrite"] == 0.0
    assert e["total"] == pytest.approx(e["synapse"] + e["soma"] + e["network"], rel=1e-9)
    assert res.sim_time_s > 0


def test_placement_changes_only_the_network_terms():
    net = trained_like(6, hidden=(48, 40))
    sim = LoihiPopSAN(net, seed=6)
    x = sim.encode(np.random.default_rng(6).normal(size=(4, 5)))
    one = SanafeLoihi(sim)
    spread = SanafeLoihi(sim, neurons_per_core=8)  # 48 + 40 + 20 LIF neurons over 6 + 5 + 3 cores, 4 tiles
    a, b = one.run(x), spread.run(x)
    assert all(np.array_equal(p, q) for p, q in zip(a, b))
    assert (one.cores_used, spread.cores_used) == (4, 15)
    assert spread.result.hops > 0 == one.result.hops
    assert spread.result.messages > one.result.messages  # a spike goes once to every core it reaches
    assert spread.result.energy_j["synapse"] == pytest.approx(one.result.energy_j["synapse"])
    assert spread.result.energy_j["network"] > one.result.energy_j["network"]


def test_the_trimmed_architecture_gives_the_full_ones_results():
    sim = LoihiPopSAN(trained_like(7, hidden=(48, 40)), seed=7)
    x = sim.encode(np.random.default_rng(7).normal(size=(3, 5)))
    trimmed, full = SanafeLoihi(sim), SanafeLoihi(sim, input_units=1024)  # 50 + 3 input units per core, or 1024
    assert all(np.array_equal(p, q) for p, q in zip(trimmed.run(x), full.run(x)))
    assert trimmed.result.energy_j == full.result.energy_j and trimmed.result.sim_time_s == full.result.sim_time_s


def test_refuses_what_it_cannot_model():
    net = trained_like(0)
    with pytest.raises(ValueError, match="deployed mapping"):
        SanafeLoihi(LoihiPopSAN(net, LoihiOptions(quantize=False)))
    with pytest.raises(ValueError, match="neurons_per_core must be between 1 and 1024"):
        SanafeLoihi(LoihiPopSAN(net), neurons_per_core=0)
    with pytest.raises(ValueError, match=r"input_units must be at least 53 \(N_in \+ one bias neuron per layer\), got 10"):
        SanafeLoihi(LoihiPopSAN(net), input_units=10)
    with pytest.raises(ValueError, match=r"spikes must have shape \(T, B, N_in\)"):
        SanafeLoihi(LoihiPopSAN(net)).run(np.zeros((5, 2, 7)))


def test_energy_command_with_the_sanafe_backend(tmp_path, capsys):
    from popsan_lite.cli import main
    from popsan_lite.rl.config import make_config
    from popsan_lite.rl.train import train
    train(make_config("td3", "popsan", "Pendulum-v1", steps=300, start_steps=100, update_after=100,
                      eval_every=300, eval_episodes=1, hidden=(32, 32)), tmp_path / "run", progress=False)
    assert main(["energy", str(tmp_path / "run"), "--episodes", "1", "--backend", "sanafe", "--inferences", "20",
                 "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    sf = report["sanafe"]
    assert (sf["inferences"], sf["of_inferences"]) == (20, 200)  # Pendulum: 200 steps an episode
    assert sf["spike_agreement_per_layer"] == [1.0, 1.0, 1.0]
    assert sf["synaptic_events_per_inference"] == sf["op_count_synaptic_ops_per_inference"]
    assert sf["energy_uJ_per_inference"]["synapse"] == pytest.approx(
        sf["op_count_model_uJ_same_inferences"]["synaptic_ops"] * 35.5 / 23.6, rel=1e-3)
    assert sf["modelled_inferences_per_s"] > 0
    assert main(["energy", str(tmp_path / "run"), "--episodes", "1", "--backend", "sanafe", "--inferences", "5"]) == 0
    assert "SANA-FE Loihi" in capsys.readouterr().out
    assert main(["energy", str(tmp_path / "run"), "--backend", "sanafe", "--inferences", "0"]) == 2
    assert "--inferences must be at least 1, got 0" in capsys.readouterr().err
    assert main(["energy", str(tmp_path / "run"), "--inferences", "5"]) == 2
    assert "--inferences sets how many inferences the second chip model simulates; add --backend sanafe" in capsys.readouterr().err


def test_every_backend_answers_the_same_interface():
    """Encoder spikes in; actions, per-layer spikes and counts out: the integer simulator and SANA-FE
    agree on the spikes, layer by layer, and so on the decoded actions."""
    from popsan_lite.neuromorphic import backends
    from popsan_lite.neuromorphic.chip import ChipRun

    net = trained_like(obs_dim=3, act_dim=1, hidden=(16, 16))
    sim = LoihiPopSAN(net, seed=0)
    x = sim.encode(np.random.default_rng(0).normal(size=(4, 3)))
    runs = {name: backends.build(name, backends.Deployment(net, sim)).infer(x) for name in backends.CHIP_BACKENDS}
    for run in runs.values():
        assert isinstance(run, ChipRun) and run.actions.shape == (4, 1) and len(run.layers) == 3
        assert all(layer.shape[:2] == (sim.T, 4) for layer in run.layers) and run.counts
    ref, other = runs["opcount"], runs["sanafe"]
    assert all(np.array_equal(a, b) for a, b in zip(ref.layers, other.layers))
    assert np.array_equal(ref.actions, other.actions)
