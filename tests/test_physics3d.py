"""The physics world on 3D maps: boxes per vertical run, climbs and descents, grid ≡ physics."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from test_maps3d import OVER
from test_physics_env import assert_same_mdp

import dronenav_mj  # noqa: F401  (registers the gym ids)
from dronenav_mj import mdp
from dronenav_mj.envs.grid import GridNavEnv
from dronenav_mj.envs.physics import QuadNavEnv
from dronenav_mj.maps import astar_path, load_map, parse_text, path_actions, vertical_runs
from dronenav_mj.sim.scene import SceneConfig, build_scene, voxel_boxes

GRID = parse_text(OVER, name="over")


def test_every_vertical_run_is_one_box_and_2d_maps_keep_pillars():
    scene = build_scene(GRID)
    m = scene.model
    boxes = [g for g in range(m.ngeom) if m.geom(g).name.startswith("block_")]
    assert len(boxes) == len(vertical_runs(GRID)) == 8
    assert all(m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX for g in boxes)
    assert not any(m.geom(g).name.startswith("pillar_") for g in range(m.ngeom))
    low = m.geom("block_0_1_0_1")  # layers 0-1 from the floor: z in [0, 0.5 + 2·1] m
    assert low.size.tolist() == pytest.approx([0.5, 0.5, 1.25])
    assert low.pos.tolist() == pytest.approx([0.5, 1.5, 1.25])
    flat = build_scene(load_map("paper10")).model
    kinds = {int(flat.geom_type[flat.geom(f"pillar_{x}_{y}").id]) for x, y in [(0, 2), (9, 6)]}
    assert kinds == {int(mujoco.mjtGeom.mjGEOM_CYLINDER)}


def test_a_beam_and_an_overhang_float_at_their_layers():
    grid = parse_text("S..\n...\n...\n---\n...\n.#.\n...\n---\n.#.\n.#.\n..G\n")
    boxes = {name: (c, h) for name, c, h, _ in voxel_boxes(grid, SceneConfig())}
    (_, _, z), (_, _, hz) = boxes["block_1_1_1_2"]
    assert (z - hz, z + hz) == pytest.approx((1.5, 3.5))  # layers 1 and 2 span 1.5-3.5 m
    (_, _, z), (_, _, hz) = boxes["block_1_2_2_2"]
    assert (z - hz, z + hz) == pytest.approx((2.5, 3.5))


def test_ascend_climbs_one_layer_and_settles():
    env = QuadNavEnv(GRID)
    env.reset(seed=0)
    assert env.data.qpos[2] == pytest.approx(1.0)
    _, reward, _, _, info = env.step(mdp.ASCEND)
    assert info["cell"] == (0, 3, 1) and info["settled"] and reward == pytest.approx(-0.1)
    assert env.data.qpos[2] == pytest.approx(2.0, abs=0.05)
    _, _, _, _, info = env.step(mdp.DESCEND)
    assert info["cell"] == (0, 3, 0) and env.data.qpos[2] == pytest.approx(1.0, abs=0.05)
    _, reward, _, _, info = env.step(mdp.DESCEND)
    assert info["off_grid"] and reward == -1.0 and info["cell"] == (0, 3, 0)


def test_a_box_contact_ends_the_episode_and_names_the_box():
    env = QuadNavEnv(GRID)
    env.reset(seed=0)
    env.step(mdp.ASCEND)
    _, reward, terminated, _, info = env.step(mdp.DOWN)
    assert terminated and reward == -10.0 and info["collision"]
    assert info["collision_with"] == "block_0_2_0_1" and info["cell"] == (0, 2, 1)


@pytest.mark.parametrize("airframe", ["quadrotor", "cf2"])
@pytest.mark.parametrize("spec", ["over", "random3d:6:4:0.25:1"])
def test_grid_and_physics_agree_on_3d_maps(spec, airframe):
    grid = GRID if spec == "over" else load_map(spec)
    quad, flat = QuadNavEnv(grid, airframe=airframe), GridNavEnv(grid)
    run = assert_same_mdp(quad, flat, path_actions(astar_path(grid)))
    assert run["outcomes"][-1] == mdp.GOAL
    rng = np.random.default_rng(7)
    outcomes: list[str] = []
    for _ in range(4):
        actions = rng.integers(0, 6, size=quad.max_episode_steps).tolist()
        outcomes += assert_same_mdp(quad, flat, actions)["outcomes"]
    assert {mdp.MOVE, mdp.OFF_GRID, mdp.COLLISION} <= set(outcomes)


def test_relative_and_patch_observations_follow_the_grid_on_a_stack():
    for mode in ("relative", "patch"):
        quad, flat = QuadNavEnv(GRID, obs_mode=mode), GridNavEnv(GRID, obs_mode=mode)
        assert_same_mdp(quad, flat, path_actions(astar_path(GRID)))


def test_gym_make_quad_on_a_3d_file(tmp_path):
    path = tmp_path / "over.txt"
    path.write_text(OVER)
    env = gym.make("DroneNav/Quad-v0", map=str(path))
    assert env.action_space == gym.spaces.Discrete(6)
    check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("start_goal", ["fixed", "random"])
def test_vector_copies_replay_single_envs_exactly_on_a_3d_map(start_goal):
    from test_physics_vector import replay

    from dronenav_mj.envs.physics_vector import QuadNavVectorEnv

    kw = {"obs_mode": "relative", "start_goal": start_goal}
    vec = QuadNavVectorEnv(3, GRID, worlds_per_model=2, **kw)
    assert vec.single_action_space == gym.spaces.Discrete(6)
    singles = [QuadNavEnv(GRID, **kw) for _ in range(3)]
    actions = np.random.default_rng(1).integers(0, 6, size=(14, 3))
    outcomes = replay(vec, singles, actions, seed=2)
    assert {mdp.MOVE, mdp.OFF_GRID, mdp.COLLISION} <= set(outcomes)
    assert vec.cells.shape == (3, 3)
