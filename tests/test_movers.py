"""Moving obstacles and slippery moves: map lines, the space-time oracle, the MDP rules, grid envs."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from agent_helpers import greedy_rollout, run_episodes
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import dronenav_mj  # noqa: F401  (registers the ids)
from dronenav_mj import mdp
from dronenav_mj.agents.base import EnvSpec
from dronenav_mj.agents.qlearning import QLearningAgent
from dronenav_mj.envs import GridNavEnv, GridNavVectorEnv
from dronenav_mj.maps import (
    GridMap,
    astar_path,
    load_map,
    optimal_length,
    parse_text,
    path_actions,
    random_map,
)

# y=2 ###
# y=1 #.#     mover 0: (1,1) at even steps, (1,0) at odd steps
# y=0 S.G
HOLD = parse_text("###\n#.#\nS.G\nmover: 1,1 1,0\n", name="hold3")
"""The corridor cell is taken at step 1: the oracle holds at the start by an off-grid move."""

# y=2 ...
# y=1 ...
# y=0 S.G     mover 0: (2,1) at even steps, the goal (2,0) at odd steps
GUARD = parse_text("...\n...\nS.G\nmover: 2,1 2,0\n", name="guard3")

# y=4 #####
# y=3 ##.##
# y=2 #...G   mover 0: (2,3) at t = 0 mod 3, (2,2) at t = 1, 2 mod 3
# y=1 #S###
# y=0 #####
POCKET = parse_text("#####\n##.##\n#...G\n#S###\n#####\nmover: 2,3 2,2 2,2\n", name="pocket5")
"""Interior start: without hovering the drone dodges back and forth; with it, it waits."""


# ---------------------------------------------------------------- map lines


def test_mover_lines_parse_and_round_trip() -> None:
    assert HOLD.movers == (((1, 1), (1, 0)),)
    assert HOLD.period == 2 and POCKET.period == 3
    assert HOLD.movers_at(0) == ((1, 1),) and HOLD.movers_at(3) == ((1, 0),)
    assert parse_text(HOLD.to_text()) == HOLD
    assert "mover: 1,1 1,0" in HOLD.to_text()
    two = parse_text("....\n....\n....\nS..G\nmover: 1,1 1,2\n\nmover: 2,2\n")
    assert two.period == 2 and two.movers_at(1) == ((1, 2), (2, 2))


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("mover: 1,1 x,0", "f.txt:4: unknown cell 'x,0'"),
        ("mover: 1,1 7,1", "f.txt:4: mover 0: unknown cell (7, 1): outside the 3x3 grid"),
        ("mover: 1,1 1,0 2,0 2,1", "f.txt:4: mover 0: route passes through the pillar at (2, 1)"),
        (
            "mover: 1,1 1,0 2,0",
            "f.txt:4: mover 0: route jumps more than one cell, from (2, 0) back",
        ),
        (
            "mover: 1,1 2,0",
            "f.txt:4: mover 0: route jumps more than one cell, from (1, 1) to (2, 0)",
        ),
        ("mover: 0,0 1,0", "f.txt:4: mover 0: route is on the start cell (0, 0) at step 0"),
        ("mover: 1,0\nmover: 1,1 1,0", "goal (2, 0) is not reachable from start (0, 0) past"),
        ("mover: 1,1\nnot a mover", "f.txt:5: expected an 'agent: ...' or 'mover: x0,y0"),
    ],
)
def test_malformed_mover_lines_name_the_line(line: str, message: str) -> None:
    with pytest.raises(ValueError) as exc:
        parse_text("###\n#.#\nS.G\n" + line + "\n", "f.txt")
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_gridmap_validates_movers_too() -> None:
    with pytest.raises(ValueError, match="mover 0: route is on the start cell"):
        GridMap(3, frozenset(), (0, 0), (2, 2), movers=(((0, 0), (0, 1)),))
    with pytest.raises(ValueError, match="mover 1: route jumps"):
        GridMap(3, frozenset(), (0, 0), (2, 2), movers=(((1, 1),), ((0, 2), (2, 2))))


def test_random_mover_maps_keep_the_pillars_and_are_solvable() -> None:
    static = random_map(10, 0.2, 7)
    for seed in range(15):
        grid = load_map(f"random:10:0.2:{seed}:3")
        assert grid.obstacles == random_map(10, 0.2, seed).obstacles
        assert len(grid.movers) == 3 and grid.name == f"random:10:0.2:{seed}:3"
        assert all(len(r) in (2, 4, 6) for r in grid.movers)
        assert astar_path(grid) is not None
        assert all(c not in (grid.start, grid.goal) for r in grid.movers for c in r)
    assert load_map("random:10:0.2:7:0") == static
    assert load_map("random:10:0.2:7:2") == load_map("random:10:0.2:7:2")
    with pytest.raises(ValueError, match="random:N:DENSITY:SEED"):
        load_map("random:10:0.2:7:x")


# ---------------------------------------------------------------- the oracle in space and time


def test_oracle_holds_by_an_off_grid_move() -> None:
    path = astar_path(HOLD)
    assert path == [(0, 0), (0, 0), (1, 0), (2, 0)]
    assert optimal_length(HOLD) == 3
    assert path_actions(path, HOLD.size) == [mdp.DOWN, mdp.RIGHT, mdp.RIGHT]
    assert path_actions(path, HOLD.size, allow_wait=True) == [mdp.HOVER, mdp.RIGHT, mdp.RIGHT]
    static = GridMap(3, HOLD.obstacles, HOLD.start, HOLD.goal)
    assert optimal_length(static) == 2


def test_oracle_dodges_without_hover_and_waits_with_it() -> None:
    # by hand (see POCKET): entering (2,2) is safe only at t = 0 mod 3 and the drone reaches
    # (1,2) only at odd t without hovering, so the first safe entry is t = 6; with hover, t = 3
    assert optimal_length(POCKET) == 8
    assert optimal_length(POCKET, allow_wait=True) == 5
    assert astar_path(POCKET, allow_wait=True) == [(1, 1), (1, 2), (1, 2), (2, 2), (3, 2), (4, 2)]
    assert optimal_length(POCKET, phase=1, allow_wait=True) == 4  # no wait needed
    assert optimal_length(POCKET, phase=2, allow_wait=True) == 6  # the next gap is at t = 6
    with pytest.raises(ValueError, match="not at an edge"):
        path_actions([(1, 1), (1, 2), (1, 2)], POCKET.size)


def test_oracle_is_todays_astar_without_movers() -> None:
    grid = load_map("paper10")
    assert optimal_length(grid) == optimal_length(grid, allow_wait=True) == 22
    assert astar_path(grid, allow_wait=True) == astar_path(grid)


def test_oracle_paths_replay_to_the_goal_in_the_grid() -> None:
    for seed in range(10):
        grid = load_map(f"random:8:0.2:{seed}:3")
        for allow_wait in (False, True):
            env = GridNavEnv(grid, allow_wait=allow_wait)
            env.reset(seed=0)
            actions = path_actions(astar_path(grid, allow_wait=allow_wait), grid.size, allow_wait)
            assert len(actions) == optimal_length(grid, allow_wait=allow_wait)
            for i, a in enumerate(actions):
                _, _, terminated, _, info = env.step(a)
                assert terminated == (i == len(actions) - 1) and not info["collision"]
            assert info["is_success"]


# ---------------------------------------------------------------- the MDP rules


def replay(env: GridNavEnv, actions: list[int]) -> list[tuple[float, bool, dict]]:
    env.reset(seed=0)
    out = []
    for a in actions:
        _, r, terminated, _, info = env.step(a)
        out.append((r, terminated, info))
    return out


def test_vertex_collision_with_a_mover() -> None:
    ((r, terminated, info),) = replay(GridNavEnv(HOLD), [mdp.RIGHT])
    assert (r, terminated) == (-10.0, True)
    assert info["collision"] and info["collision_with"] == "mover0" and info["cell"] == (1, 0)


def test_swap_collision_with_a_mover() -> None:
    # hold (t0->1), right into (1,0) (t1->2; the mover leaves for (1,1)), up at t2 while the
    # mover comes down from (1,1) to (1,0): they swap cells
    steps = replay(GridNavEnv(HOLD), [mdp.DOWN, mdp.RIGHT, mdp.UP])
    assert [s[0] for s in steps] == [-1.0, pytest.approx(-0.1), -10.0]
    assert steps[2][2]["collision_with"] == "mover0" and steps[2][1]


def test_a_mover_entering_a_holding_drone_is_a_collision() -> None:
    steps = replay(GridNavEnv(HOLD), [mdp.DOWN, mdp.RIGHT, mdp.DOWN])
    assert steps[2][0] == -10.0 and steps[2][2]["collision_with"] == "mover0"
    assert not steps[2][2]["off_grid"]


def test_collision_is_checked_before_the_goal() -> None:
    steps = replay(GridNavEnv(GUARD), [mdp.DOWN, mdp.RIGHT, mdp.RIGHT])
    r, terminated, info = steps[2]
    assert (r, terminated, info["is_success"], info["collision"]) == (-10.0, True, False, True)
    assert info["collision_with"] == "mover0" and info["cell"] == (2, 0)
    steps = replay(GridNavEnv(GUARD), [mdp.RIGHT, mdp.RIGHT])  # arrives while it is away
    assert steps[1][2]["is_success"] and steps[1][0] == 10.0


def test_observations_see_movers_and_the_phase() -> None:
    env = GridNavEnv(GUARD, obs_mode="paper")
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs, [0, 0, 0.5, 0, 0])
    obs, *_ = env.step(mdp.RIGHT)  # t = 1: drone (1,0), mover on (2,0) next to it
    np.testing.assert_allclose(obs, [0.5, 0, 0.25, 1, 0.5])
    env = GridNavEnv(GUARD, obs_mode="relative")
    env.reset(seed=0)
    obs, *_ = env.step(mdp.RIGHT)
    np.testing.assert_allclose(obs, [0.5, 0, 0.5, 0, 0, 1, 0, 1, 0.5])
    env = GridNavEnv(GUARD, obs_mode="patch", patch_size=3)
    env.reset(seed=0)
    obs, *_ = env.step(mdp.RIGHT)
    occupancy = [0, 0, 0, 0, 0, 0, 1, 1, 1]  # rows y = 1, 0, -1 (off the grid)
    movers = [0, 0, 0, 0, 0, 1, 0, 0, 0]
    np.testing.assert_allclose(obs, [0.5, 0, 0.5, 0, 0, 1, 0, 1, *occupancy, *movers, 0.5])
    assert env.observation_space.shape == (8 + 9 + 9 + 1,)
    assert env.observation_space.contains(obs)


def test_static_maps_keep_todays_observation_sizes() -> None:
    for mode, size in (("paper", 4), ("relative", 8), ("patch", 33)):
        assert GridNavEnv("paper10", obs_mode=mode, slip=0.3).observation_space.shape == (size,)


def test_tabular_keys_hold_cell_and_phase() -> None:
    env = GridNavEnv(HOLD)
    scale = env.obs_scale
    assert scale[-1] == HOLD.period
    first, _ = env.reset(seed=0)
    held, *_ = env.step(mdp.DOWN)  # hold: same cell, phase 1
    again, *_ = env.step(mdp.LEFT)  # hold: same cell, phase 0 again
    assert mdp.obs_key(first, scale) == mdp.obs_key(again, scale)
    assert mdp.obs_key(held, scale) != mdp.obs_key(first, scale)
    assert np.rint(held * scale)[-1] == 1


def test_qlearning_learns_to_wait_for_the_mover() -> None:
    env = GridNavEnv(POCKET, allow_wait=True)
    agent = QLearningAgent(EnvSpec.of_env(env), seed=0)
    run_episodes(agent, env, 300, seed=0)
    success, moves, actions = greedy_rollout(agent, env)
    assert success and moves == optimal_length(POCKET, allow_wait=True) == 5
    assert mdp.HOVER in actions


# ---------------------------------------------------------------- slippery moves


def test_slip_is_frozenlakes_rule_with_a_probability() -> None:
    assert mdp.slip_action(mdp.UP, 0.05, 0.2) == (mdp.LEFT, True)
    assert mdp.slip_action(mdp.UP, 0.15, 0.2) == (mdp.RIGHT, True)
    assert mdp.slip_action(mdp.RIGHT, 0.05, 0.2) == (mdp.UP, True)
    assert mdp.slip_action(mdp.RIGHT, 0.2, 0.2) == (mdp.RIGHT, False)
    assert mdp.slip_action(mdp.HOVER, 0.0, 1.0) == (mdp.HOVER, False)


def test_slip_is_seeded_by_reset_and_reported() -> None:
    env = GridNavEnv("open10", slip=0.5)
    env.reset(seed=3)
    u = np.random.default_rng(3).random(40)  # gymnasium seeds np_random like default_rng
    cell = (0, 0)
    for k in range(40):
        action = mdp.UP if k % 2 else mdp.RIGHT
        _, _, _, _, info = env.step(action)
        executed, slipped = mdp.slip_action(action, u[k], 0.5)
        assert info["slipped"] == slipped
        dx, dy = mdp.MOVES[executed]
        nxt = (cell[0] + dx, cell[1] + dy)
        cell = nxt if 0 <= nxt[0] < 10 and 0 <= nxt[1] < 10 else cell
        assert info["cell"] == cell
        if info["is_success"]:
            break


def test_slip_frequency_and_sides() -> None:
    env = GridNavEnv("open10", slip=0.2, max_episode_steps=10_000)
    env.reset(seed=0)
    sides = {mdp.LEFT: 0, mdp.RIGHT: 0}
    slips = 0
    for _ in range(4000):
        before = env.cell
        _, _, terminated, _, info = env.step(mdp.UP if before[1] < 9 else mdp.DOWN)
        if info["slipped"]:
            slips += 1
            dx = info["cell"][0] - before[0]
            sides[mdp.LEFT if dx < 0 or (dx == 0 and before[0] == 0) else mdp.RIGHT] += 1
        if terminated:
            env.reset()
    assert 0.17 < slips / 4000 < 0.23
    assert abs(sides[mdp.LEFT] - sides[mdp.RIGHT]) < 0.15 * slips


def test_no_slip_draws_nothing_and_says_so() -> None:
    env = GridNavEnv("paper10")
    env.reset(seed=0)
    state = env.np_random.bit_generator.state
    _, _, _, _, info = env.step(mdp.RIGHT)
    assert info["slipped"] is False and env.np_random.bit_generator.state == state
    with pytest.raises(ValueError, match="slip must be a probability"):
        GridNavEnv("paper10", slip=1.5)
    with pytest.raises(ValueError, match=r"action must be an integer in 0\.\.3"):
        env.step(mdp.HOVER)


# ---------------------------------------------------------------- registration and vector env


def test_gym_make_takes_mover_maps_and_slip(tmp_path) -> None:
    path = tmp_path / "pocket.txt"
    path.write_text(POCKET.to_text())
    env = gym.make("DroneNav/Grid-v0", map=str(path), slip=0.1, allow_wait=True)
    assert env.unwrapped.grid.movers == POCKET.movers and env.action_space.n == 5
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    _, _, _, _, info = env.step(0)
    assert "slipped" in info


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize("obs_mode", mdp.OBS_MODES)
def test_vector_env_equals_grid_envs_on_mover_maps(mode: AutoresetMode, obs_mode: str) -> None:
    from test_grid_vector import assert_same

    grid = load_map("random:6:0.2:3:2")
    kw = {"map": grid, "obs_mode": obs_mode, "allow_wait": True, "max_episode_steps": 12}
    vec = GridNavVectorEnv(5, autoreset_mode=mode, **kw)
    sync = SyncVectorEnv([lambda: GridNavEnv(**kw)] * 5, autoreset_mode=mode)
    assert vec.single_observation_space == sync.single_observation_space
    assert_same(vec.reset(seed=0), sync.reset(seed=0))
    rng = np.random.default_rng(1)
    collisions = 0
    for _ in range(60):
        actions = rng.integers(0, 5, size=5)
        vout, sout = vec.step(actions), sync.step(actions)
        assert_same(vout, sout)
        info = vout[-1]
        for names in (
            info.get("collision_with", ()),
            info.get("final_info", {}).get("collision_with", ()),
        ):
            collisions += sum(str(name).startswith("mover") for name in names)
    assert collisions > 0


def test_vector_env_slips_at_the_rate_and_never_on_reset() -> None:
    vec = GridNavVectorEnv(64, "open10", slip=0.3)
    vec.reset(seed=0)
    slipped = 0
    cells = vec.cells.copy()
    for _ in range(50):
        _, _, _, _, info = vec.step(np.zeros(64, dtype=np.int64))
        stepped = info["_slipped"]
        moved = info["cell"] - cells
        up = (moved[:, 1] == 1) & stepped
        assert not np.any(info["slipped"] & up)  # a slipped 'up' never goes up
        slipped += int(info["slipped"][stepped].sum())
        cells = info["cell"].copy()
    assert 0.25 < slipped / (64 * 50) < 0.35


def test_cli_routes_slip_and_hover_and_shows_movers(tmp_path, capsys) -> None:
    from dronenav_mj.cli import main

    path = tmp_path / "pocket.txt"
    path.write_text(POCKET.to_text())
    out = tmp_path / "run"
    argv = ["train", "--algo", "qlearning", "--map", str(path), "--episodes", "20"]
    argv += ["--set", "slip=0.1", "--set", "allow_wait=true", "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["env"] == {"slip": 0.1, "allow_wait": True}
    capsys.readouterr()
    assert main(["maps", "show", str(path)]) == 0
    shown = capsys.readouterr().out
    assert "##0##" in shown and "mover: 2,3 2,2 2,2" in shown and "period 3" in shown
    assert main(["maps", "show", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["optimal_length"] == 8 and info["optimal_path"][0] == [1, 1]
    assert info["movers"] == [[[2, 3], [2, 2], [2, 2]]]
    assert main(["train", "--map", str(path), "--set", "slip=2", "--out", str(tmp_path / "x")]) == 2
    assert main(["plot", str(out), "--out", str(tmp_path / "figs")]) == 0  # movers drawn
    assert (tmp_path / "figs" / "fig2_path.png").stat().st_size > 0
