"""Replay memory: ring buffer, sum tree, prioritized sampling and n-step windows."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch

from dronenav_mj.agents.replay import (
    NStepAccumulator,
    PrioritizedReplayBuffer,
    ReplayBuffer,
    SumTree,
)


def _obs(i: float) -> np.ndarray:
    return np.array([i, -i], dtype=np.float32)


def _roundtrip(state: dict) -> dict:
    buf = io.BytesIO()
    torch.save(state, buf)
    buf.seek(0)
    return torch.load(buf, weights_only=True)


# ---------------------------------------------------------------- uniform buffer


def test_ring_buffer_keeps_the_newest_transitions() -> None:
    buffer = ReplayBuffer(3, 2, np.random.default_rng(0))
    for i in range(5):
        buffer.add(_obs(i), i % 4, float(i), _obs(i + 1), i == 4, 0.9)
    assert len(buffer) == 3
    assert sorted(buffer.rewards.tolist()) == [2.0, 3.0, 4.0]
    assert buffer.pos == 2
    batch = buffer.sample(64)
    assert set(batch.rewards.tolist()) <= {2.0, 3.0, 4.0}
    np.testing.assert_array_equal(batch.next_obs[:, 0], batch.obs[:, 0] + 1)
    np.testing.assert_array_equal(batch.dones, (batch.rewards == 4.0).astype(np.float32))
    assert batch.weights.tolist() == [1.0] * 64


def test_uniform_sampling_is_seeded() -> None:
    def draw(seed: int) -> np.ndarray:
        buffer = ReplayBuffer(100, 2, np.random.default_rng(seed))
        for i in range(100):
            buffer.add(_obs(i), 0, float(i), _obs(i), False, 0.9)
        return buffer.sample(32).rewards

    np.testing.assert_array_equal(draw(1), draw(1))
    assert not np.array_equal(draw(1), draw(2))


def test_sampling_an_empty_buffer_is_an_error() -> None:
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(4, 2, np.random.default_rng(0)).sample(2)


def test_buffer_state_round_trips_through_weights_only_load() -> None:
    buffer = ReplayBuffer(8, 2, np.random.default_rng(0))
    for i in range(11):
        buffer.add(_obs(i), i % 4, float(i), _obs(i + 1), i % 3 == 0, 0.9**i)
    restored = ReplayBuffer(8, 2, np.random.default_rng(0))
    restored.load_state_dict(_roundtrip(buffer.state_dict()))
    assert (restored.pos, restored.size) == (buffer.pos, buffer.size)
    for name in ReplayBuffer._FIELDS:
        np.testing.assert_array_equal(getattr(restored, name), getattr(buffer, name))
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(9, 2, np.random.default_rng(0)).load_state_dict(buffer.state_dict())


# ---------------------------------------------------------------- sum tree and PER


def test_sum_tree_sums_and_prefix_search() -> None:
    tree = SumTree(5)  # not a power of two
    tree.update(np.array([0, 1, 2, 3, 4]), np.array([1.0, 2.0, 3.0, 4.0, 0.0]))
    assert tree.total == pytest.approx(10.0)
    found = tree.find(np.array([0.0, 0.99, 1.0, 2.99, 3.0, 5.99, 6.0, 9.99]))
    assert found.tolist() == [0, 0, 1, 1, 2, 2, 3, 3]
    tree.update(np.array([1, 1]), np.array([5.0, 0.5]))  # the last value of a repeated index wins
    tree.set(4, 1.5)
    assert tree.get(np.arange(5)).tolist() == [1.0, 0.5, 3.0, 4.0, 1.5]
    assert tree.total == pytest.approx(10.0)


def test_sum_tree_samples_in_proportion_to_priority() -> None:
    rng = np.random.default_rng(7)
    priorities = np.array([1.0, 2.0, 3.0, 4.0, 0.0, 10.0, 0.5])
    tree = SumTree(len(priorities))
    tree.update(np.arange(len(priorities)), priorities)
    n = 200_000
    counts = np.bincount(tree.find(rng.random(n) * tree.total), minlength=len(priorities))
    expected = n * priorities / priorities.sum()
    assert counts[4] == 0
    nonzero = expected > 0
    chi2 = float(((counts[nonzero] - expected[nonzero]) ** 2 / expected[nonzero]).sum())
    assert chi2 < 22.5  # χ² with 5 degrees of freedom, p ≈ 0.0004


def _filled_per(n: int, alpha: float = 0.6) -> PrioritizedReplayBuffer:
    buffer = PrioritizedReplayBuffer(16, 2, np.random.default_rng(3), alpha=alpha, eps=1e-6)
    for i in range(n):
        buffer.add(_obs(i), 0, float(i), _obs(i + 1), False, 0.9)
    return buffer


def test_per_new_transitions_get_the_max_priority() -> None:
    buffer = _filled_per(4)
    assert buffer.tree.get(np.arange(4)).tolist() == [1.0] * 4
    buffer.update_priorities(np.array([0, 1]), np.array([-3.0, 0.5]))
    assert buffer.max_priority == pytest.approx(3.0 + 1e-6)
    slot = buffer.add(_obs(9), 1, 9.0, _obs(10), True, 0.9)
    assert buffer.tree.get(np.array([slot]))[0] == pytest.approx((3.0 + 1e-6) ** 0.6)


def test_per_sampling_frequencies_and_importance_weights() -> None:
    buffer = _filled_per(4, alpha=1.0)
    errors = np.array([1.0, 2.0, 3.0, 4.0])
    buffer.update_priorities(np.arange(4), errors)
    counts = np.zeros(4)
    for _ in range(5000):
        batch = buffer.sample(8, beta=0.5)
        counts += np.bincount(batch.indices, minlength=4)
        p = (errors[batch.indices] + 1e-6) / (errors.sum() + 4e-6)
        w = (4 * p) ** -0.5
        np.testing.assert_allclose(batch.weights, w / w.max(), rtol=1e-5)
        assert batch.weights.max() == pytest.approx(1.0)
    np.testing.assert_allclose(counts / counts.sum(), errors / errors.sum(), atol=0.01)


def test_per_state_round_trips() -> None:
    buffer = _filled_per(6)
    buffer.update_priorities(np.array([2, 5]), np.array([7.0, 0.1]))
    restored = PrioritizedReplayBuffer(16, 2, np.random.default_rng(3))
    restored.load_state_dict(_roundtrip(buffer.state_dict()))
    np.testing.assert_array_equal(restored.tree.tree, buffer.tree.tree)
    assert restored.max_priority == buffer.max_priority


# ---------------------------------------------------------------- n-step windows


def _plain(transitions: list[tuple]) -> list[tuple]:
    """Transitions with each observation reduced to its first component."""
    return [(float(o[0]), a, ret, float(n[0]), d, k) for o, a, ret, n, d, k in transitions]


def _collect(acc: NStepAccumulator, steps: list[tuple]) -> list[tuple]:
    out = []
    for obs, a, r, nxt, term, trunc in steps:
        out += _plain(acc.push(_obs(obs), a, r, _obs(nxt), term, trunc))
    return out


def test_n_step_returns_across_a_termination_and_a_truncation() -> None:
    g = 0.9
    acc = NStepAccumulator(3, g)
    # Episode 1: obs 0..4, rewards 1..5, terminated on the 5th step (next obs 5).
    ep1 = [(i, i % 4, float(i + 1), i + 1, i == 4, False) for i in range(5)]
    out = _collect(acc, ep1)
    assert len(acc) == 0
    expected = [
        (0.0, 0, 1 + g * 2 + g**2 * 3, 3.0, False, g**3),
        (1.0, 1, 2 + g * 3 + g**2 * 4, 4.0, False, g**3),
        (2.0, 2, 3 + g * 4 + g**2 * 5, 5.0, True, g**3),
        (3.0, 3, 4 + g * 5, 5.0, True, g**2),
        (4.0, 0, 5.0, 5.0, True, g),
    ]
    # Episode 2: obs 10, 11, rewards 10, 20, truncated on the 2nd step (next obs 12).
    out += _collect(acc, [(10, 1, 10.0, 11, False, False), (11, 2, 20.0, 12, False, True)])
    expected += [
        (10.0, 1, 10 + g * 20, 12.0, False, g**2),
        (11.0, 2, 20.0, 12.0, False, g),
    ]
    assert len(out) == len(expected)
    for got, want in zip(out, expected):
        assert got[:2] == want[:2] and got[3:5] == want[3:5]
        assert got[2] == pytest.approx(want[2]) and got[5] == pytest.approx(want[5])


def test_one_step_is_the_plain_transition() -> None:
    acc = NStepAccumulator(1, 0.99)
    out = _collect(acc, [(0, 3, -0.1, 1, False, False), (1, 2, 10.0, 2, True, False)])
    assert out == [(0.0, 3, -0.1, 1.0, False, 0.99), (1.0, 2, 10.0, 2.0, True, 0.99)]


def test_open_windows_flush_as_a_truncation_and_round_trip() -> None:
    acc = NStepAccumulator(4, 0.5)
    assert _collect(acc, [(0, 0, 1.0, 1, False, False), (1, 1, 2.0, 2, False, False)]) == []
    restored = NStepAccumulator(4, 0.5)
    restored.load_state_dict(_roundtrip(acc.state_dict()))
    flushed = _plain(restored.flush())
    assert flushed == [(0.0, 0, 2.0, 2.0, False, 0.25), (1.0, 1, 2.0, 2.0, False, 0.5)]
    assert len(restored) == 0 and restored.flush() == []


def test_n_step_must_be_positive() -> None:
    with pytest.raises(ValueError, match="n_step"):
        NStepAccumulator(0, 0.9)


def test_an_exploratory_action_ends_the_open_windows_before_it() -> None:
    g = 0.9
    acc = NStepAccumulator(3, g)
    out = []
    for i in range(5):  # obs 0..4, rewards 1..5, step 2's action was random, terminal at 4
        explored = i in (0, 2)  # a random first action ends nothing: no window is open yet
        out += _plain(acc.push(_obs(i), i, float(i + 1), _obs(i + 1), i == 4, False, explored))
    expected = [
        (0.0, 0, 1 + g * 2, 2.0, False, g**2),  # bootstraps from obs 2, where it explored
        (1.0, 1, 2.0, 2.0, False, g),
        (2.0, 2, 3 + g * 4 + g**2 * 5, 5.0, True, g**3),
        (3.0, 3, 4 + g * 5, 5.0, True, g**2),
        (4.0, 4, 5.0, 5.0, True, g),
    ]
    assert len(out) == len(expected) and len(acc) == 0
    for got, want in zip(out, expected):
        assert got[:2] == want[:2] and got[3:5] == want[3:5]
        assert got[2] == pytest.approx(want[2]) and got[5] == pytest.approx(want[5])
