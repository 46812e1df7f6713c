"""Replay buffer: ring wraparound, minibatch shapes, seeded sampling, saved state."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from abts.agent.replay_buffer import ReplayBuffer


def buffer(capacity=5, batch=4, seed=0, obs_dim=3):
    return ReplayBuffer(capacity, obs_dim, 1, batch, np.random.default_rng(seed))


def fill(buf, count, start=0):
    for i in range(start, start + count):
        buf.add(np.full(buf.obs.shape[1], i, np.float32), [i / 100], float(i), np.full(buf.obs.shape[1], i + 0.5), i % 2 == 0)


def test_wraparound_overwrites_the_oldest_rows():
    buf = buffer(capacity=5)
    fill(buf, 7)
    assert len(buf) == 5 and buf.position == 2
    # rows 0 and 1 hold transitions 5 and 6, rows 2..4 still 2..4
    assert buf.rewards[:, 0].tolist() == [5.0, 6.0, 2.0, 3.0, 4.0]
    assert buf.next_obs[0, 0] == pytest.approx(5.5)
    assert buf.terminated[:, 0].tolist() == [0.0, 1.0, 1.0, 0.0, 1.0]


def test_add_batch_wraps_like_single_adds():
    a, b = buffer(capacity=5), buffer(capacity=5)
    fill(a, 3)
    fill(a, 4, start=3)
    fill(b, 3)
    rows = np.arange(3, 7)
    b.add_batch(
        np.repeat(rows[:, None], 3, 1).astype(np.float32),
        rows[:, None] / 100,
        rows.astype(float),
        np.repeat(rows[:, None] + 0.5, 3, 1),
        rows % 2 == 0,
    )
    for name in ("obs", "actions", "rewards", "next_obs", "terminated"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert (a.position, a.size) == (b.position, b.size)


def test_sample_shapes_and_only_filled_rows():
    buf = buffer(capacity=100, batch=16, obs_dim=40)
    fill(buf, 10)
    batch = buf.sample()
    assert batch.obs.shape == (16, 40) and batch.next_obs.shape == (16, 40)
    assert batch.actions.shape == batch.rewards.shape == batch.terminated.shape == (16, 1)
    assert batch.obs.dtype == torch.float32
    assert set(batch.rewards[:, 0].tolist()) <= set(range(10))
    # rows stay consistent across fields
    torch.testing.assert_close(batch.obs[:, 0], batch.rewards[:, 0])
    torch.testing.assert_close(batch.terminated[:, 0], (batch.rewards[:, 0] % 2 == 0).float())


def test_sampling_is_seeded():
    a, b, c = buffer(capacity=50, seed=3), buffer(capacity=50, seed=3), buffer(capacity=50, seed=4)
    for buf in (a, b, c):
        fill(buf, 50)
    draws = [[buf.sample().rewards[:, 0].tolist() for _ in range(5)] for buf in (a, b, c)]
    assert draws[0] == draws[1]
    assert draws[0] != draws[2]


def test_state_dict_round_trip_continues_identically():
    a = buffer(capacity=8, seed=1)
    fill(a, 11)
    a.sample()
    b = buffer(capacity=8, seed=99)
    b.load_state_dict(a.state_dict())
    assert (b.position, b.size) == (a.position, a.size)
    for _ in range(3):
        assert a.sample().rewards.tolist() == b.sample().rewards.tolist()
    with pytest.raises(ValueError, match="capacity"):
        buffer(capacity=9).load_state_dict(a.state_dict())


def test_empty_buffer_refuses_to_sample():
    with pytest.raises(ValueError, match="empty"):
        buffer().sample()
