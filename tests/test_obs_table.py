"""The grid world's observation table for a new goal (mdp.retarget_table) is observe_cell's."""

import numpy as np
import pytest

from dronenav_mj import mdp
from dronenav_mj.maps import load_map


@pytest.mark.parametrize("spec", ["random:9:0.2:3", "paper10", "random3d:6:4:0.25:1"])
@pytest.mark.parametrize("mode", ["paper", "relative", "patch"])
def test_retargeted_table_is_the_table_built_cell_by_cell(spec, mode):
    grid = load_map(spec)
    base = mdp.observation_table(grid, grid.goal, mode)
    rng = np.random.default_rng(0)
    cells = [c for c in grid.cells() if grid.is_free(c)]
    for i in rng.choice(len(cells), size=8, replace=False):
        goal = cells[int(i)]
        want = mdp.observation_table(grid, goal, mode)
        got = mdp.retarget_table(base, grid, goal, mode)
        assert got.dtype == want.dtype and np.array_equal(got, want)


def test_the_task_checks_a_pair_once_and_still_rejects_a_bad_one():
    task = mdp.NavTask("paper10", obs_mode="relative")
    rng = np.random.default_rng(0)
    pair = {"start": (0, 0), "goal": (3, 0)}
    assert task.sample_pair(rng, pair) == task.sample_pair(rng, pair) == ((0, 0), (3, 0))
    with pytest.raises(ValueError, match="is on an obstacle"):
        task.sample_pair(rng, {"start": (0, 0), "goal": (1, 2)})
