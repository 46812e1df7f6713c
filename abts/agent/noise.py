"""Ornstein-Uhlenbeck exploration noise (Uhlenbeck & Ornstein 1930; used by DDPG, Lillicrap et al. 2015).

Euler-Maruyama discretisation of dx = θ(μ − x)dt + σ dW:

    x ← x + θ·(μ − x)·dt + σ·√dt·N(0, 1)

Its stationary standard deviation is σ/√(2θ) (for small θ·dt); consecutive
draws are correlated over about 1/(θ·dt) steps, which suits the inertia of a
car better than independent noise.  The process draws only from its own
seeded :class:`numpy.random.Generator`, never from the global ``np.random``.
"""

from __future__ import annotations

import numpy as np


class OrnsteinUhlenbeckNoise:
    def __init__(self, size: int, theta: float, sigma: float, dt: float, rng: np.random.Generator, mu: float = 0.0):
        self.theta, self.sigma, self.dt, self.mu = theta, sigma, dt, mu
        self.rng = rng
        self.state = np.full(size, mu, dtype=np.float64)

    def reset(self, index=None) -> None:
        """Start a new episode at the mean (call at every episode start); ``index``: only these components."""
        if index is None:
            self.state[:] = self.mu
        else:
            self.state[index] = self.mu

    def __call__(self) -> np.ndarray:
        return self.advance()

    def advance(self, index=None) -> np.ndarray:
        """One step of the process for the components ``index`` (a boolean mask; default: all); their new values."""
        x = self.state if index is None else self.state[index]
        x += self.theta * (self.mu - x) * self.dt + self.sigma * np.sqrt(self.dt) * self.rng.standard_normal(x.shape)
        if index is not None:
            self.state[index] = x
        return x.copy()

    @property
    def stationary_std(self) -> float:
        """Standard deviation of the discretised process once it has forgotten its start."""
        a = 1.0 - self.theta * self.dt
        return self.sigma * np.sqrt(self.dt / (1.0 - a * a)) if abs(a) < 1 else float("inf")

    def state_dict(self) -> dict:
        return {"state": self.state.copy(), "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        self.state[:] = state["state"]
        self.rng.bit_generator.state = state["rng"]
