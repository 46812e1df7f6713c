"""The DDPG update against a straightforward reference, term by term."""

from __future__ import annotations

import copy

import pytest
import torch
from flat_state import per_parameter_adam_state

from abts.agent.ddpg import DDPG, DDPGConfig
from abts.agent.replay_buffer import Batch

OBS = 6
HIDDEN = (8, 8)
SCALE = [1.0] * OBS  # the networks divide by it: ones keep the reference updates' inputs as they are


def agent(seed=0, gamma=0.9, tau=0.1):
    torch.manual_seed(seed)
    return DDPG(SCALE, DDPGConfig(hidden=HIDDEN, actor_lr=1e-2, critic_lr=1e-2, gamma=gamma, tau=tau))


def batch(terminated: float, seed=1, n=5) -> Batch:
    g = torch.Generator().manual_seed(seed)
    return Batch(
        torch.randn(n, OBS, generator=g),
        torch.rand(n, 1, generator=g) * 2 - 1,
        torch.randn(n, 1, generator=g),
        torch.randn(n, OBS, generator=g),
        torch.full((n, 1), terminated),
    )


def params(module):
    return [p.detach().clone() for p in module.parameters()]


def assert_same(a, b, **kw):
    for x, y in zip(a, b, strict=True):
        torch.testing.assert_close(x, y, **kw)


def reference_update(ag: DDPG, b: Batch):
    """CleanRL's update written plainly, on deep copies; returns (actor, critic, target_actor, target_critic)."""
    actor, critic = copy.deepcopy(ag.actor), copy.deepcopy(ag.critic)
    target_actor, target_critic = copy.deepcopy(ag.target_actor), copy.deepcopy(ag.target_critic)
    actor_opt = torch.optim.Adam(actor.parameters(), lr=1e-2)
    critic_opt = torch.optim.Adam(critic.parameters(), lr=1e-2)
    actor_opt.load_state_dict(per_parameter_adam_state(ag.actor_optimizer, ag._actor_flat))
    critic_opt.load_state_dict(per_parameter_adam_state(ag.critic_optimizer, ag._critic_flat))
    with torch.no_grad():
        target = (
            b.rewards.flatten()
            + ag.config.gamma * (1 - b.terminated.flatten()) * target_critic(b.next_obs, target_actor(b.next_obs)).flatten()
        )
    loss = ((critic(b.obs, b.actions).flatten() - target) ** 2).mean()
    critic_opt.zero_grad()
    loss.backward()
    critic_opt.step()
    actor_loss = -critic(b.obs, actor(b.obs)).mean()
    actor_opt.zero_grad()
    actor_loss.backward()
    actor_opt.step()
    with torch.no_grad():
        for t, p in zip(target_actor.parameters(), actor.parameters()):
            t.copy_(ag.config.tau * p + (1 - ag.config.tau) * t)
        for t, p in zip(target_critic.parameters(), critic.parameters()):
            t.copy_(ag.config.tau * p + (1 - ag.config.tau) * t)
    return actor, critic, target_actor, target_critic


def test_several_updates_match_the_reference():
    ag = agent()
    # make the targets differ from the online nets, so the soft update and the target are both exercised
    with torch.no_grad():
        for p in ag.target_critic.parameters():
            p.mul_(0.5)
    for step in range(4):
        b = batch(terminated=float(step % 2), seed=step)
        ref = reference_update(ag, b)
        ag.update(b)
        for ours, theirs in zip((ag.actor, ag.critic, ag.target_actor, ag.target_critic), ref):
            assert_same(params(ours), params(theirs), rtol=1e-5, atol=1e-6)


def test_termination_cuts_the_target_and_truncation_bootstraps():
    def critic_after(b):
        ag = agent()
        ag.update(b)
        return params(ag.critic)

    terminal, other_next = batch(1.0), batch(1.0)
    other_next.next_obs = other_next.next_obs + 10.0
    # terminated: next_q_value = r, whatever s' is
    assert_same(critic_after(terminal), critic_after(other_next))
    # not terminated (a time-limit truncation is stored this way): s' matters through the bootstrap
    boot, boot_other = batch(0.0), batch(0.0)
    boot_other.next_obs = boot_other.next_obs + 10.0
    changed = [not torch.allclose(a, b) for a, b in zip(critic_after(boot), critic_after(boot_other))]
    assert any(changed)


def test_target_with_termination_is_the_reward():
    ag = agent(gamma=0.9)
    b = batch(1.0)
    critic = copy.deepcopy(ag.critic)
    opt = torch.optim.Adam(critic.parameters(), lr=1e-2)
    loss = ((critic(b.obs, b.actions) - b.rewards) ** 2).mean()
    loss.backward()
    opt.step()
    ag.update(b)
    assert_same(params(ag.critic), params(critic))
    assert ag.read_losses()[1] == pytest.approx(loss.item(), rel=1e-6)


def test_soft_update_is_a_tau_step_towards_the_online_weights():
    ag = agent(tau=0.25)
    before = params(ag.target_actor) + params(ag.target_critic)
    with torch.no_grad():
        for p in ag.target_actor.parameters():
            p.add_(1.0)
    before = params(ag.target_actor) + params(ag.target_critic)
    ag.update(batch(0.0))
    online = params(ag.actor) + params(ag.critic)
    after = params(ag.target_actor) + params(ag.target_critic)
    for old, new, theta in zip(before, after, online):
        torch.testing.assert_close(new, 0.75 * old + 0.25 * theta)


def test_gradients_flow_only_where_they_should():
    ag, fresh = agent(), agent()
    b = batch(0.0)
    ag.update(b)
    # critic: its gradient is the critic loss's alone (the actor loss added nothing to it)
    with torch.no_grad():
        target = b.rewards + 0.9 * fresh.target_critic(b.next_obs, fresh.target_actor(b.next_obs))
    ((fresh.critic(b.obs, b.actions) - target) ** 2).mean().backward()
    assert_same([p.grad for p in ag.critic.parameters()], [p.grad for p in fresh.critic.parameters()])
    # actor: its gradient is that of -Q(s, μ(s)) through the updated critic (the critic loss added nothing)
    probe_actor = copy.deepcopy(fresh.actor)
    probe_actor.zero_grad()
    (-ag.critic(b.obs, probe_actor(b.obs)).mean()).backward()
    assert_same([p.grad for p in ag.actor.parameters()], [p.grad for p in probe_actor.parameters()])
    # targets take no gradient at all
    assert all(p.grad is None and not p.requires_grad for p in ag.target_actor.parameters())
    assert all(p.grad is None and not p.requires_grad for p in ag.target_critic.parameters())


def test_critic_step_does_not_move_the_actor():
    """The critic loss is computed from target networks only: freezing the actor's optimiser leaves it unchanged."""
    ag = agent()
    for group in ag.actor_optimizer.param_groups:
        group["lr"] = 0.0
    actor_before = params(ag.actor)
    ag.update(batch(0.0))
    assert_same(params(ag.actor), actor_before)
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in ag.actor.parameters())


def test_state_dict_round_trip():
    a, b = agent(seed=0), agent(seed=1)
    a.update(batch(0.0))
    b.load_state_dict(a.state_dict())
    a.update(batch(0.0, seed=5))
    b.update(batch(0.0, seed=5))
    assert_same(params(a.actor), params(b.actor))
    assert_same(params(a.target_critic), params(b.target_critic))


def td3_agent(seed=0, target_noise=0.2, policy_delay=2):
    torch.manual_seed(seed)
    return DDPG(
        SCALE,
        DDPGConfig(
            hidden=HIDDEN,
            actor_lr=1e-2,
            critic_lr=1e-2,
            gamma=0.9,
            tau=0.1,
            critics=2,
            target_noise=target_noise,
            target_noise_clip=0.5,
            policy_delay=policy_delay,
        ),
    )


def reference_td3_update(ag: DDPG, b: Batch, update_actor: bool):
    """Fujimoto et al.'s TD3 update written plainly, on deep copies (the noise drawn from the same torch generator)."""
    nets = {
        n: copy.deepcopy(getattr(ag, n))
        for n in ("actor", "critic", "critic2", "target_actor", "target_critic", "target_critic2")
    }
    actor_opt = torch.optim.Adam(nets["actor"].parameters(), lr=1e-2)
    critic_opt = torch.optim.Adam([*nets["critic"].parameters(), *nets["critic2"].parameters()], lr=1e-2)
    actor_opt.load_state_dict(per_parameter_adam_state(ag.actor_optimizer, ag._actor_flat))
    critic_opt.load_state_dict(per_parameter_adam_state(ag.critic_optimizer, ag._critic_flat))
    with torch.no_grad():
        noise = (torch.randn_like(b.actions) * ag.config.target_noise).clamp(-0.5, 0.5)
        a2 = (nets["target_actor"](b.next_obs) + noise).clamp(-1, 1)
        q_next = torch.min(nets["target_critic"](b.next_obs, a2), nets["target_critic2"](b.next_obs, a2))
        target = b.rewards + ag.config.gamma * (1 - b.terminated) * q_next
    loss = ((nets["critic"](b.obs, b.actions) - target) ** 2).mean() + (
        (nets["critic2"](b.obs, b.actions) - target) ** 2
    ).mean()
    critic_opt.zero_grad()
    loss.backward()
    critic_opt.step()
    if update_actor:
        actor_loss = -nets["critic"](b.obs, nets["actor"](b.obs)).mean()
        actor_opt.zero_grad()
        actor_loss.backward()
        actor_opt.step()
        with torch.no_grad():
            for target_name, online in (("target_actor", "actor"), ("target_critic", "critic"), ("target_critic2", "critic2")):
                for t, p in zip(nets[target_name].parameters(), nets[online].parameters()):
                    t.copy_(ag.config.tau * p + (1 - ag.config.tau) * t)
    return nets


def test_td3_updates_match_the_reference():
    ag = td3_agent()
    with torch.no_grad():
        for p in ag.target_critic2.parameters():
            p.mul_(0.5)  # the two target critics differ, so the minimum picks from both
    for step in range(4):
        b = batch(terminated=float(step % 2), seed=step)
        rng = torch.get_rng_state()
        ref = reference_td3_update(ag, b, update_actor=step % 2 == 1)
        torch.set_rng_state(rng)  # the agent draws the same target noise
        ag.update(b)
        for name, net in ref.items():
            assert_same(params(getattr(ag, name)), params(net), rtol=1e-5, atol=1e-6)


def test_policy_delay_holds_the_actor_and_targets():
    ag = td3_agent(target_noise=0.0, policy_delay=3)
    before = {n: params(getattr(ag, n)) for n in ("actor", "target_actor", "target_critic", "target_critic2")}
    for step in range(2):
        ag.update(batch(0.0, seed=step))
    for name, old in before.items():
        assert_same(params(getattr(ag, name)), old)
    ag.update(batch(0.0, seed=2))
    assert not torch.allclose(params(ag.actor)[0], before["actor"][0])


def test_td3_losses_are_averaged_over_the_updates_that_made_them():
    ag = td3_agent(policy_delay=2)
    ag.update(batch(0.0, seed=0))
    actor_loss, critic_loss = ag.read_losses()
    assert actor_loss != actor_loss and critic_loss == critic_loss  # no actor step yet: NaN; the critic stepped
    ag.update(batch(0.0, seed=1))
    ag.update(batch(0.0, seed=2))
    actor_loss, critic_loss = ag.read_losses()
    assert actor_loss == actor_loss and critic_loss == critic_loss


def test_td3_state_dict_round_trip_continues_the_delay():
    a, b = td3_agent(seed=0), td3_agent(seed=1)
    a.update(batch(0.0))
    b.load_state_dict(a.state_dict())
    assert b.updates_done == 1
    rng = torch.get_rng_state()
    a.update(batch(0.0, seed=5))
    torch.set_rng_state(rng)
    b.update(batch(0.0, seed=5))
    for name in ("actor", "critic2", "target_critic2"):
        assert_same(params(getattr(a, name)), params(getattr(b, name)))


def test_pre_activation_penalty_is_added_to_the_actor_loss():
    plain = agent()
    torch.manual_seed(0)
    penalised = DDPG(
        SCALE, DDPGConfig(hidden=HIDDEN, actor_lr=1e-2, critic_lr=1e-2, gamma=0.9, tau=0.1, pre_activation_weight=0.5)
    )
    b = batch(0.0)
    plain.update(b)
    penalised.update(b)
    assert_same(params(plain.critic), params(penalised.critic))  # the critic step is the same
    probe = copy.deepcopy(agent().actor)  # the actor before the update
    pre = probe.pre_activation(b.obs)
    loss = -penalised.critic(b.obs, torch.tanh(pre)).mean() + 0.5 * (pre**2).mean()
    assert penalised.read_losses()[0] == pytest.approx(loss.item(), rel=1e-5)
    assert not torch.allclose(params(plain.actor)[0], params(penalised.actor)[0])
