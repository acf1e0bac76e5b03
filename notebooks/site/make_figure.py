"""The home page's figure, ``notebooks/figures/popsan.png``: what the course builds, drawn from the
shipped HalfCheetah-v5 TD3-PopSAN (``notebooks/checkpoints/hc_td3_popsan``, best policy) acting in
one real state: an observation goes through the input populations' Gaussian receptive fields
(paper eq. 1), becomes T = 5 steps of spikes (eq. 2), passes two spiking LIF layers (eqs. 3-4),
and the output populations' firing rates are decoded into an action (Algorithm 1).

    python notebooks/site/make_figure.py      # about 5 seconds; rewrites the PNG
"""
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch

from popsan_lite.course.checkpoints import shipped_run
from popsan_lite.rl.policy import load_run

OUT = Path(__file__).resolve().parents[1] / "figures" / "popsan.png"
STEPS = 200  # the state drawn: the 200th of an evaluation episode (seed 0), mid-stride


def main(out: Path = OUT) -> Path:
    torch.manual_seed(0)
    policy = load_run(shipped_run("hc_td3_popsan"))
    net, _ = policy.popsan("the figure")
    env = policy.make_env()
    obs, _ = env.reset(seed=0)
    for _ in range(STEPS):
        obs, *_ = env.step(policy.act(obs))
    env.close()
    s = policy.observe(obs).reshape(1, -1)
    with torch.no_grad():
        action, spikes = net(s, return_spikes=True)
    enc, pop = net.encoder, net.encoder.pop
    T = net.timesteps

    fig = plt.figure(figsize=(12, 3.6))
    grid = fig.add_gridspec(1, 5, width_ratios=[1.3, 1.2, 1.2, 1.2, 1.1], wspace=0.45)
    # 1. receptive fields of the first observation dimension, and where this state falls
    ax = fig.add_subplot(grid[0])
    xs = torch.linspace(-3, 3, 400)
    mu, sigma = enc.mu[0].detach(), enc.sigma[0].detach()
    for k in range(pop):
        ax.plot(xs, torch.exp(-0.5 * ((xs - mu[k]) / sigma[k]) ** 2), lw=1)
    ax.axvline(float(s[0, 0]), color="k", ls="--", lw=1)
    ax.set(title="1. encoder: receptive fields\n(obs. dim 0, 10 neurons)", xlabel="normalised observation",
           ylabel="stimulation A")
    # 2-4. spike rasters: input populations of dims 0-3, the two hidden layers (first 40 neurons), outputs
    panels = [("2. input spikes\n(dims 0-3, 40 neurons)", spikes["input"][:, 0, :4 * pop]),
              ("3. spiking layers\n(LIF; 40 of 256 each)",
               torch.cat([spikes["layer1"][:, 0, :40], spikes["layer2"][:, 0, :40]], 1)),
              ("4. output populations\n(actions 0-3, 10 neurons each)", spikes["layer3"][:, 0, :4 * pop])]
    for i, (title, train) in enumerate(panels, start=1):
        ax = fig.add_subplot(grid[i])
        t, n = np.nonzero(train.numpy())
        ax.scatter(t + 1, n, marker="_", s=40, linewidths=2, color="C0" if i != 2 else "C3")
        ax.set(title=title, xlabel="timestep", xticks=range(1, T + 1), xlim=(0.5, T + 0.5),
               ylim=(-1, train.shape[1]), ylabel="neuron")
        if i == 2:
            ax.axhline(39.5, color="grey", lw=0.6)
    # 5. the decoded action
    ax = fig.add_subplot(grid[4])
    a = action[0].numpy()
    ax.barh(range(len(a)), a, color="C2")
    ax.set(title="5. decoder: action\n(tanh of W_d fr + b_d)", xlabel="action", ylabel="action dimension",
           xlim=(-1.05, 1.05), yticks=range(len(a)))
    ax.invert_yaxis()
    fig.suptitle("PopSAN acting in HalfCheetah-v5 (the shipped TD3-PopSAN, 100k steps, one state): "
                 "observation -> population spikes -> spiking layers -> population rates -> action", fontsize=10)
    fig.subplots_adjust(top=0.78, bottom=0.16, left=0.05, right=0.99)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


if __name__ == "__main__":
    print(main())
