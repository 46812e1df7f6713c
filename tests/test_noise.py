"""Ornstein-Uhlenbeck noise: statistics, reset, seeding, saved state."""

from __future__ import annotations

import numpy as np
import pytest

from abts.agent.noise import OrnsteinUhlenbeckNoise


def ou(seed=0, theta=0.15, sigma=0.2, dt=1.0, mu=0.0):
    return OrnsteinUhlenbeckNoise(1, theta, sigma, dt, np.random.default_rng(seed), mu=mu)


def test_stationary_statistics():
    noise = ou(theta=0.15, sigma=0.2)
    draws = np.array([noise()[0] for _ in range(60_000)])[1000:]
    assert abs(draws.mean()) < 0.03
    assert draws.std() == pytest.approx(noise.stationary_std, rel=0.05)
    # lag-1 autocorrelation of the discretised process is 1 - θ·dt
    assert np.corrcoef(draws[:-1], draws[1:])[0, 1] == pytest.approx(1 - 0.15, abs=0.02)


def test_mean_reversion_towards_mu():
    noise = ou(sigma=0.0, theta=0.5, mu=0.3)
    noise.state[:] = 1.0
    assert noise()[0] == pytest.approx(1.0 + 0.5 * (0.3 - 1.0))


def test_reset_returns_to_the_mean():
    noise = ou(mu=0.1)
    for _ in range(20):
        noise()
    assert noise.state[0] != pytest.approx(0.1)
    noise.reset()
    assert noise.state[0] == 0.1


def test_seeded_and_independent_of_the_global_generator():
    a, b, c = ou(seed=5), ou(seed=5), ou(seed=6)
    np.random.seed(123)
    xs = [a()[0] for _ in range(10)]
    np.random.seed(456)
    assert xs == [b()[0] for _ in range(10)]
    assert xs != [c()[0] for _ in range(10)]


def test_state_round_trip():
    a = ou(seed=2)
    for _ in range(7):
        a()
    b = ou(seed=77)
    b.load_state_dict(a.state_dict())
    assert [a()[0] for _ in range(5)] == [b()[0] for _ in range(5)]
