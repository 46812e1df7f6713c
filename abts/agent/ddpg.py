"""Deep Deterministic Policy Gradient (Lillicrap et al. 2015) as Dubey et al. use it, with TD3's three fixes as options.

One update, top to bottom (:meth:`DDPG.update`):

1. critic target, without gradients:
   ``next_q_value = r + γ·(1 − terminated)·target_critic(s', target_actor(s'))``
   — only a real termination cuts the bootstrap; a time-limit truncation is
   stored with ``terminated = 0`` and keeps it (see :mod:`abts.agent.replay_buffer`);
2. critic step on the mean squared error ``(critic(s, a) − next_q_value)²``;
3. actor step on ``−mean(critic(s, actor(s)))``; its gradient flows through the
   (just updated) critic to its action input and on into the actor, so the
   critic's weight gradients are neither touched nor computed;
4. soft update of both targets, ``θ' ← θ' + τ·(θ − θ')``, one ``lerp_`` per group.

The passes are written out by hand into preallocated buffers (:mod:`abts.agent.backprop`),
which at these small sizes saves autograd's per-call bookkeeping.  :meth:`DDPG.update_autograd`
is the same update through autograd, the reference the fast one is tested against.

TD3 (Fujimoto, van Hoof & Meger 2018, "Addressing Function Approximation Error
in Actor-Critic Methods") changes three things, each off by default (the paper's
DDPG):

* ``critics=2`` — clipped double Q: two critics learn from one target, the
  smaller of the two target critics' values (against DDPG's overestimation);
  the actor follows the first critic;
* ``target_noise=σ`` — target policy smoothing: the target action is
  ``clip(target_actor(s') + clip(N(0, σ²), ±target_noise_clip), −1, 1)``, so the
  critic's value is smooth in the action and the actor cannot exploit a sharp
  peak of it (the bang-bang pedal of a plain DDPG policy);
* ``policy_delay=d`` — the actor step and both soft updates run on every d-th
  update only (the critic steps every update).

One more option, not TD3's: ``pre_activation_weight=w`` adds ``w·mean(x²)`` of the
actor's pre-tanh output x to the actor loss (rlkit's ``policy_pre_activation_weight``).
A saturated tanh (|x| ≫ 1, the pedal pinned at full brake) passes almost no gradient
from the critic back to the actor, so a policy that brakes fully everywhere cannot
learn where braking less would pay; the penalty keeps x where tanh still responds.

And CAPS's two smoothness terms (Mysore et al., "Regularizing Action Policies for Smooth
Control with Reinforcement Learning", ICRA 2021): ``caps_temporal=λ_T`` adds
``λ_T·mean((π(s) − π(s'))²)`` over the minibatch's transitions, ``caps_spatial=λ_S`` adds
``λ_S·mean((π(s) − π(s̃))²)`` with s̃ the scaled input plus Gaussian noise. CAPS states them
as distances; the squares here give a gradient that vanishes as the actions meet.

The noise draws from torch's global generator, which the trainer seeds and
checkpoints, so a run stays reproducible and resumes bit for bit.

The agent works in action units [-1, 1] on raw observations (the networks scale
them, :mod:`abts.agent.actor_critic`); turning the action into throttle or brake happens in
:mod:`abts.world.vehicle`.  :class:`DDPGConfig` holds every setting of the agent;
``abts.training.config.TrainConfig.agent_config`` builds it from a training configuration.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from abts.agent.actor_critic import PAPER_HIDDEN, Actor, Critic
from abts.agent.backprop import FlatParameters, Layers, adam_step, tanh_backward
from abts.agent.replay_buffer import Batch


@dataclass(frozen=True)
class DDPGConfig:
    """What shapes the agent: networks, optimisers, the target and TD3's options (defaults: the paper's DDPG).

    ``abts.training.config.TrainConfig`` inherits these fields: each is a flag of ``abts-train``, and its
    docstring here is that flag's help and its line in docs/configuration.md.
    """

    hidden: tuple[int, ...] = PAPER_HIDDEN
    """Hidden layer sizes of actor and critic, leaky ReLU (paper: 400,200,100,200,400)."""
    actor_lr: float = 5e-5
    """Adam learning rate of the actor (paper: 5e-5)."""
    critic_lr: float = 5e-4
    """Adam learning rate of the critic (paper: 5e-4)."""
    gamma: float = 0.99
    """Discount factor γ (paper: 0.99)."""
    tau: float = 0.001
    """Soft target update factor τ (paper: 0.001). After every update, target ← (1 − τ)·target + τ·online."""
    critics: int = 1
    """Critics: 1 is DDPG (paper), 2 is TD3's clipped double Q. With 2, the target is the smaller of the two target
    critics' values."""
    target_noise: float = 0.0
    """TD3's target policy smoothing: std of the noise on the target action (paper: 0). Gaussian, in action units."""
    target_noise_clip: float = 0.5
    """Bound of the target policy noise (TD3: 0.5)."""
    policy_delay: int = 1
    """Actor and target updates run every this many critic updates (paper, DDPG: 1; TD3: 2)."""
    pre_activation_weight: float = 0.0
    """Weight of the actor's pre-activation penalty (paper: 0). Adds w·mean(x²) of the pre-tanh output to the actor
    loss, which keeps tanh out of saturation."""
    caps_temporal: float = 0.0
    """Weight λ_T of CAPS's temporal smoothness term (Mysore et al. 2021; paper: 0). Adds λ_T·mean((π(s) − π(s'))²)
    over the minibatch's transitions to the actor loss: the action changes little from one step to the next."""
    caps_spatial: float = 0.0
    """Weight λ_S of CAPS's spatial smoothness term (paper: 0). Adds λ_S·mean((π(s) − π(s̃))²), s̃ the scaled input
    plus Gaussian noise of std caps_spatial_std: nearby states get nearby actions."""
    caps_spatial_std: float = 0.05
    """Std of the spatial term's input noise, in the scaled inputs' units (ours: 0.05, a few percent of their
    range of about 1, as CAPS's σ on normalised observations)."""

    @property
    def caps(self) -> bool:
        """Whether the actor loss has a CAPS smoothness term."""
        return bool(self.caps_temporal or self.caps_spatial)

    @property
    def action_dim(self) -> int:
        """One action, the pedal in [-1, 1] (brake below 0, throttle above): not a setting."""
        return 1

    def __post_init__(self) -> None:
        if self.critics not in (1, 2):
            raise ValueError(f"critics must be 1 (DDPG) or 2 (TD3), got {self.critics}")
        if min(self.caps_temporal, self.caps_spatial) < 0 or self.caps_spatial_std <= 0:
            raise ValueError("caps_temporal and caps_spatial must be ≥ 0 and caps_spatial_std > 0")


def soft_update(targets: list[torch.Tensor], sources: list[torch.Tensor], tau: float) -> None:
    """Polyak averaging, θ' ← θ' + τ·(θ − θ'), over matching parameter lists (one fused foreach call)."""
    with torch.no_grad():
        torch._foreach_lerp_(targets, sources, tau)


def _adam(param: nn.Parameter, lr: float) -> torch.optim.Adam:
    # The fused CPU kernel does the same arithmetic as the default loop, in one call instead of one per tensor.
    try:
        return torch.optim.Adam([param], lr=lr, fused=True)
    except (RuntimeError, TypeError):  # a torch build without the fused CPU Adam
        return torch.optim.Adam([param], lr=lr)


class DDPG:
    """The agent: actor, one or two critics, their targets and optimisers, and :meth:`update`.

    ``obs_scale``: the per-input divisor the networks apply to the raw observation (it is saved with them).
    The parameters of each group (actor, critics, target actor, target critics) live in one flat tensor
    (:class:`abts.agent.backprop.FlatParameters`): one Adam call and one soft-update call per group.
    """

    def __init__(self, obs_scale, config: DDPGConfig = DDPGConfig(), batch_size: int = 16):
        self.config = c = config
        self.actor = Actor(obs_scale, c.hidden, c.action_dim)
        self.critic = Critic(obs_scale, c.hidden, c.action_dim)
        # The second critic is built after the first: the actor and first critic of critics=1 and of critics=2
        # start from the same weights for one torch seed.
        self.critic2 = Critic(obs_scale, c.hidden, c.action_dim) if c.critics == 2 else None
        self.target_actor = copy.deepcopy(self.actor).requires_grad_(False)
        self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.target_critic2 = copy.deepcopy(self.critic2).requires_grad_(False) if self.critic2 is not None else None
        self._actor_flat = FlatParameters(self.actor)
        # One Adam over both critics on the summed loss is two independent Adams: its update is elementwise.
        self._critic_flat = FlatParameters(self.critic, self.critic2)
        self._target_actor_flat = FlatParameters(self.target_actor)
        self._target_critic_flat = FlatParameters(self.target_critic, self.target_critic2)
        self.actor_optimizer = _adam(self._actor_flat.parameter, c.actor_lr)
        self.critic_optimizer = _adam(self._critic_flat.parameter, c.critic_lr)
        # act() on one observation: the actor's forward by hand, as the update's passes (same kernels as module(x))
        self._act_pass = Layers(self._actor_flat, 0, len(c.hidden) + 1, torch.empty(1, self.actor.obs_dim))
        self._act_output = torch.empty(1, c.action_dim)
        # Losses are summed on the tensor side: reading them every update would cost a sync per step.
        self.loss_sums = torch.zeros(2)
        self.updates_since_read = 0
        self.actor_updates_since_read = 0
        self.updates_done = 0  # critic updates so far: the policy delay counts them (saved in the state)
        self._buffers(batch_size)

    def _buffers(self, batch_size: int) -> None:
        """The hand-written passes and their inputs, at one batch size (:meth:`update` rebuilds them for another)."""
        n, obs_dim, layers = batch_size, self.actor.obs_dim, len(self.config.hidden) + 1
        self._batch_size = n
        # Critic inputs [obs / obs_scale, action]; the actors read the first columns in place.
        self._input = torch.empty(n, obs_dim + self.config.action_dim)
        self._next_input = torch.empty(n, obs_dim + self.config.action_dim)
        self._obs_columns = slice(0, obs_dim)
        self._action_columns = slice(obs_dim, obs_dim + self.config.action_dim)
        self._obs_in, self._action_in = self._input[:, self._obs_columns], self._input[:, self._action_columns]
        self._next_obs_in = self._next_input[:, self._obs_columns]
        self._next_action_in = self._next_input[:, self._action_columns]
        self._actor_pass = Layers(self._actor_flat, 0, layers, self._obs_in)
        if self.config.caps:  # CAPS: the actor on [s; s'; s + noise] in one pass, its gradients summed over all rows
            self._caps_in = torch.empty(3 * n, obs_dim)
            self._caps_pass = Layers(self._actor_flat, 0, layers, self._caps_in)
            self._caps_grad = torch.empty(3 * n, self.config.action_dim)
            self._caps_pre_grad = torch.empty(3 * n, self.config.action_dim)
        self._target_actor_pass = Layers(self._target_actor_flat, 0, layers, self._next_obs_in)
        self._critic_passes = [Layers(self._critic_flat, i * layers, layers, self._input) for i in range(self.config.critics)]
        self._target_critic_passes = [
            Layers(self._target_critic_flat, i * layers, layers, self._next_input) for i in range(self.config.critics)
        ]
        self._bootstrap = torch.empty(n, 1)  # γ·(1 − terminated)
        self._next_q_value = torch.empty(n, 1)
        self._error = torch.empty(n, 1)
        self._q_grad = torch.empty(n, 1)
        self._mean_grad = torch.full((n, 1), -1.0 / n)  # d(−mean q)/dq
        self._noise = torch.empty(n, self.config.action_dim)
        self._pre_grad = torch.empty(n, self.config.action_dim)
        # views the update reads every call, made once (a view costs about as much as a small op)
        self._error_flat = self._error.view(-1)
        self._pre = self._actor_pass.outputs[-1]
        self._pre_flat = self._pre.view(-1)
        self._actor_loss_sum, self._critic_loss_sum = self.loss_sums[:1], self.loss_sums[1:]

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Greedy action μ(s) for one raw observation (shape (obs_dim,)) or a batch (N, obs_dim)."""
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim == 1 or len(obs) == 1:  # one row, the trainer's every step: the hand-written forward
            # inference mode: the same kernels as no_grad with less dispatch per op (every tensor here is made
            # outside it, and the action leaves as a NumPy copy)
            with torch.inference_mode():
                torch.div(torch.from_numpy(obs.reshape(1, -1)), self.actor.obs_scale, out=self._act_pass.inputs)
                action = torch.tanh(self._act_pass.forward(), out=self._act_output).numpy().copy()
            return action[0] if obs.ndim == 1 else action
        with torch.no_grad():
            return self.actor(torch.from_numpy(obs)).numpy()

    # -- the update by hand (the path training takes) --

    def update(self, batch: Batch) -> None:
        """One update, forward and backward passes written out (:mod:`abts.agent.backprop`); the same maths as
        :meth:`update_autograd`.

        It runs in inference mode: the same kernels on the same operands as under ``no_grad``, with less dispatch
        per op (about a tenth of the passes' ~130 small ops' overhead).  Every tensor it writes is made outside
        inference mode (the buffers, the Adam state), so autograd, ``state_dict`` and checkpoints see plain tensors.
        """
        n = len(batch.rewards)
        if n != self._batch_size:
            self._buffers(n)
        with torch.inference_mode():
            self._update(batch, n)

    def _update(self, batch: Batch, n: int) -> None:
        c = self.config
        # 1. the critic target
        torch.div(batch.next_obs, self.actor.obs_scale, out=self._next_obs_in)
        next_action = torch.tanh(self._target_actor_pass.forward(), out=self._next_action_in)
        if c.target_noise > 0:
            noise = torch.randn(self._noise.shape, out=self._noise)
            noise.mul_(c.target_noise).clamp_(-c.target_noise_clip, c.target_noise_clip)
            next_action.add_(noise).clamp_(-1.0, 1.0)
        next_value = self._target_critic_passes[0].forward()
        for target in self._target_critic_passes[1:]:
            next_value = torch.minimum(next_value, target.forward())
        torch.mul(batch.terminated, -c.gamma, out=self._bootstrap).add_(c.gamma)
        next_q_value = torch.addcmul(batch.rewards, self._bootstrap, next_value, out=self._next_q_value)
        # 2. the critic step on the mean squared error (both critics' losses summed)
        torch.div(batch.obs, self.actor.obs_scale, out=self._obs_in)
        self._action_in.copy_(batch.actions)
        flat = self._error_flat
        for critic in self._critic_passes:
            error = torch.sub(critic.forward(), next_q_value, out=self._error)
            self._critic_loss_sum.add_(torch.dot(flat, flat), alpha=1.0 / n)
            critic.backward(torch.mul(error, 2.0 / n, out=self._q_grad))
        adam_step(self.critic_optimizer)
        self.updates_done += 1
        self.updates_since_read += 1
        if self.updates_done % c.policy_delay:
            return
        # 3. the actor step on −mean(critic(s, actor(s))), through the (updated) first critic
        if c.caps:
            self._caps_actor_step(n)
        else:
            pre = self._actor_pass.forward()
            action = torch.tanh(pre, out=self._action_in)
            critic = self._critic_passes[0]
            self._actor_loss_sum.sub_(critic.forward().sum(), alpha=1.0 / n)
            action_grad = critic.backward(self._mean_grad, weights=False, input_columns=self._action_columns)
            pre_grad = tanh_backward(action_grad, action, self._pre_grad)
            self._add_pre_activation_term(pre, pre_grad, self._pre_flat)
            self._actor_pass.backward(pre_grad)
        adam_step(self.actor_optimizer)
        # 4. the soft updates of both targets
        self._target_actor_flat.data.lerp_(self._actor_flat.data, c.tau)
        self._target_critic_flat.data.lerp_(self._critic_flat.data, c.tau)
        self.actor_updates_since_read += 1

    def _add_pre_activation_term(self, pre: torch.Tensor, pre_grad: torch.Tensor, flat: torch.Tensor) -> None:
        """w·mean(x²) of the pre-tanh outputs ``pre`` into the loss sum, and its gradient into ``pre_grad``."""
        w = self.config.pre_activation_weight
        if w:
            self._actor_loss_sum.add_(torch.dot(flat, flat), alpha=w / pre.numel())
            pre_grad.add_(pre, alpha=2.0 * w / pre.numel())

    def _caps_actor_step(self, n: int) -> None:
        """The actor's gradient with CAPS's terms: one pass over the rows [s; s'; s̃] (s̃ = s + noise), then the
        critic's gradient on the first n rows and each term's ±2λ·(π(s) − π(·))/n on its pair of row blocks."""
        c = self.config
        rows = self._caps_in
        rows[:n].copy_(self._obs_in)
        rows[n : 2 * n].copy_(self._next_obs_in)
        if c.caps_spatial:
            torch.randn(self._obs_in.shape, out=rows[2 * n :]).mul_(c.caps_spatial_std).add_(self._obs_in)
        else:
            rows[2 * n :].copy_(self._obs_in)  # unused: its term has weight 0
        pre_all = self._caps_pass.forward()
        action_all = torch.tanh(pre_all)
        self._action_in.copy_(action_all[:n])
        critic = self._critic_passes[0]
        self._actor_loss_sum.sub_(critic.forward().sum(), alpha=1.0 / n)
        grad = self._caps_grad
        grad[:n] = critic.backward(self._mean_grad, weights=False, input_columns=self._action_columns)
        grad[n:].zero_()
        for weight, block in ((c.caps_temporal, slice(n, 2 * n)), (c.caps_spatial, slice(2 * n, 3 * n))):
            if weight:
                gap = action_all[:n] - action_all[block]
                self._actor_loss_sum.add_(torch.dot(gap.view(-1), gap.view(-1)), alpha=weight / gap.numel())
                grad[:n].add_(gap, alpha=2.0 * weight / gap.numel())
                grad[block].sub_(gap, alpha=2.0 * weight / gap.numel())
        pre_grad = tanh_backward(grad, action_all, self._caps_pre_grad)
        self._add_pre_activation_term(pre_all[:n], pre_grad[:n], pre_all[:n].reshape(-1))
        self._caps_pass.backward(pre_grad)

    # -- the same update through autograd (the reference the hand-written one is tested against) --

    @torch.no_grad()
    def _autograd_next_q_value(self, batch: Batch) -> torch.Tensor:
        c = self.config
        next_actions = self.target_actor(batch.next_obs)
        if c.target_noise > 0:
            noise = (torch.randn_like(next_actions) * c.target_noise).clamp_(-c.target_noise_clip, c.target_noise_clip)
            next_actions = (next_actions + noise).clamp_(-1.0, 1.0)
        next_value = self.target_critic(batch.next_obs, next_actions)
        if self.target_critic2 is not None:
            next_value = torch.minimum(next_value, self.target_critic2(batch.next_obs, next_actions))
        return batch.rewards + c.gamma * (1.0 - batch.terminated) * next_value

    @staticmethod
    def _gradients_into(flat: FlatParameters, loss: torch.Tensor, modules: tuple) -> None:
        params = [p for m in modules if m is not None for p in m.parameters()]
        grads = torch.autograd.grad(loss, params)
        with torch.no_grad():
            flat.grad.copy_(flat.pack(list(grads)))

    def update_autograd(self, batch: Batch) -> None:
        """:meth:`update` through autograd and ``nn.Module`` calls: slower, and the plain statement of the maths."""
        c = self.config
        next_q_value = self._autograd_next_q_value(batch)
        critic_loss = nn.functional.mse_loss(self.critic(batch.obs, batch.actions), next_q_value)
        if self.critic2 is not None:
            critic_loss = critic_loss + nn.functional.mse_loss(self.critic2(batch.obs, batch.actions), next_q_value)
        self._gradients_into(self._critic_flat, critic_loss, (self.critic, self.critic2))
        self.critic_optimizer.step()
        self.updates_done += 1
        with torch.no_grad():
            self.loss_sums[1] += critic_loss.detach()
        self.updates_since_read += 1
        if self.updates_done % c.policy_delay:
            return

        pre = self.actor.pre_activation(batch.obs)
        action = torch.tanh(pre)
        actor_loss = -self.critic(batch.obs, action).mean()
        if c.caps_temporal:
            actor_loss = actor_loss + c.caps_temporal * (action - self.actor(batch.next_obs)).square().mean()
        if c.caps_spatial:
            noise = torch.randn_like(batch.obs) * c.caps_spatial_std * self.actor.obs_scale  # σ in the scaled inputs
            actor_loss = actor_loss + c.caps_spatial * (action - self.actor(batch.obs + noise)).square().mean()
        if c.pre_activation_weight:
            actor_loss = actor_loss + c.pre_activation_weight * pre.square().mean()
        self._gradients_into(self._actor_flat, actor_loss, (self.actor,))
        self.actor_optimizer.step()

        soft_update(
            [self._target_actor_flat.data, self._target_critic_flat.data],
            [self._actor_flat.data, self._critic_flat.data],
            c.tau,
        )
        with torch.no_grad():
            self.loss_sums[0] += actor_loss.detach()
        self.actor_updates_since_read += 1

    def read_losses(self) -> tuple[float, float]:
        """Mean (actor_loss, critic_loss) since the last read, over the updates that computed each; NaN if none ran.

        With two critics the critic loss is the sum of both critics' losses.
        """
        sums = self.loss_sums.tolist()
        actor = sums[0] / self.actor_updates_since_read if self.actor_updates_since_read else float("nan")
        critic = sums[1] / self.updates_since_read if self.updates_since_read else float("nan")
        self.loss_sums.zero_()
        self.updates_since_read = self.actor_updates_since_read = 0
        return actor, critic

    def network_names(self) -> tuple[str, ...]:
        names = ("actor", "critic", "target_actor", "target_critic")
        return names if self.critic2 is None else (*names, "critic2", "target_critic2")

    def state_dict(self) -> dict:
        return {
            **{name: getattr(self, name).state_dict() for name in self.network_names()},
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
            "updates_done": self.updates_done,
        }

    def load_networks(self, state: dict) -> None:
        """Take the actor, the critics and their targets from another agent's :meth:`state_dict`; the
        optimisers and the update count stay this agent's (a fine-tune starts them afresh).

        Raises ``KeyError`` or ``RuntimeError`` (torch's) where the networks do not fit.
        """
        for name in self.network_names():
            getattr(self, name).load_state_dict(state[name])

    def load_state_dict(self, state: dict) -> None:
        self.load_networks(state)
        self.updates_done = int(state["updates_done"])
        # Optimizer.load_state_dict keeps the given tensors (no copy when dtype and device match):
        # copy them so that this agent never shares Adam moments with the state's owner.
        for name in ("actor_optimizer", "critic_optimizer"):
            getattr(self, name).load_state_dict(copy.deepcopy(state[name]))
