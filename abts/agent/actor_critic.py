"""Actor and critic of the paper: fully connected, leaky ReLU, hidden 400-200-100-200-400.

Both take the raw observation (metres, m/s) and divide it by ``obs_scale`` first, a
buffer of the module (as CleanRL keeps ``action_scale`` in its actor): the scale is
saved with the weights, so a network can never meet an observation scaled otherwise
than the one it learned on.
"""

from __future__ import annotations

import torch
from torch import nn

PAPER_HIDDEN = (400, 200, 100, 200, 400)


def mlp(inputs: int, hidden: tuple[int, ...], outputs: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    width = inputs
    for size in hidden:
        layers += [nn.Linear(width, size), nn.LeakyReLU()]
        width = size
    layers.append(nn.Linear(width, outputs))
    return nn.Sequential(*layers)


def _scale_buffer(obs_scale) -> torch.Tensor:
    return torch.as_tensor(obs_scale, dtype=torch.float32).reshape(-1).clone()


class Actor(nn.Module):
    """μ(s): raw observation → action in [-1, 1] (tanh output)."""

    def __init__(self, obs_scale, hidden: tuple[int, ...] = PAPER_HIDDEN, action_dim: int = 1):
        super().__init__()
        self.register_buffer("obs_scale", _scale_buffer(obs_scale))
        self.net = mlp(self.obs_scale.numel(), tuple(hidden), action_dim)

    @property
    def obs_dim(self) -> int:
        return self.obs_scale.numel()

    @property
    def hidden(self) -> list[int]:
        return [layer.out_features for layer in self.net if isinstance(layer, nn.Linear)][:-1]

    def pre_activation(self, obs: torch.Tensor) -> torch.Tensor:
        """The output before tanh (the pre-activation penalty of :mod:`abts.agent.ddpg` reads it)."""
        return self.net(obs / self.obs_scale)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.pre_activation(obs))


class Critic(nn.Module):
    """Q(s, a): the scaled observation and the action concatenated at the input, linear output."""

    def __init__(self, obs_scale, hidden: tuple[int, ...] = PAPER_HIDDEN, action_dim: int = 1):
        super().__init__()
        self.register_buffer("obs_scale", _scale_buffer(obs_scale))
        self.net = mlp(self.obs_scale.numel() + action_dim, tuple(hidden), 1)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs / self.obs_scale, action], dim=-1))
