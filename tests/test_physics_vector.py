"""QuadNavVectorEnv: the batched controller, exact equality with QuadNavEnv, the VectorEnv API."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from dronenav_mj import mdp
from dronenav_mj.envs import QuadNavEnv, QuadNavVectorEnv
from dronenav_mj.maps import load_map
from dronenav_mj.sim.batch_control import BatchQuadController
from dronenav_mj.sim.batch_scene import build_batch_scene
from dronenav_mj.sim.control import ControlGains, QuadController, reference_command
from dronenav_mj.sim.scene import build_scene

INFO_KEYS = (
    "is_success",
    "collision",
    "off_grid",
    "reward_outcome",
    "reward_shaping",
    "physics_steps",
    "action_time",
    "tracking_error",
    "settled",
    "min_clearance",
    "unstable",
    "collision_with",
    "slipped",
    "distance",
    "sim_time",
)


# ---------------------------------------------------------------- the batched controller


def random_states(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    """Positions, qpos, qvel and targets around hover, some far off (clipped) and some tilted."""
    pos = rng.uniform(0.0, 5.0, (n, 3))
    pos[:, 2] = rng.uniform(0.5, 1.5, n)
    quat = rng.normal(size=(n, 4))
    quat[: n // 2, 1:] *= 0.1  # half of them near level
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    qvel = rng.normal(0.0, 1.0, (n, 6))
    step = rng.normal(0.0, 0.5, (n, 3)) * rng.uniform(0.0, 4.0, (n, 1))
    return pos, np.concatenate([pos, quat], axis=1), qvel, pos + step


@pytest.mark.parametrize("n", [3, 64])  # the scalar row path and the array path
@pytest.mark.parametrize(
    "gains",
    [None, ControlGains(max_acc_xy=0.0, ki_z=40.0), ControlGains(ki_xy=40.0, integral_speed=1.0)],
)
def test_batch_controller_equals_the_scalar_law(gains: ControlGains | None, n: int) -> None:
    scene = build_scene(load_map("physics5"))
    batch = BatchQuadController(scene.model, scene.drone_body, gains, 0.01)
    scalars = [QuadController(scene.model, scene.drone_body, gains, 0.01) for _ in range(n)]
    integral = np.zeros((n, 3))
    rng = np.random.default_rng(0)
    for _ in range(25):  # repeated calls: the integrals must evolve alike
        pos, qpos, qvel, target = random_states(rng, n)
        before = integral.copy()
        forces = batch.command(pos, qpos, qvel, target, integral).T
        want = np.array(
            [
                law.command(*p, q, v, *t)
                for law, p, q, v, t in zip(
                    scalars, pos.tolist(), qpos.tolist(), qvel.tolist(), target.tolist()
                )
            ]
        )
        assert np.array_equal(forces, want)  # bit for bit
        for i in range(min(n, 4)):  # and the reference law, on the integrals before the call
            ref, ref_integral = reference_command(
                scalars[0], pos[i], qpos[i], qvel[i], target[i], before[i]
            )
            assert np.allclose(forces[i], ref, atol=1e-9)
            assert np.allclose(integral[i], ref_integral, atol=1e-12)
    assert np.any(integral != 0.0)


def test_batch_controller_handles_any_row_count_and_order() -> None:
    scene = build_scene(load_map("physics5"))
    batch = BatchQuadController(scene.model, scene.drone_body)
    pos, qpos, qvel, target = random_states(np.random.default_rng(1), 40)
    full = batch.command(pos, qpos, qvel, target, np.zeros((40, 3)))
    for order in (np.array([4, 0, 8]), np.arange(39, 0, -2)):  # row path, then array path
        k = order.size
        part = batch.command(pos[order], qpos[order], qvel[order], target[order], np.zeros((k, 3)))
        assert part.shape == (4, k) and np.array_equal(part, full[:, order])
    scalar = QuadController(scene.model, scene.drone_body)
    assert batch.hover_forces().tolist() == list(scalar.hover_forces())


def test_batch_scene_keeps_the_worlds_apart() -> None:
    scene = build_batch_scene(load_map("physics5"), 3)
    m = scene.model
    assert m.nq == 21 and m.nu == 12 and list(scene.drone_bodies) == [1, 2, 3]
    pillars = [g for g in range(m.ngeom) if "pillar" in m.geom(g).name]
    drones = np.flatnonzero(scene.geom_world >= 0)
    assert len(pillars) == 4 and len(drones) == 3 * 5  # one pillar set, shared by the worlds

    def touch(a: int, b: int) -> bool:
        return bool(
            m.geom_contype[a] & m.geom_conaffinity[b] or m.geom_contype[b] & m.geom_conaffinity[a]
        )

    for d in drones:
        assert all(touch(d, p) for p in pillars)
        assert not any(touch(d, e) for e in drones)
    with pytest.raises(ValueError, match="worlds"):
        build_batch_scene(load_map("physics5"), 32)


# ---------------------------------------------------------------- equality with QuadNavEnv


def replay(
    vec: QuadNavVectorEnv,
    singles: list[QuadNavEnv],
    actions: np.ndarray,
    seed: int,
    options: dict | None = None,
) -> dict[str, int]:
    """Step both sides with the same actions, asserting exact equality; outcome counts."""
    obs, info = vec.reset(seed=seed, options=options)
    for i, env in enumerate(singles):
        opts = None if options is None else {k: tuple(v[i]) for k, v in options.items()}
        o, i_info = env.reset(seed=seed + i, options=opts)
        assert np.array_equal(obs[i], o) and tuple(info["cell"][i]) == i_info["cell"]
    pending = [False] * len(singles)
    same_step = vec.autoreset_mode == AutoresetMode.SAME_STEP
    outcomes: dict[str, int] = {}
    for a in actions:
        obs, reward, terminated, truncated, info = vec.step(a)
        for i, env in enumerate(singles):
            if pending[i]:  # NEXT_STEP: this call only reset copy i
                o, i_info = env.reset()
                pending[i] = False
                assert np.array_equal(obs[i], o) and reward[i] == 0.0
                assert not terminated[i] and not truncated[i] and info["_goal"][i]
                assert tuple(info["cell"][i]) == i_info["cell"] and not info["_settled"][i]
                continue
            o, r, term, trunc, s_info = env.step(int(a[i]))
            outcomes[s_info["outcome"]] = outcomes.get(s_info["outcome"], 0) + 1
            got_obs, got = obs[i], {k: info[k][i] for k in (*INFO_KEYS, "cell")}
            if same_step and (term or trunc):
                got_obs = info["final_obs"][i]
                got = {k: v[i] for k, v in info["final_info"].items() if not k.startswith("_")}
                o_reset, _ = env.reset()
                assert np.array_equal(obs[i], o_reset) and info["_goal"][i]
            elif term or trunc:
                pending[i] = True
            assert np.abs(got_obs - o).max() <= 1e-6
            assert np.array_equal(got_obs, o)  # in fact bit for bit
            assert (reward[i], terminated[i], truncated[i]) == (r, term, trunc)
            assert tuple(got["cell"]) == s_info["cell"]
            for key in INFO_KEYS:
                assert got[key] == s_info[key], (key, got[key], s_info[key])
            if not s_info["collision"]:  # a contact step differs in the last bits of the state
                assert np.array_equal(vec.qpos[i], env.data.qpos)
            assert vec.cells[i].tolist() == list(env.cell)
    return outcomes


def test_three_copies_replay_three_single_envs_exactly() -> None:
    vec = QuadNavVectorEnv(3, "physics5")
    singles = [QuadNavEnv("physics5") for _ in range(3)]
    actions = np.random.default_rng(0).integers(0, 4, size=(16, 3))
    outcomes = replay(vec, singles, actions, seed=0)
    # the run covers moves, geofence holds and a collision followed by an autoreset
    assert {mdp.MOVE, mdp.OFF_GRID, mdp.COLLISION} <= set(outcomes)


def test_goal_autoreset_and_copies_spread_over_several_models() -> None:
    # copy 1 flies straight into its goal; two worlds per model, so copies move across models
    start = np.array([[0, 0], [3, 4], [2, 0], [4, 2], [0, 4]])
    goal = np.array([[4, 4], [4, 4], [0, 0], [0, 0], [4, 0]])
    vec = QuadNavVectorEnv(5, "physics5", worlds_per_model=2)
    assert len(vec._models) == 3
    singles = [QuadNavEnv("physics5") for _ in range(5)]
    actions = np.random.default_rng(3).integers(0, 4, size=(8, 5))
    actions[0, 1] = mdp.RIGHT
    outcomes = replay(vec, singles, actions, seed=5, options={"start": start, "goal": goal})
    assert mdp.GOAL in outcomes


@pytest.mark.parametrize("threads", [1, 3])
def test_any_number_of_lanes_replays_single_envs_exactly(threads: int) -> None:
    # five copies in three 2-world models: one lane holds them all, or three lanes share them
    vec = QuadNavVectorEnv(5, "physics5", worlds_per_model=2, threads=threads, start_goal="random")
    assert len(vec._flight.lanes) == threads and len(vec._models) == 3
    assert sum(vec._flight.shares(5)) == 5 and max(vec._flight.shares(5)) <= 2 * (4 - threads)
    singles = [QuadNavEnv("physics5", start_goal="random") for _ in range(5)]
    actions = np.random.default_rng(7).integers(0, 4, size=(10, 5))
    replay(vec, singles, actions, seed=21)
    vec.close()


def test_same_step_autoreset_random_pairs_and_relative_obs() -> None:
    kw = {"obs_mode": "relative", "start_goal": "random"}
    vec = QuadNavVectorEnv(3, "random:6:0.25:1", autoreset_mode=AutoresetMode.SAME_STEP, **kw)
    singles = [QuadNavEnv("random:6:0.25:1", **kw) for _ in range(3)]
    actions = np.random.default_rng(2).integers(0, 4, size=(12, 3))
    outcomes = replay(vec, singles, actions, seed=11)
    assert mdp.COLLISION in outcomes


def test_disturbances_follow_the_per_copy_seeding_contract() -> None:
    kw = {"wind": 0.5, "gust": 0.3, "mass_jitter": 0.1, "sensor_noise": 0.01}
    vec = QuadNavVectorEnv(3, "physics5", worlds_per_model=2, **kw)
    singles = [QuadNavEnv("physics5", **kw) for _ in range(3)]
    actions = np.random.default_rng(4).integers(0, 4, size=(8, 3))
    replay(vec, singles, actions, seed=21)
    # other seeds, other disturbances
    first = vec.reset(seed=21)[0]
    assert not np.array_equal(first, vec.reset(seed=22)[0])
    assert np.array_equal(first, vec.reset(seed=[21, 22, 23])[0])


def test_a_broken_copy_is_truncated_alone() -> None:
    vec = QuadNavVectorEnv(3, "physics5")
    singles = [QuadNavEnv("physics5") for _ in range(3)]
    vec.reset(seed=0)
    for i, env in enumerate(singles):
        env.reset(seed=i)
    vec._qpos[0, 3:7] = [math.cos(0.74), math.sin(0.74), 0.0, 0.0]  # 85° roll
    singles[0].data.qpos[3:7] = vec._qpos[0, 3:7]
    vec._qvel[1, 0] = math.nan
    actions = np.array([mdp.UP, mdp.UP, mdp.RIGHT])
    obs, reward, terminated, truncated, info = vec.step(actions)
    assert truncated[:2].all() and not terminated[:2].any() and info["unstable"][:2].all()
    assert vec.single_observation_space.contains(obs[1])
    # the tilted copy fails at once in both worlds, identically
    o, r, _, trunc, s_info = singles[0].step(mdp.UP)
    assert np.array_equal(obs[0], o) and reward[0] == r and trunc
    assert info["physics_steps"][0] == s_info["physics_steps"] == 0
    # the healthy copy is untouched by its neighbours
    o, r, term, trunc, s_info = singles[2].step(mdp.RIGHT)
    assert np.array_equal(obs[2], o) and (reward[2], terminated[2], truncated[2]) == (
        r,
        term,
        trunc,
    )
    assert info["sim_time"][2] == s_info["sim_time"] and not info["unstable"][2]
    # the next step resets the broken copies and flies the healthy one
    obs, reward, _, truncated, info = vec.step(actions)
    assert info["_goal"][:2].all() and not info["_goal"][2] and not truncated.any()
    assert reward[0] == reward[1] == 0.0 and info["sim_time"][0] == 0.0


def test_a_copy_going_bad_mid_flight_stops_alone() -> None:
    """A copy whose state passes MuJoCo's bad-state bound during a tick (fly_pool's check at the
    next tick) ends unstable after that tick; its model's neighbours fly as single envs."""
    vec = QuadNavVectorEnv(3, "physics5", worlds_per_model=3)
    singles = [QuadNavEnv("physics5") for _ in range(3)]
    vec.reset(seed=0)
    for i, env in enumerate(singles):
        env.reset(seed=i)
    vec._qvel[0, [0, 3]] = 1e10 - 0.5  # within the bound now, beyond it after one tick
    actions = [mdp.UP, mdp.UP, mdp.RIGHT]
    obs, reward, terminated, truncated, info = vec.step(np.array(actions))
    assert truncated[0] and info["unstable"][0] and info["physics_steps"][0] == 5
    for i in (1, 2):
        o, r, term, trunc, s_info = singles[i].step(actions[i])
        assert np.array_equal(obs[i], o) and (reward[i], terminated[i], truncated[i]) == (
            r,
            term,
            trunc,
        )
        assert info["sim_time"][i] == s_info["sim_time"] and not info["unstable"][i]


# ---------------------------------------------------------------- VectorEnv API


def test_spaces_dtypes_and_info_masks() -> None:
    vec = QuadNavVectorEnv(2, "physics5", obs_mode="patch", max_episode_steps=2)
    assert isinstance(vec, gym.vector.VectorEnv) and vec.num_envs == 2
    assert vec.action_space == gym.spaces.MultiDiscrete([4, 4])
    assert vec.single_action_space == gym.spaces.Discrete(4)
    assert vec.observation_space.shape == (2, 8 + 25)
    assert vec.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    obs, info = vec.reset(seed=1)
    assert obs.dtype == np.float32 and vec.observation_space.contains(obs)
    assert info["cell"].dtype == np.int64 and info["cell"].shape == (2, 2)
    assert set(info) == {"cell", "_cell", "goal", "_goal", "distance", "_distance", "sim_time",
                         "_sim_time"}  # fmt: skip
    obs, reward, terminated, truncated, info = vec.step(np.array([mdp.UP, mdp.DOWN]))
    assert reward.dtype == np.float64 and terminated.dtype == truncated.dtype == np.bool_
    assert vec.observation_space.contains(obs)
    for key in INFO_KEYS:
        assert info["_" + key].dtype == np.bool_ and info["_" + key].all()
    assert info["physics_steps"].dtype == np.int64 and info["collision_with"].dtype == object
    assert info["off_grid"].tolist() == [False, True] and "goal" not in info
    _, _, _, truncated, _ = vec.step(np.array([mdp.DOWN, mdp.UP]))
    assert truncated.all()  # max_episode_steps=2
    obs, reward, _, _, info = vec.step(np.array([mdp.UP, mdp.UP]))  # NEXT_STEP: resets only
    assert not info["_settled"].any() and info["_goal"].all() and not reward.any()
    assert info["cell"].tolist() == [[0, 0], [0, 0]]


def test_disabled_autoreset_partial_reset_and_errors() -> None:
    vec = QuadNavVectorEnv(2, "physics5", autoreset_mode="Disabled", max_episode_steps=1)
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros(2, dtype=int))
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="0..3"):
        vec.step(np.array([0, 4]))
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros(3, dtype=int))
    vec.step(np.array([mdp.UP, mdp.DOWN]))
    with pytest.raises(RuntimeError, match="reset_mask"):
        vec.step(np.array([mdp.UP, mdp.UP]))
    obs, info = vec.reset(options={"reset_mask": np.array([False, True]), "start": (2, 0)})
    assert info["_cell"].tolist() == [False, True] and info["cell"][1].tolist() == [2, 0]
    assert not obs[0].any()
    for bad in ({"worlds_per_model": 32}, {"num_envs": 0}, {"autoreset_mode": "later"}):
        with pytest.raises(ValueError):
            QuadNavVectorEnv(**{"num_envs": 2, "map": "physics5", **bad})
    with pytest.raises(ValueError, match="render"):
        QuadNavVectorEnv(2, "physics5", render_mode="rgb_array")


def test_cf2_drag_ground_effect_noise_and_peer_rates_replay_single_envs_exactly() -> None:
    kw = {
        "airframe": "cf2",
        "physics_hz": 240,
        "control_hz": 48,
        "drag_xy": 5.56e-3,
        "drag_z": 6.25e-3,
        "ground_effect": True,
        "altitude": 0.3,
        "sensor_noise": 0.01,
        "gains": ControlGains(ki_xy=60.0),
    }
    vec = QuadNavVectorEnv(3, "physics5", worlds_per_model=2, **kw)
    singles = [QuadNavEnv("physics5", **kw) for _ in range(3)]
    assert vec.substeps == singles[0].substeps == 5
    actions = np.random.default_rng(6).integers(0, 4, size=(8, 3))
    replay(vec, singles, actions, seed=31)
    assert np.abs(vec._integral).max() > 0  # the horizontal integrals took part


def test_lanes_deal_long_and_short_flights_alike() -> None:
    vec = QuadNavVectorEnv(8, "physics5", worlds_per_model=2, threads=2)
    length = np.array([0, 3, 1, 3, 1, 0, 3, 3])
    parts = vec._flight.deal(length)
    assert sorted(np.concatenate(parts).tolist()) == list(range(8))
    assert [p.size for p in parts] == vec._flight.shares(8)
    assert [sorted(length[p].tolist()) for p in parts] == [[0, 1, 3, 3]] * 2
    vec.close()
