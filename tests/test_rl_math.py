"""The RL math on tiny networks with hand-set weights, against numbers written out by hand:
TD3's target (smoothing noise, clipping, min over twin critics, (1 - terminated)), DDPG as the
special case, the policy delay, one Polyak step, SAC's soft target, PPO's clipped surrogate and
value loss."""
import math

import pytest
import torch

from popsan_lite.rl.agent import polyak_update
from popsan_lite.rl.config import make_config
from popsan_lite.rl.envs import EnvSpec
from popsan_lite.rl.ppo import PPO
from popsan_lite.rl.sac import SAC
from popsan_lite.rl.td3 import TD3

SPEC = EnvSpec("Toy-v0", 1, 1, 1.0, 100)
HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)  # 0.9189385...


def set_linear(layer, weight, bias):
    with torch.no_grad():
        layer.weight.copy_(torch.tensor(weight, dtype=torch.float32).view_as(layer.weight))
        layer.bias.copy_(torch.tensor(bias, dtype=torch.float32).view_as(layer.bias))


def linear_critic(q, w_s, w_a):
    """Q(s, a) = w_s s + w_a a on the (1, 1) hidden critic: relu(w.x + 10) -> relu(.) -> . - 10."""
    first, second, third = [m for m in q.net if isinstance(m, torch.nn.Linear)]
    set_linear(first, [w_s, w_a], [10.0])
    set_linear(second, [1.0], [0.0])
    set_linear(third, [1.0], [-10.0])


def zero_actor(actor):
    with torch.no_grad():
        for p in actor.parameters():
            p.zero_()


def batch(**kw):
    base = {"obs": torch.tensor([[0.5], [-0.5]]), "act": torch.tensor([[0.1], [0.2]]),
            "rew": torch.tensor([1.0, -1.0]), "next_obs": torch.tensor([[1.0], [2.0]]), "done": torch.tensor([0.0, 1.0])}
    return {**base, **{k: torch.tensor(v) for k, v in kw.items()}}


def td3_agent(algo="td3"):
    agent = TD3(make_config(algo, "mlp", hidden=(1, 1)), SPEC)
    zero_actor(agent.actor_targ)  # mu_targ(s') = tanh(0) = 0
    linear_critic(agent.qs_targ[0], 2.0, 1.0)  # Q_targ,1 = 2 s + a
    if len(agent.qs_targ) > 1:
        linear_critic(agent.qs_targ[1], 1.0, 3.0)  # Q_targ,2 = s + 3 a
    return agent


def test_td3_target_by_hand():
    agent = td3_agent()
    noise = torch.tensor([[3.0], [-1.0]])  # standard normal draws
    # eps = clip(0.2 * noise, -0.5, 0.5) = (0.5, -0.2); a' = clip(0 + eps, -1, 1) = (0.5, -0.2)
    # Q_targ,1 = 2 + 0.5 = 2.5, 4 - 0.2 = 3.8;  Q_targ,2 = 1 + 1.5 = 2.5, 2 - 0.6 = 1.4;  min = (2.5, 1.4)
    # y = r + 0.99 (1 - d) min = (1 + 0.99 * 2.5, -1 + 0) = (3.475, -1.0): the terminal row does not bootstrap
    y = agent.compute_target(batch(), noise)
    assert y.tolist() == pytest.approx([3.475, -1.0], abs=1e-6)
    # a noise large enough that a' leaves the action bounds is clipped to the limit: 0 + 0.5 -> but also
    # a target actor at the bound: a' = clip(1 + 0.5, -1, 1) = 1;  Q_targ = (2 + 1, 1 + 3) -> min 3
    set_linear([m for m in agent.actor_targ.net if isinstance(m, torch.nn.Linear)][-1], [0.0], [10.0])  # tanh(10) ~ 1
    y = agent.compute_target(batch(done=[0.0, 0.0]), torch.tensor([[5.0], [5.0]]))
    assert y[0].item() == pytest.approx(1 + 0.99 * 3.0, abs=1e-5)


def test_ddpg_is_td3_with_one_critic_no_smoothing_and_no_delay():
    cfg = make_config("ddpg", "mlp", hidden=(1, 1))
    assert (cfg.twin_critics, cfg.target_noise, cfg.policy_delay) == (False, 0.0, 1)
    agent = td3_agent("ddpg")
    assert len(agent.qs) == 1 and len(agent.qs_targ) == 1
    # no smoothing: the noise is ignored, a' = mu_targ(s') = 0;  y = (1 + 0.99 * 2 * 1, -1) with Q_targ = 2 s'
    y = agent.compute_target(batch(), torch.tensor([[3.0], [-1.0]]))
    assert y.tolist() == pytest.approx([2.98, -1.0], abs=1e-6)


def snapshot(module):
    return [p.detach().clone() for p in module.parameters()]


def changed(before, module):
    return any(not torch.equal(a, b) for a, b in zip(before, module.parameters()))


@pytest.mark.parametrize("algo, delay, actor_steps", [("td3", 2, [False, True, False, True]),
                                                      ("ddpg", 1, [True, True, True, True])])
def test_policy_delay_counts_critic_updates(algo, delay, actor_steps):
    torch.manual_seed(0)
    agent = TD3(make_config(algo, "mlp", hidden=(8, 8)), EnvSpec("Toy-v0", 2, 1, 1.0, 100))
    assert agent.cfg.policy_delay == delay
    b = {"obs": torch.randn(16, 2), "act": torch.rand(16, 1), "rew": torch.randn(16),
         "next_obs": torch.randn(16, 2), "done": torch.zeros(16)}
    seen = []
    for _ in range(4):
        actor, critic, target = snapshot(agent.actor), snapshot(agent.qs), snapshot(agent.actor_targ)
        info = agent.update(b)
        assert changed(critic, agent.qs)  # the critics step at every update
        seen.append(changed(actor, agent.actor))
        assert changed(target, agent.actor_targ) == seen[-1]  # targets move with the actor only
        assert ("actor_loss" in info) == seen[-1]
    assert seen == actor_steps and agent.n_updates == 4


def test_the_actor_step_leaves_the_critic_untouched():
    """The actor loss -Q_1(s, mu(s)) differentiates through the critic; its step must change the
    actor only. Run the actor step alone (the critic's own step done first) and compare."""
    torch.manual_seed(1)
    agent = TD3(make_config("td3", "mlp", hidden=(8, 8), policy_delay=1), EnvSpec("Toy-v0", 2, 1, 1.0, 100))
    b = {"obs": torch.randn(16, 2), "act": torch.rand(16, 1), "rew": torch.randn(16),
         "next_obs": torch.randn(16, 2), "done": torch.zeros(16)}
    critic_only = TD3(make_config("td3", "mlp", hidden=(8, 8), policy_delay=10**6), EnvSpec("Toy-v0", 2, 1, 1.0, 100))
    critic_only.load_state_dict(agent.state_dict())
    noise = torch.randn(16, 1)  # the same smoothing noise for both
    agent.update(b, noise)  # critic step, then actor step, then Polyak
    critic_only.update(b, noise)  # the same critic step, no actor step
    for p, q in zip(agent.qs.parameters(), critic_only.qs.parameters()):
        assert torch.equal(p, q)  # the actor step moved no critic weight
        assert torch.equal(p.grad, q.grad)  # and left no actor-loss gradient in the critics (they were frozen)
    assert changed(snapshot(critic_only.actor), agent.actor)
    assert all(p.requires_grad for p in agent.qs.parameters())  # and the critics train again next time


def test_one_polyak_step_by_hand():
    target, source = torch.nn.Linear(1, 1), torch.nn.Linear(1, 1)
    set_linear(target, [1.0], [-2.0])
    set_linear(source, [3.0], [2.0])
    polyak_update(target, source, 0.995)
    # 0.995 * 1 + 0.005 * 3 = 1.01;  0.995 * -2 + 0.005 * 2 = -1.98
    assert target.weight.item() == pytest.approx(1.01) and target.bias.item() == pytest.approx(-1.98)
    assert source.weight.item() == 3.0


def test_sac_soft_target_by_hand():
    agent = SAC(make_config("sac", "mlp", hidden=(1, 1)), SPEC)
    zero_actor(agent.actor)  # mu = 0, log_std = 0 for every state
    linear_critic(agent.qs_targ[0], 2.0, 1.0)  # Q_targ,1 = 2 s + a
    linear_critic(agent.qs_targ[1], 1.0, 3.0)  # Q_targ,2 = s + 3 a
    b = batch(rew=[0.0, 0.0], done=[0.0, 0.0])
    noise = torch.tensor([[0.0], [1.0]])  # u = mu + sigma * noise = (0, 1)
    # log pi(a'|s') = -u^2/2 - log(2 pi)/2 - log(1 - tanh(u)^2):  u = 0: -0.9189385;  u = 1: -0.5513769
    # row 1: a' = 0, min(2, 1) = 1;                 y = 0.99 (1 - 0.2 (-0.9189385)) = 1.1719498
    # row 2: a' = tanh 1, min(4.7615942, 4.2847825) = 4.2847825;  y = 0.99 (4.2847825 + 0.2 * 0.5513769) = 4.3511073
    y = agent.compute_target(b, noise)
    assert y.tolist() == pytest.approx([1.1719498, 4.3511073], abs=1e-5)
    _, logp = agent.actor(b["next_obs"], noise=noise)
    assert logp.tolist() == pytest.approx([-HALF_LOG_2PI, -0.5513769], abs=1e-6)


def test_sac_actor_loss_by_hand_keeps_its_entropy_term():
    """L_pi = mean_B (alpha log pi(a~|s) - min_i Q_i(s, a~)) on hand numbers: an actor loss without its
    entropy term (alpha log pi) is off by 0.2 * 0.7351577 here, which only the golden run caught before."""
    agent = SAC(make_config("sac", "mlp", hidden=(1, 1)), SPEC)
    zero_actor(agent.actor)
    linear_critic(agent.qs[0], 2.0, 1.0)  # Q_1 = 2 s + a
    linear_critic(agent.qs[1], 1.0, 3.0)  # Q_2 = s + 3 a
    b = batch(rew=[0.0, 0.0], done=[0.0, 0.0])
    noise = torch.tensor([[0.0], [1.0]])  # u = (0, 1), a~ = (0, tanh 1 = 0.7615942)
    s = b["obs"][:, 0].tolist()
    q = [min(2 * s[0] + 0.0, s[0] + 0.0), min(2 * s[1] + 0.7615942, s[1] + 3 * 0.7615942)]
    logp = [-HALF_LOG_2PI, -0.5513769]
    want = sum(0.2 * lp - qi for lp, qi in zip(logp, q)) / 2
    loss, info = agent.compute_loss_pi(b, noise)
    assert loss.item() == pytest.approx(want, abs=1e-5)
    assert abs(want - sum(-qi for qi in q) / 2) > 0.07  # the entropy term is large enough to be seen
    assert info["entropy"].item() == pytest.approx(-sum(logp) / 2, abs=1e-6)
    loss.backward()  # the gradient reaches the actor through the reparameterised action and log pi
    assert all(p.grad is not None for p in agent.actor.parameters())


def test_ppo_clipped_surrogate_and_value_loss_by_hand():
    agent = PPO(make_config("ppo", "mlp", hidden=(1, 1), batch_size=2), SPEC)
    zero_actor(agent.actor)  # mean = limit * tanh(0) = 0
    zero_actor(agent.critic)
    with torch.no_grad():
        agent.log_std.zero_()
        agent.critic.net[-1].bias.fill_(2.0)  # V(s) = 2
    act = torch.tensor([[0.0], [0.0]])
    logp_new = -HALF_LOG_2PI  # log N(0; 0, 1)
    mb = {"obs": torch.tensor([[0.3], [-0.7]]), "act": act, "logp": torch.full((2,), logp_new - math.log(1.5)),
          "adv": torch.tensor([1.0, -1.0]), "ret": torch.tensor([1.0, 4.0])}
    # ratio = 1.5 for both; advantages normalised: (1, -1) / sqrt(2) = (0.7071068, -0.7071068)
    # min(1.5 * .7071, 1.2 * .7071) = 0.8485281;  min(1.5 * -.7071, 1.2 * -.7071) = -1.0606602
    # L_clip = -mean = -(-0.2121320 / 2) = 0.1060660;  both ratios are clipped
    loss, entropy, info = agent.compute_loss_pi(mb)
    assert loss.item() == pytest.approx(0.1060660, abs=1e-6)
    assert info["clip_fraction"].item() == 1.0
    assert info["approx_kl"].item() == pytest.approx((1.5 - 1) - math.log(1.5), abs=1e-6)
    assert entropy.item() == pytest.approx(0.5 * math.log(2 * math.pi * math.e), abs=1e-6)  # log_std = 0
    # L_V = ((2 - 1)^2 + (2 - 4)^2) / 2 = 2.5
    assert agent.compute_loss_v(mb).item() == pytest.approx(2.5)
