"""Replay buffer: preallocated arrays, a ring index, minibatches drawn with a seeded generator.

The arrays are NumPy, and torch tensors share their memory, so adding a
transition is a row copy and sampling is one ``index_select`` per field into
preallocated minibatch tensors: no Python loop and no allocation per update.

``terminated`` is stored apart from truncation: a transition cut by the time
limit is stored with ``terminated = 0`` so the critic target still bootstraps
through it (SB3's ``handle_timeout_termination``; Pardo et al. 2018, "Time
Limits in Reinforcement Learning").  Truncation is not needed by the update
and is therefore not stored.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass
class Batch:
    """A minibatch as torch tensors of shape (batch, ·); reused between samples."""

    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor


class ReplayBuffer:
    def __init__(self, capacity: int, obs_dim: int, action_dim: int, batch_size: int, rng: np.random.Generator):
        self.capacity, self.batch_size, self.rng = capacity, batch_size, rng
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.actions = np.zeros((capacity, action_dim), np.float32)
        self.rewards = np.zeros((capacity, 1), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.terminated = np.zeros((capacity, 1), np.float32)
        self.position = 0
        self.size = 0
        self._fields = ("obs", "actions", "rewards", "next_obs", "terminated")
        self._storage = [torch.from_numpy(getattr(self, name)) for name in self._fields]
        self._batch = Batch(*(torch.empty((batch_size, t.shape[1])) for t in self._storage))
        self._index = torch.empty(batch_size, dtype=torch.int64)

    def __len__(self) -> int:
        return self.size

    def add(self, obs, action, reward: float, next_obs, terminated: bool) -> None:
        i = self.position
        self.obs[i] = obs
        self.actions[i] = action
        self.rewards[i] = reward
        self.next_obs[i] = next_obs
        self.terminated[i] = float(terminated)
        self.position = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def add_batch(self, obs, actions, rewards, next_obs, terminated) -> None:
        """Add N transitions at once (one per scenario copy), wrapping around the ring."""
        n = len(rewards)
        if n == 0:
            return
        rows = (self.position + np.arange(n)) % self.capacity
        self.obs[rows] = obs
        self.actions[rows] = np.asarray(actions).reshape(n, -1)
        self.rewards[rows, 0] = rewards
        self.next_obs[rows] = next_obs
        self.terminated[rows, 0] = terminated
        self.position = int((self.position + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self) -> Batch:
        """A minibatch drawn uniformly with replacement.  The returned tensors are overwritten by the next call."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        self._index.copy_(torch.from_numpy(self.rng.integers(0, self.size, self.batch_size)))
        for source, target in zip(self._storage, vars(self._batch).values()):
            torch.index_select(source, 0, self._index, out=target)
        return self._batch

    def state_dict(self) -> dict:
        """Contents (only the filled rows), ring position and the sampling generator's state."""
        filled = slice(0, self.size)
        return {
            "capacity": self.capacity,
            "position": self.position,
            "size": self.size,
            "rng": self.rng.bit_generator.state,
            **{name: getattr(self, name)[filled].copy() for name in self._fields},
        }

    def load_state_dict(self, state: dict) -> None:
        if state["capacity"] != self.capacity:
            raise ValueError(f"replay buffer capacity {state['capacity']} in the checkpoint, {self.capacity} configured")
        self.position, self.size = int(state["position"]), int(state["size"])
        for name in self._fields:
            getattr(self, name)[: self.size] = state[name]
        self.rng.bit_generator.state = state["rng"]
