"""GridNavVectorEnv: equal to B GridNavEnvs under SyncVectorEnv, make_vec, spaces, options, seeding."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from hypothesis import given, settings
from hypothesis import strategies as st

import dronenav_mj  # noqa: F401  (registers the ids)
from dronenav_mj import mdp
from dronenav_mj.envs import GridNavEnv, GridNavVectorEnv
from dronenav_mj.envs.grid_vector import GridLookup
from dronenav_mj.maps import parse_text, random_map

# y=3 ....
# y=2 .#G.
# y=1 ....
# y=0 S...
SMALL = "....\n.#G.\n....\nS...\n"
IGNORED_SYNC_KEYS = {"outcome", "TimeLimit.truncated"}  # not produced by the vector env


class ReplayPairs(gym.Wrapper):
    """A GridNavEnv whose option-less resets replay the start/goal pairs queued in `pending`."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.pending: list[dict] = []

    def reset(self, *, seed=None, options=None):
        if options is None and self.pending:
            options = self.pending.pop(0)
        return self.env.reset(seed=seed, options=options)


def reference(b, mode, replay, **kw):
    """SyncVectorEnv over B GridNavEnvs (wrapped to replay pairs when `replay`)."""

    def make():
        env = GridNavEnv(**kw)
        return ReplayPairs(env) if replay else env

    return SyncVectorEnv([make] * b, autoreset_mode=mode)


def feed_pairs(sync: SyncVectorEnv, info: dict) -> None:
    """Queue each freshly reset copy's (start, goal), read from the vector env's info."""
    for i in np.flatnonzero(info.get("_goal", [])):
        pair = {"start": tuple(info["cell"][i]), "goal": tuple(info["goal"][i])}
        sync.envs[i].pending.append(pair)


def as_cells(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """An object array of (x, y) tuples (SyncVectorEnv's layout) as an int (B, 2) array."""
    out = np.zeros((len(values), 2), dtype=np.int64)
    for i in np.flatnonzero(mask):
        out[i] = values[i]
    return out


def assert_infos_equal(vinfo: dict, sinfo: dict) -> None:
    """Same keys, masks and values as SyncVectorEnv's infos, recursively for final_info."""
    skeys = {k for k in sinfo if k.lstrip("_") not in IGNORED_SYNC_KEYS}
    assert set(vinfo) == skeys
    for key in skeys:
        if key.startswith("_"):
            np.testing.assert_array_equal(vinfo[key], sinfo[key], err_msg=key)
            continue
        v, s, mask = vinfo[key], sinfo[key], sinfo["_" + key]
        if key == "final_info":
            assert_infos_equal(v, s)
        elif key == "final_obs":
            for i in np.flatnonzero(mask):
                np.testing.assert_array_equal(v[i], s[i])
                assert v[i].dtype == np.float32
        elif key in ("cell", "goal"):
            np.testing.assert_array_equal(v, as_cells(s, mask), err_msg=key)
        else:
            assert v.dtype == s.dtype, key
            np.testing.assert_array_equal(v, s, err_msg=key)


def assert_same(vout: tuple, sout: tuple) -> None:
    """Observations, rewards, terminations, truncations and infos all equal, dtypes included."""
    for v, s in zip(vout[:-1], sout[:-1]):
        assert v.dtype == s.dtype and v.shape == s.shape
        np.testing.assert_array_equal(v, s)
    assert_infos_equal(vout[-1], sout[-1])


# ---------------------------------------------------------------- lookups equal mdp.py


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(2, 11),
    density=st.sampled_from([0.0, 0.2, 0.4]),
    seed=st.integers(0, 10_000),
    mode=st.sampled_from(mdp.OBS_MODES),
    patch=st.sampled_from([3, 5, 7]),
)
def test_lookup_observations_equal_mdp(n, density, seed, mode, patch):
    grid = random_map(n, density, seed)
    lk = GridLookup(grid, mode, patch)
    free = grid.free_cells()
    rng = np.random.default_rng(seed)
    for gx, gy in [grid.goal, free[rng.integers(len(free))]]:
        obs, dist = lk.goal_tables(gy * n + gx)
        want = mdp.observation_table(grid, (gx, gy), mode, patch).reshape(n * n, -1)
        np.testing.assert_array_equal(obs, want)
        assert obs.dtype == np.float32
        np.testing.assert_array_equal(dist, np.abs(lk.x - gx) + np.abs(lk.y - gy))
    cells = rng.integers(n * n, size=20)
    goals = rng.integers(n * n, size=20)
    got = lk.observe(cells, lk.x[goals], lk.y[goals])
    for row, c, g in zip(got, cells, goals):
        want = mdp.observe_cell(grid, tuple(lk.xy[c]), tuple(lk.xy[g]), mode, patch)
        np.testing.assert_array_equal(row, want)


# ---------------------------------------------------------------- the property test


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(2, 7),
    density=st.sampled_from([0.0, 0.15, 0.3, 0.45]),
    map_seed=st.integers(0, 10_000),
    mode=st.sampled_from(mdp.OBS_MODES),
    patch=st.sampled_from([3, 5]),
    autoreset=st.sampled_from([AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP]),
    start_goal=st.sampled_from(["fixed", "random"]),
    b=st.integers(1, 5),
    max_steps=st.one_of(st.none(), st.integers(1, 12)),
    shaping=st.sampled_from([0.0, 0.5, -0.3]),
    seed=st.integers(0, 10_000),
)
def test_equals_independent_grid_envs(
    n, density, map_seed, mode, patch, autoreset, start_goal, b, max_steps, shaping, seed
):
    kw = dict(
        map=random_map(n, density, map_seed),
        obs_mode=mode,
        patch_size=patch,
        max_episode_steps=max_steps,
        start_goal=start_goal,
        reward={"distance_shaping": shaping},
    )
    venv = GridNavVectorEnv(b, autoreset_mode=autoreset, **kw)
    replay = start_goal == "random"
    sync = reference(b, autoreset, replay, **kw)
    assert venv.metadata["autoreset_mode"] == sync.metadata["autoreset_mode"] == autoreset
    assert venv.observation_space == sync.observation_space
    assert venv.action_space == sync.action_space
    vout = venv.reset(seed=seed)
    if replay:
        feed_pairs(sync, vout[1])
    sout = sync.reset(seed=seed)
    np.testing.assert_array_equal(vout[0], sout[0])
    assert_infos_equal(vout[1], sout[1])
    actions = np.random.default_rng(seed).integers(0, 4, size=(40, b))
    for a in actions:
        vout = venv.step(a)
        if replay:
            feed_pairs(sync, vout[-1])
        sout = sync.step(a)
        assert_same(vout, sout)
        np.testing.assert_array_equal(venv.cells, [e.unwrapped.cell for e in sync.envs])
        np.testing.assert_array_equal(venv.goals, [e.unwrapped.goal for e in sync.envs])


def test_partial_reset_with_options_equals_sync():
    kw = dict(map=parse_text(SMALL), obs_mode="relative")
    venv = GridNavVectorEnv(3, **kw)
    sync = reference(3, AutoresetMode.NEXT_STEP, False, **kw)
    venv.reset(seed=0)
    sync.reset(seed=0)
    a = np.array([3, 0, 1])
    assert_same(venv.step(a), sync.step(a))
    mask = np.array([False, True, True])
    opts = {"start": (3, 3), "goal": (0, 3)}
    vout = venv.reset(options={"reset_mask": mask, **opts})
    sout = sync.reset(options={"reset_mask": mask, **opts})
    np.testing.assert_array_equal(vout[0], sout[0])
    assert_infos_equal(vout[1], sout[1])
    for _ in range(4):
        assert_same(venv.step(np.array([2, 2, 2])), sync.step(np.array([2, 2, 2])))


# ---------------------------------------------------------------- make_vec and spaces


@pytest.mark.parametrize("vmode", ["vector_entry_point", "sync"])
def test_make_vec_modes(vmode):
    envs = gym.make_vec("DroneNav/Grid-v0", num_envs=4, vectorization_mode=vmode, obs_mode="patch")
    obs, _ = envs.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (4, 33)
    assert envs.observation_space.contains(obs)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    envs.action_space.seed(0)
    for _ in range(50):
        obs, r, term, trunc, info = envs.step(envs.action_space.sample())
        assert envs.observation_space.contains(obs) and obs.dtype == np.float32
        assert r.dtype == np.float64 and r.shape == (4,)
        assert term.dtype == np.bool_ and trunc.dtype == np.bool_
        assert info["distance"].shape == (4,)
    envs.close()
    if vmode == "vector_entry_point":
        assert isinstance(envs.unwrapped, GridNavVectorEnv)
        assert envs.spec.id == "DroneNav/Grid-v0"


def test_make_vec_modes_agree_and_default_is_vector():
    default = gym.make_vec("DroneNav/Grid-v0", num_envs=3, map="random:8:0.3:4")
    assert isinstance(default.unwrapped, GridNavVectorEnv)
    sync = gym.make_vec(
        "DroneNav/Grid-v0",
        num_envs=3,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP},
        map="random:8:0.3:4",
    )
    vec = gym.make_vec(
        "DroneNav/Grid-v0",
        num_envs=3,
        vectorization_mode="vector_entry_point",
        autoreset_mode=AutoresetMode.SAME_STEP,
        map="random:8:0.3:4",
    )
    assert vec.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    np.testing.assert_array_equal(vec.reset(seed=1)[0], sync.reset(seed=1)[0])
    for a in np.random.default_rng(1).integers(0, 4, size=(60, 3)):
        assert_same(vec.step(a), sync.step(a))


@pytest.mark.parametrize("autoreset", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_gymnasium_vector_wrappers_count_every_episode(autoreset):
    env = GridNavVectorEnv(8, "paper10", autoreset_mode=autoreset, max_episode_steps=15)
    env = gym.wrappers.vector.RecordEpisodeStatistics(env)
    env.reset(seed=0)
    finished = recorded = 0
    for a in np.random.default_rng(0).integers(0, 4, size=(200, 8)):
        _, _, term, trunc, info = env.step(a)
        finished += int(np.sum(term | trunc))
        recorded += int(np.sum(info.get("_episode", 0)))
    assert recorded == finished > 50


def test_default_autoreset_and_string_modes():
    assert GridNavVectorEnv(2).metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    env = GridNavVectorEnv(2, autoreset_mode="SameStep")
    assert env.autoreset_mode == AutoresetMode.SAME_STEP
    assert GridNavVectorEnv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    with pytest.raises(ValueError, match="autoreset_mode"):
        GridNavVectorEnv(2, autoreset_mode="later")


def test_reward_numbers_come_from_reward_config():
    cfg = {"goal": 5.0, "collision": -3.0, "off_grid": -0.5, "step": -0.01}
    env = GridNavVectorEnv(4, parse_text(SMALL), reward=cfg)
    env.reset(options={"start": np.array([[0, 0], [1, 1], [2, 1], [0, 1]])})
    _, r, term, _, info = env.step(np.array([mdp.DOWN, mdp.UP, mdp.UP, mdp.UP]))
    np.testing.assert_allclose(r, [-0.5, -3.0, 5.0, -0.01])
    np.testing.assert_array_equal(term, [False, True, True, False])
    np.testing.assert_array_equal(info["cell"], [[0, 0], [1, 2], [2, 2], [0, 2]])


# ---------------------------------------------------------------- seeding and random pairs


def test_random_pairs_are_seeded_connected_and_respect_exclusions():
    grid = random_map(6, 0.3, 2)
    free = sorted(grid.reachable_from(grid.start))
    excluded = [(free[0], free[1]), (free[2], free[0])]
    env = GridNavVectorEnv(2000, grid, start_goal="random", exclude_pairs=excluded)
    _, info = env.reset(seed=7)
    starts, goals = info["cell"], info["goal"]
    pairs = {(tuple(s), tuple(g)) for s, g in zip(starts, goals)}
    assert not pairs & set(excluded)
    assert all(s != g and s in free and g in free for s, g in pairs)
    assert len(pairs) > 0.5 * min(2000, len(free) * (len(free) - 1) - 2)
    again = env.reset(seed=7)[1]
    np.testing.assert_array_equal(again["goal"], goals)
    assert not np.array_equal(env.reset(seed=8)[1]["goal"], goals)


def test_rejection_sampling_path_and_all_excluded():
    grid = parse_text(SMALL)
    free = sorted(grid.reachable_from(grid.start))
    keep = (free[3], free[5])
    everything = [(s, g) for s in free for g in free if s != g]
    env = GridNavVectorEnv(
        50, grid, start_goal="random", exclude_pairs=[p for p in everything if p != keep]
    )
    _, info = env.reset(seed=0)
    assert np.all(info["cell"] == keep[0]) and np.all(info["goal"] == keep[1])
    env = GridNavVectorEnv(3, grid, start_goal="random", exclude_pairs=everything)
    with pytest.raises(ValueError, match="every start/goal pair"):
        env.reset(seed=0)


def test_random_goals_on_a_larger_map_equal_mdp_observations():
    grid = random_map(40, 0.25, 3)
    env = GridNavVectorEnv(64, grid, obs_mode="relative", start_goal="random")
    obs, info = env.reset(seed=5)
    for i in range(0, 64, 9):
        want = mdp.observe_cell(grid, tuple(info["cell"][i]), tuple(info["goal"][i]), "relative")
        np.testing.assert_array_equal(obs[i], want)


# ---------------------------------------------------------------- errors


def test_bad_actions_and_order():
    env = GridNavVectorEnv(3, parse_text(SMALL))
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(3, dtype=int))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(2, dtype=int))
    with pytest.raises(ValueError, match="0..3"):
        env.step(np.array([0, 4, 1]))
    with pytest.raises(ValueError, match="0..3"):
        env.step(np.array([0.5, 1, 1]))
    env.step(np.array([1.0, 0.0, 3.0]))  # integral floats are accepted, as in GridNavEnv
    env.step([0, 1, 2])


def test_bad_reset_options():
    env = GridNavVectorEnv(2, parse_text(SMALL))
    with pytest.raises(ValueError, match="on an obstacle"):
        env.reset(options={"start": (1, 2)})
    with pytest.raises(ValueError, match="outside"):
        env.reset(options={"goal": (4, 0)})
    with pytest.raises(ValueError, match="same cell"):
        env.reset(options={"start": (2, 2)})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"begin": (0, 0)})
    with pytest.raises(ValueError, match="reset_mask"):
        env.reset(options={"reset_mask": np.array([1, 0])})
    with pytest.raises(ValueError, match="integer"):
        env.reset(seed=1.5)
    pocket = parse_text("..#.\n##..\n....\nS..G\n")  # (0, 3) and (1, 3) are walled off
    env = GridNavVectorEnv(2, pocket)
    with pytest.raises(ValueError, match="not reachable"):
        env.reset(options={"start": np.array([[0, 0], [0, 3]])})


def test_disabled_autoreset_needs_reset_mask():
    env = GridNavVectorEnv(2, parse_text(SMALL), autoreset_mode=AutoresetMode.DISABLED)
    env.reset(options={"start": (2, 1)})
    _, _, term, _, _ = env.step(np.array([mdp.UP, mdp.RIGHT]))
    assert term[0] and term[1] is np.False_
    with pytest.raises(RuntimeError, match="reset_mask"):
        env.step(np.array([0, 0]))
    obs, info = env.reset(options={"reset_mask": np.array([True, False])})
    np.testing.assert_array_equal(info["_goal"], [True, False])
    env.step(np.array([0, 0]))
