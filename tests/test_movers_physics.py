"""Movers and slip in MuJoCo: mocap pillars on their routes, contacts, the oracle's flights, slips."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from test_movers import GUARD, HOLD, POCKET

import dronenav_mj  # noqa: F401  (registers the ids)
from dronenav_mj import mdp
from dronenav_mj.envs import GridNavEnv
from dronenav_mj.envs.physics import QuadNavEnv
from dronenav_mj.maps import GridMap, astar_path, load_map, path_actions
from dronenav_mj.sim.movers import MOVER_TIME, smoothstep


def fly(env: QuadNavEnv, actions: list[int], seed: int = 0) -> list[tuple]:
    env.reset(seed=seed)
    out = []
    for a in actions:
        _, r, terminated, truncated, info = env.step(a)
        out.append((info["outcome"], info["cell"], r, info.get("collision_with"), info["slipped"]))
        if terminated or truncated:
            break
    return out


@pytest.mark.parametrize(
    ("grid", "allow_wait"),
    [(HOLD, False), (GUARD, False), (POCKET, False), (POCKET, True)],
)
def test_the_oracles_path_reaches_the_goal_in_physics(grid, allow_wait) -> None:
    actions = path_actions(astar_path(grid, allow_wait=allow_wait), grid.size, allow_wait)
    steps = fly(QuadNavEnv(grid, allow_wait=allow_wait), actions)
    assert len(steps) == len(actions) and steps[-1][0] == mdp.GOAL
    assert not any(s[3] for s in steps)
    assert steps == fly(GridNavEnv(grid, allow_wait=allow_wait), actions)  # type: ignore[arg-type]


def test_the_oracle_flies_a_random_mover_map() -> None:
    grid = load_map("random:8:0.15:4:3")
    actions = path_actions(astar_path(grid), grid.size)
    steps = fly(QuadNavEnv(grid), actions)
    assert steps[-1][0] == mdp.GOAL and len(steps) == len(actions)


def test_vertex_and_swap_collisions_end_in_contact() -> None:
    env = QuadNavEnv(HOLD)
    (vertex,) = fly(env, [mdp.RIGHT])
    assert vertex == (mdp.COLLISION, (1, 0), -10.0, "mover0", False)
    swap = fly(env, [mdp.DOWN, mdp.RIGHT, mdp.UP])
    assert swap[-1] == (mdp.COLLISION, (1, 1), -10.0, "mover0", False)
    guard = fly(QuadNavEnv(GUARD), [mdp.DOWN, mdp.RIGHT, mdp.RIGHT])
    assert guard[-1] == (mdp.COLLISION, (2, 0), -10.0, "mover0", False)


def test_movers_glide_to_their_next_cell_and_actions_wait_for_them() -> None:
    env = QuadNavEnv(HOLD)
    env.reset(seed=0)
    mocap = env.scene.mover_mocaps[0]
    np.testing.assert_allclose(env.data.mocap_pos[mocap][:2], (1.5, 1.5))
    _, _, _, _, info = env.step(mdp.DOWN)  # off grid: held for max_action_time
    np.testing.assert_allclose(env.data.mocap_pos[mocap][:2], (1.5, 0.5))
    _, _, _, _, info = env.step(mdp.RIGHT)
    assert info["action_time"] >= MOVER_TIME - 1e-9
    np.testing.assert_allclose(env.data.mocap_pos[mocap][:2], (1.5, 1.5))
    assert smoothstep(0.5) == 0.5 and smoothstep(0.0) == 0.0 and smoothstep(1.2) == 1.0
    with pytest.raises(ValueError, match="max_action_time must be at least"):
        QuadNavEnv(HOLD, max_action_time=0.5)


def test_physics_observes_movers_and_the_phase_like_the_grid() -> None:
    for mode in mdp.OBS_MODES:
        quad, grid = QuadNavEnv(GUARD, obs_mode=mode), GridNavEnv(GUARD, obs_mode=mode)
        q0, _ = quad.reset(seed=0)
        g0, _ = grid.reset(seed=0)
        q1, g1 = quad.step(mdp.RIGHT)[0], grid.step(mdp.RIGHT)[0]
        assert q0.shape == g0.shape == quad.observation_space.shape
        np.testing.assert_allclose(q0, g0, atol=0.02)
        np.testing.assert_allclose(q1, g1, atol=0.02)


def test_slip_flies_to_the_slipped_cell() -> None:
    actions = [mdp.UP] * 6
    quad = fly(QuadNavEnv("open10", slip=0.5), actions, seed=5)
    grid = fly(GridNavEnv("open10", slip=0.5), actions, seed=5)  # type: ignore[arg-type]
    assert quad == grid and any(s[4] for s in quad)
    assert any(cell[0] != 0 for _, cell, *_ in quad)  # a slip moved it sideways


def test_gym_make_quad_takes_mover_maps_and_slip(tmp_path) -> None:
    path = tmp_path / "guard.txt"
    path.write_text(GUARD.to_text())
    env = gym.make("DroneNav/Quad-v0", map=str(path), slip=0.1)
    assert env.unwrapped.grid.movers == GUARD.movers
    check_env(env.unwrapped, skip_render_check=True)
    env.reset(seed=0)
    assert "slipped" in env.step(0)[-1]


def test_vector_physics_slips_and_hovers_like_single_envs() -> None:
    from test_physics_vector import replay

    from dronenav_mj.envs.physics_vector import QuadNavVectorEnv

    kw = {"slip": 0.4, "allow_wait": True, "sensor_noise": 0.01}
    vec = QuadNavVectorEnv(3, "physics5", worlds_per_model=2, **kw)
    singles = [QuadNavEnv("physics5", **kw) for _ in range(3)]
    actions = np.random.default_rng(6).integers(0, 5, size=(10, 3))
    replay(vec, singles, actions, seed=3)


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_vector_physics_flies_movers_like_single_envs(mode) -> None:
    from test_physics_vector import replay

    from dronenav_mj.envs.physics_vector import QuadNavVectorEnv

    grid = load_map("random:6:0.1:2:3")
    kw = {"slip": 0.2, "obs_mode": "relative"}
    vec = QuadNavVectorEnv(4, grid, worlds_per_model=2, autoreset_mode=mode, **kw)
    singles = [QuadNavEnv(grid, **kw) for _ in range(4)]
    actions = np.random.default_rng(7).integers(0, 4, size=(14, 4))
    replay(vec, singles, actions, seed=1)  # every step equal, movers' contacts included
    vec.reset(seed=1)
    hits = []
    for a in actions:
        info = vec.step(a)[-1]
        info = info.get("final_info", info) if mode == "SameStep" else info
        hits += [n for n, m in zip(info["collision_with"], info["_collision_with"]) if m and n]
    assert sum(str(n).startswith("mover") for n in hits) >= 2


def test_videos_show_the_movers(tmp_path) -> None:
    import imageio.v2 as iio

    from dronenav_mj.render import MOVER_RGB
    from dronenav_mj.video import make_video

    path = tmp_path / "hold.txt"
    path.write_text(HOLD.to_text())
    out = tmp_path / "hold.gif"
    result = make_video(out, policy="astar", map_spec=str(path), size=(320, 120), fps=8)
    assert result["outcomes"] == ["success"]
    frames = np.array(iio.mimread(out))[..., :3].astype(int)
    orange = (np.abs(frames - np.array(MOVER_RGB)).max(axis=-1) < 40).sum(axis=(1, 2))
    assert orange.min() > 0  # the mover is on every frame
    static = GridMap(HOLD.size, HOLD.obstacles, HOLD.start, HOLD.goal, "static")
    with_movers = QuadNavEnv(HOLD, render_mode="rgb_array", render_width=96, render_height=96)
    without = QuadNavEnv(static, render_mode="rgb_array", render_width=96, render_height=96)
    with_movers.reset(seed=0)
    without.reset(seed=0)
    assert np.abs(with_movers.render().astype(int) - without.render().astype(int)).sum() > 0
    with_movers.close()
    without.close()
