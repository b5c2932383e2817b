"""3D maps: stacks of layers, their parsing and errors, random3d, the 3D oracle, the 3D MDP."""

import json
import subprocess
import sys

import numpy as np
import pytest

from dronenav_mj import mdp
from dronenav_mj.maps import (
    GridMap,
    astar_path,
    bfs_path,
    load_map,
    obstacle_name,
    optimal_length,
    parse_text,
    path_actions,
    vertical_runs,
)

# A wall fills rows y = 1, 2 of the two lower layers: the way from S to G goes over it.
OVER = """\
S...
####
####
...G
---
....
####
####
....
---
....
....
....
....
"""


def test_layers_bottom_first_and_cells_xyz():
    grid = parse_text(OVER, "over.txt")
    assert (grid.size, grid.height, grid.dims) == (4, 3, 3)
    assert grid.start == (0, 3, 0) and grid.goal == (3, 0, 0)
    assert (0, 1, 0) in grid.obstacles and (0, 1, 1) in grid.obstacles
    assert (0, 1, 2) not in grid.obstacles
    assert len(grid.obstacles) == 16
    assert grid.occupancy().shape == (3, 4, 4) and grid.occupancy()[1, 2, 0]
    assert parse_text(grid.to_text()) == grid


def test_a_file_without_separator_is_the_planar_map():
    text = "..G\n.#.\nS..\n"
    grid = parse_text(text)
    assert grid.height == 0 and grid.dims == 2 and grid.start == (0, 0)
    assert grid.to_text() == text


def test_oracle_climbs_over_the_wall_and_bfs_agrees():
    grid = parse_text(OVER)
    path = astar_path(grid)
    assert len(path) - 1 == optimal_length(grid) == 10
    assert max(c[2] for c in path) == 2  # it flies over at the top layer
    assert len(bfs_path(grid)) == len(path)
    assert path_actions(path) == [4, 4, 1, 1, 1, 5, 5, 3, 3, 3]
    for a, b in zip(path, path[1:]):
        assert grid.is_free(b) and mdp.manhattan(a, b) == 1


@pytest.mark.parametrize("seed", range(6))
def test_random3d_astar_matches_bfs(seed):
    grid = load_map(f"random3d:7:4:0.3:{seed}")
    assert len(astar_path(grid)) == len(bfs_path(grid))
    assert grid == load_map(f"random3d:7:4:0.3:{seed}")
    assert parse_text(grid.to_text()) == grid


def test_random3d_draws_structures_not_single_voxels():
    grid = load_map("random3d:10:5:0.25:3")
    assert grid != load_map("random3d:10:5:0.25:4")
    assert abs(len(grid.obstacles) - 0.25 * 500) <= 1
    occ = grid.occupancy()  # [z, y, x]
    columns = sum(bool(occ[:2, y, x].all()) for y in range(10) for x in range(10))
    overhangs = sum(bool(occ[4, y, x] and not occ[0, y, x]) for y in range(10) for x in range(10))
    beams = sum(
        bool(occ[z, y, x] and occ[z, y, x + 1])
        for z in range(1, 4)
        for y in range(10)
        for x in range(9)
    )
    assert columns >= 3 and overhangs >= 3 and beams >= 3


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("S.\n..\n---\n...\n..G\n...\n", "m.txt:4: layer 1 has 3 rows, expected 2"),
        ("S.\n..\n---\n.G\n...\n", "m.txt:5: layer 1: row has 3 columns, expected 2"),
        ("S.\n..\n---\n.S\n.G\n", "m.txt:4:2: layer 1: second 'S' (first in layer 0, line 1"),
        ("S.\n..\n---\n.x\n.G\n", "m.txt:4:2: layer 1: unknown character 'x'"),
        ("S.\n##\n---\n##\n##\n---\n.G\n..\n", "m.txt:7:2: layer 2: goal (1, 1, 2) is not reach"),
        ("S.\n..\n---\n..\n..\n", "m.txt: no 'G' cell in any of the 2 layers"),
        ("S.\n..\n---\n---\n.G\n..\n", "m.txt:3: layer 1 is empty"),
        ("S..\n...\n---\n..G\n...\n", "m.txt:1: layer 0 has 2 rows of 3 columns"),
        ("S.\n.G\n---\n..\n..\nmover: 0,1 1,1\n", "m.txt:6: movers and agent lines need a"),
    ],
)
def test_malformed_stacks_name_file_layer_line_column(text, fragment):
    with pytest.raises(ValueError) as err:
        parse_text(text, "m.txt")
    assert fragment in str(err.value)
    assert "\n" not in str(err.value)


def test_stack_cells_are_validated():
    with pytest.raises(ValueError, match=r"an \(x, y, z\) triple"):
        GridMap(3, frozenset(), (0, 0), (2, 2, 1), height=2)
    with pytest.raises(ValueError, match="outside the 3x3x2 grid"):
        GridMap(3, frozenset(), (0, 0, 0), (2, 2, 2), height=2)
    with pytest.raises(ValueError, match="2 to 64 layers"):
        GridMap(3, frozenset(), (0, 0, 0), (2, 2, 0), height=1)
    with pytest.raises(ValueError, match="random3d:N:H:DENSITY:SEED"):
        load_map("random3d:6:0.2:1")


def test_maps_show_json_and_layers(tmp_path):
    path = tmp_path / "over.txt"
    path.write_text(OVER)
    run = [sys.executable, "-m", "dronenav_mj", "maps", "show", str(path)]
    out = subprocess.run([*run, "--json"], capture_output=True, text=True, check=True).stdout
    info = json.loads(out)
    assert info["height"] == 3 and info["optimal_length"] == 10
    assert info["optimal_path"][0] == [0, 3, 0] and info["optimal_path"][-1] == [3, 0, 0]
    assert all(len(c) == 3 for c in info["optimal_path"])
    shown = subprocess.run(run, capture_output=True, text=True, check=True).stdout
    assert shown.startswith("layer 2 (top)\n....\n") and "layer 0 (bottom)\nS...\n####" in shown
    assert "size 4x4x3, 16 obstacles" in shown and "A* optimal length 10" in shown


# ---------------------------------------------------------------- the MDP on a stack


def test_six_actions_and_leaving_the_stack_is_off_grid():
    grid = parse_text(OVER)
    task = mdp.NavTask(grid)
    assert task.action_space.n == 6 and task.n_actions == 6
    top = (0, 3, 2)
    assert mdp.grid_transition(grid, top, mdp.ASCEND, grid.goal) == (mdp.OFF_GRID, top)
    assert mdp.grid_transition(grid, grid.start, mdp.DESCEND, grid.goal) == (
        mdp.OFF_GRID,
        grid.start,
    )
    assert mdp.grid_transition(grid, grid.start, mdp.ASCEND, grid.goal) == (mdp.MOVE, (0, 3, 1))
    assert mdp.grid_transition(grid, (0, 3, 1), mdp.DOWN, grid.goal) == (
        mdp.COLLISION,
        (0, 2, 1),
    )
    assert mdp.grid_transition(grid, (2, 0, 0), mdp.RIGHT, grid.goal) == (mdp.GOAL, (3, 0, 0))
    reward, done, info = mdp.step_reward_and_info(
        task.reward, mdp.MOVE, (0, 3, 0), (0, 3, 1), grid.goal
    )
    assert (reward, done, info["distance"]) == (-0.1, False, 7)


def test_observations_gain_the_z_axis():
    grid = parse_text(OVER)
    paper = mdp.observe_cell(grid, (0, 3, 1), grid.goal, "paper")
    # d = 3 + 3 + 1 = 7, d_max = 2·3 + 2 = 8; the neighbour below-north (0, 2, 1) is a wall
    assert paper.tolist() == pytest.approx([0.0, 1.0, 0.5, 7 / 8, 1.0])
    assert mdp.observe_cell(grid, (0, 3, 2), grid.goal, "paper")[4] == 0.0
    rel = mdp.observe_cell(grid, (0, 3, 2), grid.goal, "relative")
    offsets = [0.0, 1.0, 1.0, 1.0, -1.0, -1.0]
    assert rel[:6].tolist() == pytest.approx(offsets)
    assert rel[6:].tolist() == [1.0, 0.0, 1.0, 0.0, 1.0, 0.0]  # north edge, west edge, top
    patch = mdp.observe_cell(grid, (1, 2, 2), grid.goal, "patch", 3)
    assert patch.shape == (12 + 27,) == mdp.observation_space("patch", 3, layers=True).shape
    below, here, above = patch[12:21], patch[21:30], patch[30:39]
    assert below.tolist() == [0, 0, 0, 1, 1, 1, 1, 1, 1]  # layer 1: rows y = 3, 2, 1
    assert here.tolist() == [0] * 9 and above.tolist() == [1] * 9
    for mode in mdp.OBS_MODES:
        task = mdp.NavTask(grid, mode)
        obs = task.observe(grid.start, grid.goal, 0)
        assert task.observation_space.contains(obs)
        assert np.array_equal(obs, mdp.observe_cell(grid, grid.start, grid.goal, mode))
        key = np.rint(obs * task.obs_scale)
        assert np.allclose(key, np.round(key)) and np.abs(key).max() >= 1


def test_continuous_position_in_layers():
    grid = parse_text(OVER)
    obs = mdp.observe_cell(grid, (1, 1, 2), grid.goal, "relative")
    mdp.set_position(obs, "relative", 1.0, 1.0, grid.goal, 4, z=1.5, height=3)
    assert obs[:6].tolist() == pytest.approx([1 / 3, 1 / 3, 0.75, 2 / 3, -1 / 3, -0.75])


def test_hover_and_slip_are_refused_on_a_stack():
    with pytest.raises(ValueError, match="allow_wait"):
        mdp.NavTask(parse_text(OVER), allow_wait=True)
    with pytest.raises(ValueError, match="slip"):
        mdp.NavTask(parse_text(OVER), slip=0.1)


def test_vertical_runs_name_the_box_a_collision_reports():
    grid = parse_text(OVER)
    runs = vertical_runs(grid)
    assert len(runs) == 8 and (0, 1, 0, 1) in runs
    outcome, cell, hit = mdp.transition(grid, (0, 3, 1), mdp.DOWN, grid.goal, 0)
    assert (outcome, cell, hit) == (mdp.COLLISION, (0, 2, 1), "block_0_2_0_1")
    assert obstacle_name(grid, (0, 2, 0)) == "block_0_2_0_1"
