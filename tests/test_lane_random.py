"""LaneIntegers draws what each lane's own numpy Generator would, rejections included."""

from __future__ import annotations

import numpy as np
import pytest

from dronenav_mj.agents.lane_random import LaneIntegers

# 2**31 + 1 and 3 * 2**30 reject about half and a quarter of their 32-bit draws
BOUNDS = [1, 2, 4, 5, 6, 64, 1000, 49_999, 2**31 + 1, 3 * 2**30, 2**32 - 5]


@pytest.mark.parametrize("trial", range(40))
def test_streams_match_generator_integers(trial):
    """Random mixes of doubles, scalar draws and batches (one bound or one per lane, even and
    odd sizes) leave every lane exactly where its own Generator would be."""
    plan = np.random.default_rng(trial)
    seeds = [int(s) for s in plan.integers(0, 2**31, size=4)]
    ref = [np.random.default_rng(s) for s in seeds]
    lanes = [np.random.default_rng(s) for s in seeds]
    draws = LaneIntegers(lanes)
    for _ in range(40):
        op = plan.integers(4)
        if op == 0:
            assert [r.random() for r in ref] == [r.random() for r in lanes]
        elif op == 1:
            j, n = int(plan.integers(4)), int(plan.choice(BOUNDS[1:6] + BOUNDS[8:10]))
            assert draws.one(j, n) == ref[j].integers(n)
        else:
            count = int(plan.choice([0, 1, 3, 64, 65]))
            if op == 2:
                bound = int(plan.choice(BOUNDS))
                want = [r.integers(0, bound, size=count) for r in ref]
            else:
                bound = plan.choice(BOUNDS, size=4).astype(np.int64)
                want = [r.integers(0, int(n), size=count) for r, n in zip(ref, bound)]
            assert np.array_equal(draws.below(bound, count), np.stack(want))


def test_keep_drops_lanes():
    ref = [np.random.default_rng(s) for s in (0, 1, 2)]
    draws = LaneIntegers([np.random.default_rng(s) for s in (0, 1, 2)])
    assert draws.one(1, 5) == ref[1].integers(5)  # lane 1 now holds a spare half
    draws.keep(np.array([1, 2]))
    want = np.stack([ref[1].integers(0, 70, size=3), ref[2].integers(0, 70, size=3)])
    assert np.array_equal(draws.below(70, 3), want)


def test_rejects_bounds_it_cannot_draw():
    draws = LaneIntegers([np.random.default_rng(0)])
    with pytest.raises(ValueError, match="below n"):
        draws.below(2**32, 4)
    with pytest.raises(TypeError, match="PCG64"):
        LaneIntegers([np.random.Generator(np.random.MT19937(0))])
