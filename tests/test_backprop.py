"""The hand-written update (abts.agent.backprop) against the autograd update it replaces, at the paper's sizes."""

from __future__ import annotations

import copy

import pytest
import torch

from abts.agent.ddpg import DDPG, DDPGConfig
from abts.agent.replay_buffer import Batch

OBS = 40  # the paper's observation: 10 steps × 4 values
N = 16  # the paper's minibatch
SCALE = [30.0, 30.0, 20.0, 20.0] * 10
PAPER = DDPGConfig()
TD3 = DDPGConfig(critics=2, target_noise=0.2, target_noise_clip=0.5, policy_delay=2, pre_activation_weight=0.01)
CAPS = DDPGConfig(critics=2, target_noise=0.2, policy_delay=1, pre_activation_weight=0.01, caps_temporal=0.5, caps_spatial=0.3)
TEMPORAL = DDPGConfig(caps_temporal=1.0)
# float32 sums in another order: one update's weights agree to ~1e-8 (actor) and ~1e-6 (critic)
TOLERANCE = dict(rtol=1e-4, atol=1e-5)


def make_agent(config: DDPGConfig, seed: int = 0) -> DDPG:
    torch.manual_seed(seed)
    return DDPG(SCALE, config)


def minibatch(g: torch.Generator, n: int = N) -> Batch:
    obs = torch.randn(n, OBS, generator=g) * torch.tensor(SCALE)
    return Batch(
        obs,
        torch.rand(n, 1, generator=g) * 2 - 1,
        torch.randn(n, 1, generator=g),
        obs + torch.randn(n, OBS, generator=g),
        (torch.rand(n, 1, generator=g) < 0.1).float(),
    )


def weights(agent: DDPG) -> dict[str, torch.Tensor]:
    return {
        name: torch.cat([p.detach().reshape(-1) for p in getattr(agent, name).parameters()]) for name in agent.network_names()
    }


def moments(agent: DDPG) -> list[torch.Tensor]:
    return [
        state[key]
        for opt in (agent.actor_optimizer, agent.critic_optimizer)
        for state in opt.state.values()
        for key in ("exp_avg", "exp_avg_sq")
    ]


def assert_close(a: DDPG, b: DDPG, **tolerance) -> None:
    for name, value in weights(a).items():
        torch.testing.assert_close(
            value, weights(b)[name], **(tolerance or TOLERANCE), msg=lambda m, name=name: f"{name}: {m}"
        )


@pytest.mark.parametrize("config", [PAPER, TD3, CAPS, TEMPORAL], ids=["paper", "td3", "caps", "caps-temporal"])
def test_each_update_matches_autograd_from_the_same_state(config):
    """300 updates; before each, the reference takes the hand-written agent's whole state, so each
    comparison is one update's (free-running, float rounding grows chaotically; see the next test)."""
    fast, reference = make_agent(config), make_agent(config, seed=1)
    g = torch.Generator().manual_seed(0)
    for step in range(300):
        batch = minibatch(g)
        reference.load_state_dict(fast.state_dict())
        rng = torch.get_rng_state()  # both draw the same target noise
        fast.update(batch)
        torch.set_rng_state(rng)
        reference.update_autograd(batch)
        assert fast.updates_done == reference.updates_done == step + 1
        assert_close(fast, reference)
        for x, y in zip(moments(fast), moments(reference), strict=True):
            torch.testing.assert_close(x, y, rtol=1e-3, atol=1e-9)
        fast_losses, reference_losses = fast.read_losses(), reference.read_losses()
        assert fast_losses == pytest.approx(reference_losses, rel=1e-4, abs=1e-6, nan_ok=True)


def test_free_running_updates_stay_with_autograd():
    """Two agents apart for 150 paper updates: the rounding differences stay at float32's level."""
    fast, reference = make_agent(PAPER), make_agent(PAPER)
    g = torch.Generator().manual_seed(3)
    for _ in range(150):
        batch = minibatch(g)
        fast.update(batch)
        reference.update_autograd(batch)
    assert_close(fast, reference, rtol=1e-3, atol=1e-4)
    assert fast.read_losses() == pytest.approx(reference.read_losses(), rel=1e-4)


@pytest.mark.parametrize("config", [PAPER, TD3], ids=["paper", "td3"])
def test_resume_continues_bit_for_bit(config):
    """The state after k updates, loaded into a fresh agent, gives the same next updates as never stopping."""
    run, g = make_agent(config), torch.Generator().manual_seed(5)
    batches = [minibatch(g) for _ in range(20)]
    for batch in batches[:10]:
        run.update(batch)
    saved, rng = copy.deepcopy(run.state_dict()), torch.get_rng_state()
    for batch in batches[10:]:
        run.update(batch)
    resumed = make_agent(config, seed=9)
    resumed.load_state_dict(saved)
    torch.set_rng_state(rng)
    for batch in batches[10:]:
        resumed.update(batch)
    assert_close(run, resumed, rtol=0, atol=0)


def test_a_run_is_deterministic():
    a, b = make_agent(TD3), make_agent(TD3)
    for agent in (a, b):
        torch.manual_seed(7)
        g = torch.Generator().manual_seed(2)
        for _ in range(10):
            agent.update(minibatch(g))
    assert_close(a, b, rtol=0, atol=0)


def test_other_minibatch_sizes_rebuild_the_buffers():
    fast, reference = make_agent(PAPER), make_agent(PAPER)
    g = torch.Generator().manual_seed(4)
    for n in (16, 5, 16):
        batch = minibatch(g, n)
        fast.update(batch)
        reference.update_autograd(batch)
    assert_close(fast, reference)


def test_modules_see_the_flat_parameters():
    """Policy files, act() and state_dict read the nn.Linear modules: they must be views of what update() steps."""
    agent = make_agent(PAPER)
    before = agent.act(SCALE)
    agent.update(minibatch(torch.Generator().manual_seed(8)))
    assert not (agent.act(SCALE) == before).all()
    layer = agent.actor.net[0]
    assert layer.weight.data_ptr() == agent._actor_flat.weights[0].data_ptr()
    assert layer.weight.shape == (PAPER.hidden[0], OBS)


def test_act_on_one_observation_is_the_actor_module():
    """The trainer's per-step act() runs the hand-written forward; policy files run the module: the same numbers."""
    agent, g = make_agent(PAPER), torch.Generator().manual_seed(9)
    for _ in range(3):
        agent.update(minibatch(g))
        obs = minibatch(g).obs[0]
        with torch.no_grad():
            expected = agent.actor(obs[None]).numpy()[0]
        assert (agent.act(obs.numpy()) == expected).all()
        assert (agent.act(obs.numpy()[None]) == expected[None]).all()
