"""Seeded physics evaluation flown together: evaluate.vector_rollouts and the trial runner's use
of it give QuadNavEnv's rollouts field for field (slips, movers, disturbances, odometer)."""

from __future__ import annotations

import json
import math
import zlib

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from dronenav_mj.envs.physics import QuadNavEnv
from dronenav_mj.envs.physics_vector import QuadNavVectorEnv
from dronenav_mj.evaluate import rollout, vector_rollouts
from dronenav_mj.experiments.runner import (
    EvalSpec,
    Trial,
    _evaluate,
    _evaluated,
    _physics_together,
    _trained,
    run_group,
)
from dronenav_mj.train import RunConfig, write_json


def scrambled(obs: np.ndarray, info: dict) -> int:
    """A deterministic policy of the observation alone that wanders, slams and times out."""
    return zlib.crc32(b"b" + np.asarray(obs, dtype=np.float32).tobytes()) % 4


NEAR = ("flown_distance", "min_clearance")
"""Sums over the flight's positions that may differ in their last bit with MuJoCo 4.0.1 on
random:8:0.15:4:3 (flown_distance 7.186813810418574 vs ...573, min_clearance 2.934061376969622
vs ...621; equal with 4.2.0; cause open): held to 1e-12 relative, everything else exact."""


def same(a: dict, b: dict) -> bool:
    """Rollout dicts equal key for key, NaN equal to NaN."""
    if a.keys() != b.keys():
        return False
    for key in a:
        x, y = a[key], b[key]
        if isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y):
            continue
        if key in NEAR and type(x) is type(y) and math.isclose(x, y, rel_tol=1e-12):
            continue
        if x != y or type(x) is not type(y):
            return False
    return True


CASES = [
    ("random:8:0.15:4:3", 3, {"slip": 0.2}),
    (
        "physics5",
        0,
        {"slip": 0.3, "wind": 0.4, "gust": 0.3, "sensor_noise": 0.01, "mass_jitter": 0.1},
    ),
]
"""(map, first seed, env arguments): the seeds' episodes slip, collide (with movers on the
first map) and time out at different lengths."""


@pytest.mark.parametrize(("map_spec", "seed", "kw"), CASES)
def test_copies_fly_the_seeded_episodes_of_one_single_env(
    map_spec: str, seed: int, kw: dict
) -> None:
    b, kw = 5, {**kw, "max_episode_steps": 12}
    venv = QuadNavVectorEnv(b, map_spec, autoreset_mode=AutoresetMode.DISABLED, odometer=True, **kw)
    together = [r for rs in vector_rollouts(venv, scrambled, seed) for r in rs]
    venv.close()
    env = QuadNavEnv(map_spec, **kw)  # one env for every episode, as the runner evaluates
    slips: list[bool] = []
    alone = [
        rollout(
            env,
            scrambled,
            seed=seed + i,
            on_step=lambda c, a, r, info: slips.append(info["slipped"]),
        )
        for i in range(b)
    ]
    for i, (x, y) in enumerate(zip(together, alone, strict=True)):
        assert same(x, y), (i, {k: (x[k], y.get(k)) for k in x if x[k] != y.get(k)})
    assert any(slips) and not all(slips)
    assert len({r["length"] for r in alone}) > 1
    assert "collision" in {r["outcome"] for r in alone}
    assert all(r["flown_distance"] > 0 for r in alone)


def test_start_goal_options_per_copy() -> None:
    options = [{"start": (0, 0), "goal": (4, 4)}, {"start": (4, 0), "goal": (0, 4)}]
    venv = QuadNavVectorEnv(2, "physics5", autoreset_mode="Disabled", odometer=True, slip=0.2)
    together = [r for rs in vector_rollouts(venv, scrambled, 3, [[o] for o in options]) for r in rs]
    env = QuadNavEnv("physics5", slip=0.2)
    alone = [rollout(env, scrambled, seed=3 + i, options=options[i]) for i in range(2)]
    assert all(same(x, y) for x, y in zip(together, alone, strict=True))
    assert [r["start"] for r in together] == [[0, 0], [4, 0]]
    with pytest.raises(ValueError, match="every copy.s episode or for none"):
        vector_rollouts(venv, scrambled, 3, [[options[0]], [None]])


def test_a_copy_flies_its_episodes_in_turn_as_evaluate_does() -> None:
    venv = QuadNavVectorEnv(2, "physics5", autoreset_mode="Disabled", odometer=True, slip=0.3)
    streams = vector_rollouts(venv, [scrambled, salted(b"x")], [4, 9], [[None] * 3, [None] * 2])
    env = QuadNavEnv("physics5", slip=0.3)
    for policy, seed, got in zip([scrambled, salted(b"x")], [4, 9], streams, strict=True):
        want = [rollout(env, policy, seed=seed if k == 0 else None) for k in range(len(got))]
        assert all(same(x, y) for x, y in zip(got, want, strict=True))
    assert [len(s) for s in streams] == [3, 2]


def salted(salt: bytes):  # noqa: ANN201
    """Another deterministic policy of the observation (another "trained run")."""
    return lambda obs, info: zlib.crc32(salt + np.asarray(obs, dtype=np.float32).tobytes()) % 4


def _same_eval(got: dict, want: dict) -> None:
    assert got.keys() == want.keys()
    for key in want:
        if key == "rollouts":
            assert all(same(x, y) for x, y in zip(got[key], want[key], strict=True))
        elif isinstance(want[key], float) and math.isnan(want[key]):
            continue
        elif key in NEAR and isinstance(want[key], float):
            assert math.isclose(got[key], want[key], rel_tol=1e-12), key
        else:
            assert got[key] == want[key], key


def test_the_runner_flies_a_groups_physics_evaluations_together_as_one_by_one() -> None:
    env = {"slip": 0.2, "max_episode_steps": 10}
    cfgs = [RunConfig(algo="qlearning", map="random:8:0.15:4:3", seed=s, env=env) for s in (0, 1)]
    pairs = [[[0, 0], [7, 7]], [[7, 0], [0, 7]]]
    specs = [
        EvalSpec("physics", world="physics", episodes=3, seeded=True),
        EvalSpec("again", world="physics", episodes=2, seed=5),
        EvalSpec("pairs", world="physics", pairs=pairs, seeded=True),
        EvalSpec("grid", episodes=2, seeded=True),
    ]
    factories = [lambda e: scrambled, lambda e: salted(b"y")]
    jobs = [(cfg, spec, f) for cfg, f in zip(cfgs, factories, strict=True) for spec in specs]
    made = _physics_together(jobs, min_copies=2)
    assert [r is None for r in made] == [False, False, False, True] * 2
    for (cfg, spec, factory), got in zip(jobs, made, strict=True):
        if got is not None:
            _same_eval(got, _evaluate(cfg, spec, factory))
    # a physics evaluation alone in its env with one episode is left to _evaluate
    one = [(cfgs[0], EvalSpec("one", world="physics"), factories[0])]
    assert _physics_together(one, min_copies=1) == [None]
    assert _physics_together(jobs, min_copies=13) == [None] * len(jobs)  # 8 and 4 streams


def test_a_trials_evaluations_are_those_of_its_episodes_one_by_one(monkeypatch) -> None:  # noqa: ANN001
    flown: list[int] = []

    def counted(venv, *args):  # noqa: ANN001, ANN202
        flown.append(venv.num_envs)
        return vector_rollouts(venv, *args)

    monkeypatch.setattr("dronenav_mj.evaluate.vector_rollouts", counted)
    cfg = RunConfig(algo="qlearning", map="physics5", env={"slip": 0.3, "max_episode_steps": 8})
    evals = [
        EvalSpec("grid", episodes=3, seeded=True),
        EvalSpec("physics", world="physics", episodes=3, seeded=True),
    ]
    trial = Trial("t", cfg.to_dict(), evals)
    together = _evaluated(trial, cfg, lambda e: scrambled, {}, {})
    alone = _evaluated(trial, cfg, lambda e: scrambled, {}, {}, flown={})
    assert flown == [3]  # the physics episodes as three copies, the grid's one by one
    assert together["evals"].keys() == alone["evals"].keys() == {"grid", "physics"}
    for name in ("grid", "physics"):
        x, y = together["evals"][name], alone["evals"][name]
        assert x.keys() == y.keys()
        for key in x:
            if not (isinstance(x[key], float) and math.isnan(x[key]) and math.isnan(y[key])):
                assert x[key] == y[key], (name, key)


def test_active_steps_only_the_copies_it_names() -> None:
    venv = QuadNavVectorEnv(2, "physics5", autoreset_mode="Disabled")
    venv.reset(seed=0)
    with pytest.raises(RuntimeError, match="odometer=True"):
        venv.distance_flown  # noqa: B018
    with pytest.raises(ValueError, match="boolean array of shape"):
        venv.step([1, 1], active=[1, 0])
    before = venv.qpos
    _, reward, _, _, info = venv.step([1, 1], active=np.array([True, False]))
    assert np.array_equal(venv.qpos[1], before[1]) and info["physics_steps"][0] > 0
    assert reward[1] == 0.0 and info["_physics_steps"].tolist() == [True, False]
    assert info["_cell"].tolist() == [True, False]
    with pytest.raises(ValueError, match="autoreset_mode=DISABLED"):
        QuadNavVectorEnv(1, "physics5").step([0], active=np.array([True]))


def test_a_groups_trials_get_the_physics_evaluations_of_each_trial_alone(
    tmp_path,
    monkeypatch,  # noqa: ANN001
) -> None:
    env = {"slip": 0.3, "max_episode_steps": 8}
    evals = [
        EvalSpec("grid", episodes=2, seeded=True),
        EvalSpec("physics", world="physics", episodes=2, seeded=True),
    ]
    trials = [
        Trial(
            f"q{s}",
            {"algo": "qlearning", "map": "physics5", "episodes": 20, "seed": s, "env": env},
            evals,
            tensorboard=False,
        )
        for s in (0, 1, 2)
    ]
    flown: list[int] = []

    def counted(venv, *args):  # noqa: ANN001, ANN202
        flown.append(venv.num_envs)
        return vector_rollouts(venv, *args)

    monkeypatch.setattr("dronenav_mj.evaluate.vector_rollouts", counted)
    results = run_group([t.to_dict() for t in trials], str(tmp_path))
    assert flown == [6]  # the three trials' two episodes each, in one vector env
    assert [r["name"] for r in results] == ["q0", "q1", "q2"] and "error" not in results[0]
    for t, r in zip(trials, results, strict=True):
        cfg = RunConfig.from_dict(r["config"])
        alone = _evaluated(t, cfg, *_trained(tmp_path / t.name), flown={})
        write_json(tmp_path / "alone.json", alone["evals"])  # as result.json writes them
        assert r["evals"] == json.loads((tmp_path / "alone.json").read_text())
    assert "collision" in {o for r in results for o, _ in r["evals"]["physics"]["outcomes"]}


def test_an_evaluation_with_an_unstable_episode_is_left_to_the_single_env(monkeypatch) -> None:  # noqa: ANN001
    from dronenav_mj import evaluate

    def one_unstable(venv, *args):  # noqa: ANN001, ANN202
        streams = vector_rollouts(venv, *args)
        streams[1][0]["unstable"] = True  # what a MuJoCo warning in copy 1 would report
        return streams

    monkeypatch.setattr(evaluate, "vector_rollouts", one_unstable)
    cfg = RunConfig(algo="qlearning", map="physics5", env={"max_episode_steps": 4})
    jobs = [
        (cfg, EvalSpec("a", world="physics", episodes=1, seeded=True), lambda e: scrambled),
        (cfg, EvalSpec("b", world="physics", episodes=2, seeded=True), lambda e: scrambled),
    ]
    made = _physics_together(jobs)
    assert made[0] is not None and made[1] is None  # copy 1 is b's first episode


def test_copies_fly_the_seeded_episodes_of_a_3d_map() -> None:
    def six(obs: np.ndarray, info: dict) -> int:
        return zlib.crc32(b"b" + np.asarray(obs, dtype=np.float32).tobytes()) % 6

    kw = {"max_episode_steps": 8, "sensor_noise": 0.01}
    venv = QuadNavVectorEnv(3, "detour3d", autoreset_mode="Disabled", odometer=True, **kw)
    together = [r for rs in vector_rollouts(venv, six, 2) for r in rs]
    env = QuadNavEnv("detour3d", **kw)
    alone = [rollout(env, six, seed=2 + i) for i in range(3)]
    assert all(same(x, y) for x, y in zip(together, alone, strict=True))
    assert {"collision", "timeout"} <= {r["outcome"] for r in alone}
