"""Bad input everywhere: the CLI (real subprocesses), map files, TOML configs, `--set`, rewards,
env constructors, actions and checkpoints.

Every CLI case runs `python -m dronenav_mj ...` in a directory of its own and must exit with
code 2, print exactly one stderr line `dronenav-mj <cmd>: error: ...` naming the problem (and
the file/line/key), no traceback, nothing on stdout, and leave its directory byte-for-byte as it
was (no run directory, no eval.json, no half-written temp folder). Most subprocesses pay ~2 s
of CPU to import torch, so they run three at a time: about 45 s of CPU in all.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from dronenav_mj.envs.grid import GridNavEnv
from dronenav_mj.envs.physics import QuadNavEnv
from dronenav_mj.maps import GridMap, load_map, parse_movingai, parse_text, random_map
from dronenav_mj.mdp import RewardConfig

TINY = "...G\n.#..\n....\nS...\n"
"""4×4, one pillar at (1, 2), start (0, 0), goal (3, 3)."""
ROOT_SKIP = "runs as root, where chmod 000 does not stop reads"


def _truncate_checkpoint(case_dir: Path) -> None:
    path = case_dir / "run" / "agent.pt"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _relabel_obs_mode(case_dir: Path) -> None:
    path = case_dir / "run" / "config.json"
    config = json.loads(path.read_text())
    assert config["obs_mode"] == "paper"
    config["obs_mode"] = "relative"
    path.write_text(json.dumps(config))


def _unreadable_map(case_dir: Path) -> None:
    os.chmod(case_dir / "locked.txt", 0)


@dataclass
class Cli:
    """One CLI invocation that must fail cleanly."""

    name: str
    command_line: str
    """Arguments after `python -m dronenav_mj`, split on spaces."""
    fragments: tuple[str, ...]
    """Substrings the error line must contain (the problem, and the file/line/key)."""
    files: dict[str, str | bytes] = field(default_factory=dict)
    run: bool = False
    """Copy a trained run directory (trained with --obs paper) to ./run first."""
    prepare: Callable[[Path], None] | None = None
    xfail: str | None = None
    root_skip: bool = False

    @property
    def args(self) -> list[str]:
        """The argument list."""
        return self.command_line.split()

    @property
    def command(self) -> str:
        """The subcommand named in the error prefix."""
        return self.args[0]


RAGGED = "...G\n.#.\n....\nS...\n"
BAD_CHAR = "...G\n.#x.\n....\nS...\n"
UNREACHABLE = "..#G\n...#\n....\nS...\n"
NON_UTF8 = b"...G\n.#..\n..\xff.\nS...\n"
BIG = "G" + "." * 599 + "\n" + ("." * 600 + "\n") * 598 + "S" + "." * 599 + "\n"
MOVINGAI = "type octile\nheight 4\nwidth 4\nmap\n....\n.@..\n....\n....\n"
STACK_TWO_S = "S.\n..\n---\n.S\n.G\n"
STACK_UNEQUAL = "S.\n..\n---\n...\n..G\n...\n"
STACK_UNREACHABLE = "S.\n##\n---\n##\n##\n---\n.G\n..\n"
GOOD_SWEEP = 'algos = ["qlearning"]\nmaps = ["tiny.txt"]\nepisodes = 1\nheldout = 0\n'

TINY_FILES: dict[str, str | bytes] = {"tiny.txt": TINY}
TRAIN = "train --map tiny.txt --episodes 1 --out out"
"""A valid tiny training command: each case below adds one bad thing to it."""

CLI_CASES = [
    # ---------------------------------------------------------- map files (maps show: fast)
    Cli("map-ragged", "maps show m.txt", ("m.txt:2", "ragged"), {"m.txt": RAGGED}),
    Cli("map-bad-char", "maps show m.txt", ("m.txt:2:3", "'x'"), {"m.txt": BAD_CHAR}),
    Cli("map-unreachable", "maps show m.txt", ("m.txt", "not reachable"), {"m.txt": UNREACHABLE}),
    Cli("map-non-utf8", "maps show m.txt", ("m.txt:3", "UTF-8"), {"m.txt": NON_UTF8}),
    Cli(
        "map-3d-two-s",
        "maps show m.txt",
        ("m.txt:4:2", "layer 1", "second 'S'"),
        {"m.txt": STACK_TWO_S},
    ),
    Cli(
        "map-3d-unequal",
        "maps show m.txt",
        ("m.txt:4", "layer 1 has 3 rows"),
        {"m.txt": STACK_UNEQUAL},
    ),
    Cli(
        "map-3d-unreachable",
        "maps show m.txt",
        ("m.txt:7:2", "layer 2", "not reachable"),
        {"m.txt": STACK_UNREACHABLE},
    ),
    Cli("map-3d-spec", "maps show random3d:6:2:0.2", ("random3d:N:H:DENSITY:SEED",)),
    Cli("map-3d-hover", f"{TRAIN} --map random3d:5:3:0.2:0 --set allow_wait=true", ("allow_wait",)),
    Cli("map-binary", "maps show m.txt", ("m.txt", "binary"), {"m.txt": b"S\x00G\n"}),
    Cli("map-empty", "maps show m.txt", ("m.txt", "empty"), {"m.txt": "\n\n"}),
    Cli("map-n-below-2", "maps show random:1:0.1:0", ("random:1:0.1:0", "size")),
    Cli("map-absurd-n-spec", "maps show random:100000:0.1:0", ("100000", "size")),
    Cli("map-absurd-n-file", "maps show big.txt", ("big.txt", "600"), {"big.txt": BIG}),
    Cli("map-start-on-pillar", "maps show paper10 --start 5,8", ("(5, 8)", "obstacle")),
    Cli("map-movingai-no-pair", "maps show m.map", ("m.map", "--start"), {"m.map": MOVINGAI}),
    Cli("map-missing-file", "maps show nowhere.txt", ("nowhere.txt", "neither")),
    Cli("map-is-directory", "maps show .", ("directory",)),
    # ---------------------------------------------------------- train: flags, maps, --set
    Cli("train-unknown-algo", f"{TRAIN} --algo sarsa", ("'sarsa'", "algo"), TINY_FILES),
    Cli(
        "train-start-on-pillar",
        f"{TRAIN} --start 1,2",
        ("tiny.txt", "(1, 2)", "obstacle"),
        TINY_FILES,
    ),
    Cli(
        "train-unreadable-map",
        "train --map locked.txt --episodes 1 --out out",
        ("locked.txt", "read"),
        {"locked.txt": TINY},
        prepare=_unreadable_map,
        root_skip=True,
    ),
    Cli(
        "train-episodes-zero",
        "train --map tiny.txt --episodes 0 --out out",
        ("--episodes", "'0'"),
        TINY_FILES,
    ),
    Cli(
        "train-negative-seed",
        f"{TRAIN} --seed -1",
        ("--seed", "'-1'"),
        TINY_FILES,
    ),
    Cli("train-set-lr-abc", f"{TRAIN} --algo dqn --set lr=abc", ("lr", "'abc'"), TINY_FILES),
    Cli(
        "train-set-reward-inf",
        f"{TRAIN} --set reward.step=inf",
        ("reward.step", "finite"),
        TINY_FILES,
    ),
    Cli(
        "train-physics-wind-nan",
        f"{TRAIN} --world physics --set wind=nan",
        ("wind", "finite"),
        TINY_FILES,
    ),
    Cli(
        "train-out-is-a-file",
        "train --map tiny.txt --episodes 1 --out taken",
        ("taken", "not a directory"),
        {**TINY_FILES, "taken": "precious"},
    ),
    # ---------------------------------------------------------- train --config TOML
    Cli(
        "toml-unknown-key",
        "train --config c.toml --out out",
        ("c.toml", "'epochs'"),
        {**TINY_FILES, "c.toml": 'map = "tiny.txt"\nepochs = 3\n'},
    ),
    Cli(
        "toml-syntax",
        "train --config c.toml --out out",
        ("c.toml", "line 2"),
        {"c.toml": 'map = "tiny.txt"\nepisodes = = 3\n'},
    ),
    Cli("toml-missing", "train --config none.toml --out out", ("none.toml", "not found")),
    Cli(
        "toml-wrong-type",
        "train --config c.toml --out out",
        ("c.toml", "episodes", "'ten'"),
        {**TINY_FILES, "c.toml": 'map = "tiny.txt"\nepisodes = "ten"\n'},
    ),
    Cli(
        "toml-negative-episodes",
        "train --config c.toml --out out",
        ("c.toml", "episodes", "-5"),
        {**TINY_FILES, "c.toml": 'map = "tiny.txt"\nepisodes = -5\n'},
    ),
    Cli(
        "toml-reward-nan",
        "train --config c.toml --out out",
        ("c.toml", "goal", "finite"),
        {**TINY_FILES, "c.toml": 'map = "tiny.txt"\nepisodes = 1\n[reward]\ngoal = nan\n'},
    ),
    # ---------------------------------------------------------- eval of a damaged run
    Cli(
        "eval-truncated-checkpoint",
        "eval run --episodes 1",
        ("agent.pt", "corrupt"),
        run=True,
        prepare=_truncate_checkpoint,
    ),
    Cli(
        "eval-obs-size-mismatch",
        "eval run --episodes 1",
        ("obs", "4", "8"),
        run=True,
        prepare=_relabel_obs_mode,
    ),
    # ---------------------------------------------------------- sweep, reproduce, video
    Cli(
        "sweep-invalid-toml",
        "sweep s.toml --out out",
        ("s.toml", "invalid TOML"),
        {"s.toml": 'algos = ["qlearning"\n'},
    ),
    Cli(
        "sweep-out-is-a-file",
        "sweep s.toml --out taken",
        ("taken", "not a directory"),
        {**TINY_FILES, "s.toml": GOOD_SWEEP, "taken": "x"},
    ),
    Cli(
        "reproduce-unknown-profile",
        "reproduce --profile nope --out out",
        ("--profile", "'nope'"),
    ),
    Cli(
        "video-bad-size",
        "video --policy astar --map tiny.txt --size 5x5 --out v.mp4",
        ("--size", "5x5"),
        TINY_FILES,
    ),
    Cli(
        "video-bad-extension",
        "video --policy astar --map tiny.txt --out v.avi",
        ("v.avi", ".mp4"),
        TINY_FILES,
    ),
]


def _snapshot(root: Path) -> dict[str, str | None]:
    """Every path under `root` with a hash of its bytes (None for folders and unreadable files)."""
    out: dict[str, str | None] = {}
    for path in sorted(root.rglob("*")):
        key = str(path.relative_to(root))
        if path.is_dir():
            out[key] = None
            continue
        try:
            out[key] = hashlib.sha256(path.read_bytes()).hexdigest()
        except PermissionError:
            out[key] = f"unreadable:{path.stat().st_size}"
    return out


@dataclass
class Outcome:
    """What one CLI case did."""

    returncode: int
    stdout: str
    stderr: str
    before: dict[str, str | None]
    after: dict[str, str | None]


def _active(case: Cli) -> bool:
    return not (case.root_skip and os.geteuid() == 0)


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished one-episode Q-learning run on TINY with the paper observations."""
    from dronenav_mj.cli import main

    root = tmp_path_factory.mktemp("trained")
    (root / "tiny.txt").write_text(TINY)
    out = root / "run"
    args = ["train", "--map", str(root / "tiny.txt"), "--episodes", "2", "--obs", "paper"]
    assert main([*args, "--out", str(out), "--no-progress"]) == 0
    return out


@pytest.fixture(scope="module")
def cli_outcomes(tmp_path_factory: pytest.TempPathFactory, trained_run: Path) -> dict:
    """Run every active CLI case, a few at a time, each in a fresh directory of its own."""
    root = tmp_path_factory.mktemp("cli")
    jobs = {}
    for case in filter(_active, CLI_CASES):
        case_dir = root / case.name
        case_dir.mkdir()
        for name, content in case.files.items():
            path = case_dir / name
            if isinstance(content, bytes):
                path.write_bytes(content)
            else:
                path.write_text(content)
        if case.run:
            shutil.copytree(trained_run, case_dir / "run")
        if case.prepare is not None:
            case.prepare(case_dir)
        jobs[case.name] = (case, case_dir, _snapshot(case_dir))

    def run(name: str) -> Outcome:
        case, case_dir, before = jobs[name]
        proc = subprocess.run(
            [sys.executable, "-m", "dronenav_mj", *case.args],
            cwd=case_dir,
            capture_output=True,
            text=True,
        )
        return Outcome(proc.returncode, proc.stdout, proc.stderr, before, _snapshot(case_dir))

    with ThreadPoolExecutor(max_workers=3) as pool:
        return dict(zip(jobs, pool.map(run, jobs)))


def _param(case: Cli) -> object:
    marks = []
    if case.xfail:
        marks.append(pytest.mark.xfail(strict=True, reason=case.xfail))
    if case.root_skip:
        marks.append(pytest.mark.skipif(os.geteuid() == 0, reason=ROOT_SKIP))
    return pytest.param(case, id=case.name, marks=marks)


@pytest.mark.parametrize("case", [_param(c) for c in CLI_CASES])
def test_cli_rejects_bad_input_cleanly(case: Cli, cli_outcomes: dict) -> None:
    """Exit 2, one `dronenav-mj CMD: error: ...` line naming the problem, nothing written."""
    got: Outcome = cli_outcomes[case.name]
    assert "Traceback" not in got.stderr, got.stderr
    assert got.returncode == 2, got.stderr
    lines = got.stderr.strip().splitlines()
    assert len(lines) == 1, got.stderr
    line = lines[0]
    assert line.startswith(f"dronenav-mj {case.command}: error: "), line
    for fragment in case.fragments:
        assert fragment.lower() in line.lower(), f"{fragment!r} not in {line!r}"
    assert got.stdout == "", got.stdout
    assert got.after == got.before, "the command created or changed files"


# ------------------------------------------------------------------ map files and parsers


@pytest.mark.parametrize(
    "text, fragment",
    [
        (RAGGED, "src:2: row has 3 columns"),
        (BAD_CHAR, "src:2:3: unknown character 'x'"),
        ("S..G\n....\n.S..\n....\n", "src:3:2: second 'S'"),
        ("S...\n....\n....\n....\n", "no 'G'"),
        ("S..G\n....\n", "must be square"),
        (UNREACHABLE, "not reachable"),
        ("", "empty map"),
    ],
    ids=["ragged", "unknown-char", "two-starts", "no-goal", "not-square", "unreachable", "empty"],
)
def test_parse_text_names_source_and_line(text: str, fragment: str) -> None:
    """Malformed text maps are a ValueError naming the source (and line:column)."""
    with pytest.raises(ValueError, match="^src") as exc:
        parse_text(text, "src")
    assert fragment in str(exc.value)


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("type octile\nheight 4\nwidth 5\nmap\n", "square"),
        ("type octile\nheight four\nwidth 4\nmap\n", "'height' is not a number"),
        ("colour blue\nmap\n", "src:1: bad header"),
        ("type octile\nheight 2\nwidth 2\n", "no 'map' line"),
        ("type octile\nheight 2\nwidth 2\nmap\n.?\n..\n", "src:5:2: unknown character"),
    ],
    ids=["not-square", "height-nan", "bad-header", "no-map-line", "bad-char"],
)
def test_parse_movingai_errors(text: str, fragment: str) -> None:
    """Broken Moving AI headers and rows name the source and the line."""
    with pytest.raises(ValueError, match=fragment):
        parse_movingai(text, "src", start=(0, 0), goal=(1, 1))


def test_map_file_errors(tmp_path: Path) -> None:
    """A missing file, a directory, non-UTF-8 and binary bytes are each a clear ValueError."""
    with pytest.raises(ValueError, match="neither a built-in map"):
        load_map(tmp_path / "missing.txt")
    with pytest.raises(ValueError, match="is a directory"):
        load_map(tmp_path)
    (tmp_path / "latin1.txt").write_bytes(NON_UTF8)
    with pytest.raises(ValueError, match=r"latin1\.txt:3: not UTF-8"):
        load_map(tmp_path / "latin1.txt")
    (tmp_path / "bin.txt").write_bytes(b"S\x00G")
    with pytest.raises(ValueError, match="binary data"):
        load_map(tmp_path / "bin.txt")


@pytest.mark.skipif(os.geteuid() == 0, reason=ROOT_SKIP)
def test_unreadable_map_file(tmp_path: Path) -> None:
    """A map file without read permission is a ValueError naming it."""
    path = tmp_path / "locked.txt"
    path.write_text(TINY)
    path.chmod(0)
    try:
        with pytest.raises(ValueError, match=r"locked\.txt: cannot read"):
            load_map(path)
    finally:
        path.chmod(0o644)


@pytest.mark.parametrize(
    "build, fragment",
    [
        (lambda: GridMap(1, frozenset(), (0, 0), (0, 0)), "at least 2"),
        (lambda: GridMap(0, frozenset(), (0, 0), (1, 1)), "at least 2"),
        (lambda: GridMap(10**9, frozenset(), (0, 0), (1, 1)), "exceeds the maximum"),
        (lambda: GridMap(2.0, frozenset(), (0, 0), (1, 1)), "must be an integer"),
        (lambda: GridMap(3, frozenset({(1, 1)}), (1, 1), (2, 2)), r"start \(1, 1\) is on an"),
        (lambda: GridMap(3, frozenset({(5, 5)}), (0, 0), (2, 2)), "outside"),
        (lambda: GridMap(3, frozenset(), (0, 0), (0, 0)), "same cell"),
        (lambda: GridMap(3, frozenset(), (0, 0), (1.5, 2)), "integer coordinates"),
        (lambda: random_map(1, 0.1, 0), "map size"),
        (lambda: random_map(10**6, 0.1, 0), "map size"),
        (lambda: random_map(5, math.nan, 0), "density"),
        (lambda: load_map("random:5:0.2"), "random:N:DENSITY:SEED"),
        (lambda: load_map("paper10", start=(4, 6)), r"paper10: start \(4, 6\) is on an obstacle"),
    ],
    ids=[
        "n1",
        "n0",
        "absurd-n",
        "float-n",
        "start-on-pillar",
        "obstacle-outside",
        "start-is-goal",
        "float-goal",
        "random-n1",
        "random-absurd-n",
        "random-nan-density",
        "bad-random-spec",
        "builtin-start-on-pillar",
    ],
)
def test_gridmap_rejects(build: Callable[[], object], fragment: str) -> None:
    """Invalid maps fail at construction with the reason."""
    with pytest.raises(ValueError, match=fragment):
        build()


# ------------------------------------------------------------------ rewards and constructors


@pytest.mark.parametrize(
    "reward, fragment",
    [
        ({"goal": math.nan}, "goal must be finite"),
        ({"collision": -math.inf}, "collision must be finite"),
        ({"step": math.inf}, "step must be finite"),
        ({"bonus": 1.0}, "unknown reward key 'bonus'"),
        ({"goal": "10"}, "goal must be a number"),
        ({"off_grid": True}, "off_grid must be a number"),
        ([1.0, 2.0], "RewardConfig or a dict"),
    ],
    ids=["nan", "minus-inf", "inf", "unknown-key", "string", "bool", "list"],
)
def test_bad_reward_configs(reward: object, fragment: str) -> None:
    """Non-finite, unknown or non-numeric reward weights are rejected by name."""
    with pytest.raises(ValueError, match=fragment):
        GridNavEnv(parse_text(TINY), reward=reward)


def test_reward_config_rejects_nan_directly() -> None:
    """RewardConfig itself validates (not only the env)."""
    with pytest.raises(ValueError, match="distance_shaping must be finite"):
        RewardConfig(distance_shaping=math.nan)


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"max_episode_steps": 0}, "max_episode_steps"),
        ({"max_episode_steps": -3}, "max_episode_steps"),
        ({"max_episode_steps": 2.5}, "max_episode_steps"),
        ({"obs_mode": "pixels"}, "obs_mode 'pixels'"),
        ({"obs_mode": "patch", "patch_size": 4}, "patch_size"),
        ({"start_goal": "anywhere"}, "start_goal 'anywhere'"),
        ({"start": (1, 2)}, r"start \(1, 2\) is on an obstacle"),
        ({"goal": (7, 7)}, "outside"),
        ({"render_mode": "human"}, "render_mode 'human'"),
        ({"cell_pixels": 0}, "cell_pixels"),
        ({"map": "nowhere.txt"}, "neither a built-in map"),
    ],
    ids=lambda v: "-".join(v) if isinstance(v, dict) else "",
)
def test_grid_env_constructor_rejects(kwargs: dict, fragment: str) -> None:
    """GridNavEnv validates every argument at construction."""
    kwargs = {"map": parse_text(TINY), **kwargs}
    with pytest.raises(ValueError, match=fragment):
        GridNavEnv(**kwargs)


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"wind": math.nan}, "wind must be finite"),
        ({"wind": -1.0}, "wind must be finite and >= 0"),
        ({"gust": math.inf}, "gust must be finite"),
        ({"sensor_noise": -0.1}, "sensor_noise"),
        ({"mass_jitter": 1.0}, "mass_jitter must be below 1"),
        ({"wind": "strong"}, "wind must be a number"),
        ({"max_action_time": 0.0}, "max_action_time"),
        ({"cell_size": math.nan}, "cell_size"),
        ({"altitude": -1.0}, "altitude"),
        ({"render_camera": "selfie"}, "render_camera 'selfie'"),
        ({"render_width": 0}, "render_width"),
    ],
    ids=lambda v: "-".join(v) if isinstance(v, dict) else "",
)
def test_quad_env_constructor_rejects(kwargs: dict, fragment: str) -> None:
    """QuadNavEnv validates disturbances, geometry and rendering arguments up front."""
    with pytest.raises(ValueError, match=fragment):
        QuadNavEnv(parse_text(TINY), **kwargs)


# ------------------------------------------------------------------ actions and resets


@pytest.fixture(scope="module")
def envs() -> Iterator[dict[str, object]]:
    """One env of each world on TINY."""
    grid = parse_text(TINY)
    made = {"grid": GridNavEnv(grid), "physics": QuadNavEnv(grid)}
    yield made
    for env in made.values():
        env.close()


BAD_ACTIONS = [7, -1, 4, 2.5, math.nan, "up", None, np.array([1, 2])]


@pytest.mark.parametrize("world", ["grid", "physics"])
@pytest.mark.parametrize("action", BAD_ACTIONS, ids=lambda a: repr(a).replace(" ", ""))
def test_action_outside_the_space(envs: dict, world: str, action: object) -> None:
    """step() with anything but 0..3 is a ValueError naming the value, and nothing moves."""
    env = envs[world]
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be an integer in 0..3"):
        env.step(action)
    assert env.cell == (0, 0)
    env.step(np.int64(0))  # a numpy integer is a fine action
    assert env.cell == (0, 1)


@pytest.mark.parametrize(
    "options, fragment",
    [
        ({"start": (1, 2)}, r"start \(1, 2\) is on an obstacle"),
        ({"start": (0, 0), "goal": (0, 0)}, "same cell"),
        ({"goal": (4, 4)}, "outside"),
        ({"start": 5}, "start must be an"),
        ({"start": (0.5, 0)}, "integer coordinates"),
        ({"begin": (0, 0)}, "unknown reset option 'begin'"),
    ],
    ids=["start-on-pillar", "same-cell", "goal-outside", "not-a-pair", "float", "unknown"],
)
def test_bad_reset_options(envs: dict, options: dict, fragment: str) -> None:
    """reset(options=...) validates the start/goal it is given, in both worlds."""
    for env in envs.values():
        with pytest.raises(ValueError, match=fragment):
            env.reset(seed=0, options=options)


# ------------------------------------------------------------------ checkpoints


@pytest.fixture(scope="module")
def saved_dqn(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A DQN checkpoint for the paper observations (size 4)."""
    from dronenav_mj.agents.base import EnvSpec, save_checkpoint
    from dronenav_mj.agents.registry import make_agent

    env = GridNavEnv(parse_text(TINY), obs_mode="paper")
    agent = make_agent("dqn", EnvSpec.of_env(env), seed=0)
    path = tmp_path_factory.mktemp("ckpt") / "agent.pt"
    save_checkpoint(path, agent.state_dict())
    return path


def test_checkpoint_for_another_obs_size(saved_dqn: Path) -> None:
    """Loading into an env of another observation size is a CheckpointError, not a crash."""
    from dronenav_mj.agents.base import CheckpointError, EnvSpec
    from dronenav_mj.agents.registry import load_agent

    spec = EnvSpec.of_env(GridNavEnv(parse_text(TINY), obs_mode="relative"))
    with pytest.raises(CheckpointError, match="obs size 4, env has 8"):
        load_agent(saved_dqn, spec)


@pytest.mark.parametrize("keep", [0, 10, 0.5], ids=["empty", "10-bytes", "half"])
def test_truncated_checkpoint(saved_dqn: Path, tmp_path: Path, keep: float) -> None:
    """A truncated agent.pt is a CheckpointError naming the file."""
    from dronenav_mj.agents.base import CheckpointError
    from dronenav_mj.agents.registry import load_agent

    data = saved_dqn.read_bytes()
    path = tmp_path / "agent.pt"
    path.write_bytes(data[: int(len(data) * keep) if isinstance(keep, float) else keep])
    with pytest.raises(CheckpointError, match=r"agent\.pt: corrupt or unreadable"):
        load_agent(path)
