"""The `dronenav-mj` command: train, eval, maps (and more subcommands as they land)."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

EXIT_USAGE = 2


class UserError(Exception):
    """An error in what the user asked for: reported as one line, exit code 2."""


def _cell(text: str) -> tuple[int, ...]:
    parts = text.split(",")
    try:
        if len(parts) not in (2, 3):
            raise ValueError
        return tuple(int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected X,Y (two integers) or X,Y,Z on a 3D map, got {text!r}"
        ) from None


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _sections(text: str) -> tuple[str, ...]:
    return tuple(name.strip() for name in text.split(","))


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return value


def _size(text: str) -> tuple[int, int]:
    parts = text.lower().split("x")
    try:
        if len(parts) != 2:
            raise ValueError
        w, h = int(parts[0]), int(parts[1])
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH, got {text!r}") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise argparse.ArgumentTypeError(f"size {text!r} out of range (16..4096 per side)")
    return w, h


class _Help(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Help that shows every default (those left to the run config are named in the text)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if action.default in (None, argparse.SUPPRESS) or "(default" in text:
            return text
        if isinstance(action, argparse._StoreTrueAction):  # an off switch: nothing to show
            return text
        if isinstance(action.default, list) and not action.default:
            return text
        return super()._get_help_string(action)


def default_workers() -> int:
    """The CPU cores this process may run on (its affinity mask, else the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage dump), exit code 2, and help built on demand."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _Help)
        super().__init__(*args, **kwargs)
        self.lazy_help: Any = None
        """Called once before help is shown: fills in text that needs heavy imports."""

    def error(self, message: str) -> None:  # type: ignore[override]
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)

    def format_help(self) -> str:
        if self.lazy_help is not None:
            self.lazy_help(self)
            self.lazy_help = None
        return super().format_help()


RUN_FLAGS = {
    "algo",
    "world",
    "map",
    "episodes",
    "seed",
    "obs",
    "start_goal",
    "num_envs",
    "max_env_steps",
}
"""train flags whose default comes from RunConfig (or the --config file)."""


def _train_help(parser: argparse.ArgumentParser) -> None:
    """Name RunConfig's defaults in the train flags and list every `--set` key."""
    from dronenav_mj.train import RunConfig

    defaults = RunConfig()
    for action in parser._actions:
        if action.dest in RUN_FLAGS and action.default is None:
            value = getattr(defaults, "obs_mode" if action.dest == "obs" else action.dest)
            action.help = f"{action.help or ''} (default: {value}, or the --config file)".strip()
    parser.epilog = set_keys_help()


def _set_help(parser: argparse.ArgumentParser) -> None:
    parser.epilog = set_keys_help(agents=False)


def _profile_text(name: str) -> str:
    """What a reproduce profile runs, in a few words."""
    from dronenav_mj.experiments.multi import multi_text
    from dronenav_mj.experiments.reproduce import PROFILES

    p = PROFILES[name]
    if not p.paper:
        return multi_text(p.multi) if p.multi else p.name
    extras = [f"{p.random_maps} random map{'s' * (p.random_maps != 1)}"] if p.random_maps else []
    extras.append("the DQN family" if p.family else "no DQN-family ablations")
    if p.multi:
        extras.append(f"the multi-drone section ({multi_text(p.multi)})")
    return f"{p.seeds} seeds x {p.episodes} episodes on {p.map}, {', '.join(extras)}"


def set_keys_help(agents: bool = True) -> str:
    """Every `--set` key with its default and meaning: per algorithm, reward and env keys."""
    from dronenav_mj.docstrings import settings_help
    from dronenav_mj.mdp import RewardConfig
    from dronenav_mj.train import GRID_ENV_KEYS, PHYSICS_ENV_KEYS

    lines = ["--set KEY=VALUE keys (default shown):"]
    if agents:
        from dronenav_mj.agents.registry import REGISTRY, known_algos

        by_config: dict[type, list[str]] = {}
        for name in known_algos():
            config_cls, _, preset = REGISTRY[name]
            shown = " ".join(f"{k}={v}" for k, v in preset.items())
            by_config.setdefault(config_cls, []).append(f"{name} ({shown})" if shown else name)
        for config_cls, names in by_config.items():
            lines += ["", f"--algo {', '.join(names)}:", *settings_help(config_cls)]
    lines += ["", "rewards (any algo):", *settings_help(RewardConfig, prefix="reward.")]
    grid = " ".join(f"{k}={v}" for k, v in GRID_ENV_KEYS.items())
    physics = " ".join(f"{k}={v}" for k, v in PHYSICS_ENV_KEYS.items())
    lines += ["", "env (0 = the env's default):", f"  {grid}", "env (--world physics only):"]
    lines.append(f"  {physics}")
    return "\n".join(lines)


def _start_goal(p: argparse.ArgumentParser, default: str) -> None:
    """The --start and --goal X,Y options."""
    for name in ("--start", "--goal"):
        p.add_argument(
            name, type=_cell, default=None, help=f"X,Y, or X,Y,Z on a 3D map (default: {default})"
        )


def build_parser() -> argparse.ArgumentParser:
    """The argparse tree of every subcommand."""
    from dronenav_mj import __version__

    parser = _Parser(
        prog="dronenav-mj", description="Drone navigation benchmark: grid world and MuJoCo physics."
    )
    parser.add_argument("--version", action="version", version=f"dronenav-mj {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("train", help="train an agent and write a run directory")
    p.lazy_help = _train_help
    p.add_argument(
        "--algo", default=None, help="qlearning, dqn, ... (`dronenav-mj algos` lists them all)"
    )
    p.add_argument("--world", choices=["grid", "physics"], default=None, help="world to train in")
    p.add_argument("--map", default=None, help="built-in name, random:N:DENSITY:SEED or a file")
    p.add_argument("--episodes", type=_positive_int, default=None, help="training episodes")
    p.add_argument("--seed", type=_seed, default=None, help="seed of agent and env")
    p.add_argument(
        "--max-env-steps",
        type=_seed,
        default=None,
        metavar="STEPS",
        help="env-step budget: stop after this many env steps (0: none)",
    )
    p.add_argument(
        "--seeds",
        default=None,
        metavar="LIST",
        help="one run per seed (0,3 or 0-9) into OUT/seed-S, trained in lockstep where possible",
    )
    p.add_argument(
        "--group-size",
        type=_positive_int,
        default=None,
        metavar="K",
        help="with --seeds: runs per lockstep group (default: all)",
    )
    p.add_argument(
        "--obs", choices=["paper", "relative", "patch"], default=None, help="observation mode"
    )
    p.add_argument(
        "--start-goal",
        choices=["fixed", "random"],
        default=None,
        help="the map's start and goal, or random reachable pairs each episode",
    )
    _start_goal(p, "the map's")
    p.add_argument(
        "--num-envs",
        type=_positive_int,
        default=None,
        help="train from N env copies stepped together (a vector env)",
    )
    p.add_argument("--config", type=Path, default=None, help="TOML file of run settings")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an agent, reward.* or env setting (repeatable; keys listed below)",
    )
    p.add_argument("--out", type=Path, default=None, help="the new run directory")
    p.add_argument(
        "--resume",
        type=Path,
        default=None,
        metavar="DIR",
        help="continue an interrupted run (its saved config wins)",
    )
    p.add_argument(
        "--checkpoint-every",
        type=_positive_int,
        default=100,
        metavar="EPISODES",
        help="episodes between resume checkpoints",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--no-tensorboard",
        action="store_true",
        help="write no TensorBoard event files (written when tensorboard is installed)",
    )

    p = sub.add_parser("eval", help="evaluate a trained run greedily")
    p.lazy_help = _set_help
    p.add_argument("run_dir", type=Path, help="a trained run directory")
    p.add_argument(
        "--world", choices=["grid", "physics"], default=None, help="(default: the run's world)"
    )
    p.add_argument("--map", default=None, help="(default: the run's map)")
    p.add_argument("--episodes", type=_positive_int, default=10, help="greedy episodes")
    p.add_argument(
        "--start-goal",
        choices=["fixed", "random"],
        default=None,
        help="(default: the run's start/goal mode)",
    )
    _start_goal(p, "the run's")
    p.add_argument("--seed", type=_seed, default=0, help="seed of the first episode")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a reward.* or env setting (repeatable; keys listed below)",
    )
    p.add_argument(
        "--json", type=Path, default=None, help="output file (default RUN_DIR/eval.json)"
    )

    p = sub.add_parser("video", help="record a video of a policy flying a map")
    p.add_argument("run_dir", type=Path, nargs="?", default=None, help="a trained run directory")
    p.add_argument(
        "--policy",
        choices=["astar", "random"],
        default=None,
        help="a named policy instead of a run",
    )
    p.add_argument(
        "--world",
        choices=["grid", "physics"],
        default=None,
        help="(default: the run's world; grid for --policy)",
    )
    p.add_argument("--map", default=None, help="(default: the run's map; paper10 for --policy)")
    _start_goal(p, "the map's")
    p.add_argument("--out", type=Path, required=True, help="FILE.mp4 or FILE.gif")
    p.add_argument(
        "--camera", choices=["overview", "chase", "top"], default="overview", help="physics camera"
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="env keys, e.g. airframe=cf2",
    )
    p.add_argument("--size", type=_size, default=(640, 480), help="WxH")
    p.add_argument("--episodes", type=_positive_int, default=1, help="episodes to record")
    p.add_argument("--seed", type=_seed, default=0, help="seed of the first episode")
    p.add_argument("--fps", type=_positive_int, default=30, help="frames per second")
    p.add_argument(
        "--max-steps",
        type=_positive_int,
        default=None,
        help="cut episodes after N actions (default: run them to the end)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    p = sub.add_parser("watch", help="fly a policy live in the browser (MuJoCo's web viewer)")
    p.add_argument("run_dir", type=Path, nargs="?", default=None, help="a trained run directory")
    p.add_argument(
        "--policy",
        choices=["astar", "random"],
        default=None,
        help="a named policy instead of a run",
    )
    p.add_argument("--world", choices=["physics"], default="physics", help="the world shown")
    p.add_argument("--map", default=None, help="(default: the run's map; paper10 for --policy)")
    _start_goal(p, "the map's")
    p.add_argument("--episodes", type=_positive_int, default=1, help="episodes flown live")
    p.add_argument("--seed", type=_seed, default=0, help="seed of the first episode")
    p.add_argument("--port", type=_positive_int, default=8080, help="HTTP port of the viewer")
    p.add_argument("--speed", type=float, default=1.0, help="playback speed (1 = real time)")
    p.add_argument(
        "--replays",
        type=_seed,
        default=None,
        help="replays of the recorded flights after the live ones (default: until Ctrl-C)",
    )

    p = sub.add_parser("plot", help="draw the paper's figures from run directories")
    p.add_argument("run_dirs", type=Path, nargs="+", help="trained run directories")
    p.add_argument("--out", type=Path, required=True, help="output directory for PNGs")

    p = sub.add_parser("reproduce", help="the paper's comparison, the ablations and a report")
    from dronenav_mj.experiments.reproduce import PROFILES

    group = p.add_mutually_exclusive_group()
    group.add_argument(
        "--quick",
        dest="profile",
        action="store_const",
        const="quick",
        help=f"{_profile_text('quick')} (the default profile)",
    )
    group.add_argument(
        "--full",
        dest="profile",
        action="store_const",
        const="full",
        help=f"the paper-scale run: {_profile_text('full')}",
    )
    group.add_argument(
        "--scaling",
        dest="profile",
        action="store_const",
        const="scaling",
        help="only the scalability section (--profile scaling, which --full includes)",
    )
    group.add_argument(
        "--profile",
        dest="profile",
        choices=list(PROFILES),
        help=f"a profile by name (tiny: {_profile_text('tiny')}, a smoke test; stochastic: "
        "only the stochastic, non-stationary section, which --full includes; multi: only the "
        f"multi-drone section, which --full includes: {_profile_text('multi')}; multi-tiny: "
        "its smoke test; 3d: only the 3D section (Q-learning vs DQN on two 3D maps, ten seeds), "
        "which --full includes; 3d-quick: the same with 3 seeds; 3d-tiny: its "
        "smoke test; scaling: only the scalability section (Q-learning vs DQN on random maps "
        "of 10² to 48² cells, a step budget per cell), which --full includes; scaling-tiny: "
        "its smoke test)",
    )
    from dronenav_mj.experiments.runner import DEFAULT_GROUP_SIZE

    workers = default_workers()
    p.add_argument(
        "--workers", type=_positive_int, default=workers, help="trials run at once (the cores)"
    )
    p.add_argument("--backend", choices=["local", "ray"], default="local", help="trial runner")
    p.add_argument("--address", default=None, help="Ray cluster address (ray backend)")
    p.add_argument("--no-video", action="store_true", help="no flight video in the report")
    p.add_argument(
        "--with-algo",
        action="append",
        default=[],
        metavar="ALGO",
        help="also run ALGO head to head with Q-learning and DQN (repeatable; plugins too)",
    )
    p.add_argument(
        "--interim",
        action="store_true",
        help="run nothing: report the finished trials as report-interim.md",
    )
    p.add_argument(
        "--group-size",
        type=_positive_int,
        default=DEFAULT_GROUP_SIZE,
        metavar="K",
        help="trials trained together in one lockstep group (1: each on its own)",
    )
    p.add_argument("--no-sb3", action="store_true", help="leave out the SB3 reference trials")
    from dronenav_mj.experiments.reproduce import SECTIONS

    p.add_argument(
        "--sections",
        type=_sections,
        default=None,
        metavar="LIST",
        help=f"run only these sections of the profile, a comma list of {', '.join(SECTIONS)} "
        "(default: all it has; each is timed on its own in timing.json)",
    )
    p.add_argument("--out", type=Path, required=True, help="the reproduction's directory")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    p = sub.add_parser("sweep", help="run every combination of a sweep TOML file")
    p.add_argument("file", type=Path, help="the sweep TOML file")
    p.add_argument("--backend", choices=["local", "ray"], default="local", help="trial runner")
    p.add_argument("--address", default=None, help="Ray cluster address, e.g. 127.0.0.1:6379")
    p.add_argument(
        "--workers", type=_positive_int, default=workers, help="trials run at once (the cores)"
    )
    p.add_argument(
        "--group-size",
        type=_positive_int,
        default=DEFAULT_GROUP_SIZE,
        metavar="K",
        help="trials trained together in one lockstep group (1: each on its own)",
    )
    p.add_argument("--out", type=Path, required=True, help="the sweep's directory")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    sub.add_parser("algos", help="list the algorithms (built-in and plugins) and their settings")

    from dronenav_mj.cli_multi import add_multi_parser

    add_multi_parser(sub, _positive_int, _seed, _size)

    p = sub.add_parser("maps", help="list or show maps")
    msub = p.add_subparsers(dest="maps_command", required=True)
    msub.add_parser("list", help="list the built-in maps")
    ps = msub.add_parser("show", help="show a map")
    ps.add_argument(
        "map", help="built-in name, random:N:DENSITY:SEED, random3d:N:H:DENSITY:SEED or a file"
    )
    _start_goal(ps, "the map's")
    ps.add_argument("--scen", default=None, help="Moving AI .scen file, or random[:SEED]")
    ps.add_argument("--agents", type=_positive_int, default=None, help="the first K drones")
    ps.add_argument("--json", action="store_true", help="print JSON instead of the picture")
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that both take the same way out."""


def _raise_terminated(signum: int, frame: Any) -> None:
    raise Terminated()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: run a subcommand; user errors are one line on stderr and exit code 2.

    SIGINT and SIGTERM stop any subcommand (exit 130 and 143) with what it wrote kept
    consistent: finished files are whole, an interrupted run resumes, workers are stopped.
    """
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _raise_terminated)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        handler = {
            "train": cmd_train,
            "eval": cmd_eval,
            "video": cmd_video,
            "plot": cmd_plot,
            "watch": cmd_watch,
            "reproduce": cmd_reproduce,
            "sweep": cmd_sweep,
            "maps": cmd_maps,
            "algos": cmd_algos,
            "multi": cmd_multi,
        }[args.command]
        return handler(args)
    except (UserError, ValueError, FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"dronenav-mj {args.command}: error: {message}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as exc:
        print("dronenav-mj: interrupted", file=sys.stderr)
        return 143 if isinstance(exc, Terminated) else 130
    except BrokenPipeError:  # `dronenav-mj algos | head`: the reader left, nothing is wrong
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


def _load_toml(path: Path) -> dict[str, Any]:
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    if not path.is_file():
        raise UserError(f"{path}: config file not found")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise UserError(f"{path}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: invalid TOML ({exc})") from None


TOML_TOP_KEYS = {
    "algo",
    "world",
    "map",
    "episodes",
    "seed",
    "obs",
    "start_goal",
    "start",
    "goal",
    "num_envs",
    "max_env_steps",
}
TOML_TABLES = {"agent", "reward", "env"}


def run_config_from_args(args: argparse.Namespace) -> Any:
    """Merge defaults, the TOML file, the flags and `--set` into a RunConfig."""
    from dronenav_mj.train import RunConfig, split_overrides

    cfg = RunConfig()
    values: dict[str, Any] = {}
    if args.config is not None:
        data = _load_toml(args.config)
        for key, value in data.items():
            if key in TOML_TABLES:
                if not isinstance(value, dict):
                    raise UserError(f"{args.config}: [{key}] must be a table")
                values[key] = dict(value)
            elif key in TOML_TOP_KEYS:
                values["obs_mode" if key == "obs" else key] = value
            else:
                known = ", ".join(sorted(TOML_TOP_KEYS | TOML_TABLES))
                raise UserError(f"{args.config}: unknown key {key!r} (known: {known})")
    flag_map = {
        "algo": args.algo,
        "world": args.world,
        "map": args.map,
        "episodes": args.episodes,
        "seed": args.seed,
        "obs_mode": args.obs,
        "start_goal": args.start_goal,
        "start": args.start,
        "goal": args.goal,
        "num_envs": args.num_envs,
        "max_env_steps": args.max_env_steps,
    }
    if args.config is not None:
        try:
            _check_run_config(_apply(RunConfig(), values))
        except ValueError as exc:
            raise UserError(f"{args.config}: {exc}") from None
    values.update({k: v for k, v in flag_map.items() if v is not None})
    cfg = _apply(cfg, values)
    agent, reward, env = split_overrides(args.overrides, cfg.world)
    cfg = _apply(
        cfg,
        {
            "agent": {**cfg.agent, **agent},
            "reward": {**cfg.reward, **reward},
            "env": {**cfg.env, **env},
        },
    )
    _check_run_config(cfg)
    return cfg


def _apply(cfg: Any, values: dict[str, Any]) -> Any:
    """The run config with `values` in place of its fields (start and goal as tuples)."""
    import dataclasses

    changed = {
        key: tuple(value) if key in ("start", "goal") and value is not None else value
        for key, value in values.items()
    }
    return dataclasses.replace(cfg, **changed)


def _check_run_config(cfg: Any) -> None:
    """ValueError naming the first bad value of a run config (types, ranges, agent keys)."""
    from dronenav_mj.agents.registry import agent_config

    for key, expected in (
        ("episodes", int),
        ("seed", int),
        ("max_env_steps", int),
        ("algo", str),
        ("map", str),
    ):
        value = getattr(cfg, key)
        if isinstance(value, bool) or not isinstance(value, expected):
            raise ValueError(f"{key} must be {expected.__name__}, got {value!r}")
    cfg.validate()
    if cfg.algo != "sb3-dqn":
        agent_config(cfg.algo, cfg.agent)


def cmd_train(args: argparse.Namespace) -> int:
    """`train`: one run directory."""
    import torch

    from dronenav_mj.train import train_run

    torch.set_num_threads(1)
    if args.group_size is not None and args.seeds is None:
        raise UserError("--group-size applies to --seeds runs only")
    if args.resume is not None:
        if args.seeds is not None:
            raise UserError("--resume continues one run: resume each OUT/seed-S of --seeds alone")
        if args.out is not None or args.config is not None or args.overrides:
            raise UserError(
                "--resume continues a run as it was configured: give no --out, --config or --set"
            )
        summary = train_run(
            None,
            args.resume,
            progress=not args.no_progress,
            resume=True,
            checkpoint_every=args.checkpoint_every,
            tensorboard=False if args.no_tensorboard else None,
        )
        print(f"resumed and finished {args.resume}: {summary['episodes']} episodes")
        return 0
    if args.out is None:
        raise UserError("train needs --out DIR (or --resume DIR)")
    cfg = run_config_from_args(args)
    if args.seeds is not None:
        return _train_seeds(args, cfg)
    summary = train_run(
        cfg,
        args.out,
        progress=not args.no_progress,
        checkpoint_every=args.checkpoint_every,
        tensorboard=False if args.no_tensorboard else None,
    )
    print(
        f"trained {cfg.algo} on {cfg.map} ({cfg.world}) for {summary['episodes']} episodes, "
        f"{summary['env_steps']} steps in {summary['wall_s']:.1f}s; "
        f"last-100 success {summary['final_success_rate']:.2f}, "
        f"collisions {summary['total_collisions']}  -> {args.out}"
    )
    return 0


def _train_seeds(args: argparse.Namespace, cfg: Any) -> int:
    """`train --seeds`: one run directory per seed, OUT/seed-S."""
    from dronenav_mj.lockstep import parse_seeds, train_seeds

    if args.seed is not None:
        raise UserError("give --seed or --seeds, not both")
    seeds = parse_seeds(args.seeds)
    summaries = train_seeds(
        cfg, seeds, args.out, args.group_size or 0, progress=not args.no_progress
    )
    for seed, summary in summaries.items():
        print(
            f"seed {seed}: {summary['episodes']} episodes, {summary['env_steps']} steps, "
            f"last-100 success {summary['final_success_rate']:.2f} -> {args.out / f'seed-{seed}'}"
        )
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    """`eval`: greedy episodes of a trained run; prints a table and writes JSON."""
    import torch

    from dronenav_mj.agents.registry import load_agent
    from dronenav_mj.evaluate import EVAL_KEYS, agent_policy, evaluate
    from dronenav_mj.train import env_from_config, load_run_config, split_overrides, write_json

    torch.set_num_threads(1)
    cfg = load_run_config(args.run_dir)
    world = args.world or cfg.world
    agent = load_agent(args.run_dir / "agent.pt")
    _, reward, env_kw = split_overrides(args.overrides, world)
    if reward:
        cfg = _apply(cfg, {"reward": {**cfg.reward, **reward}})
    cfg = _apply(cfg, {"env": {**cfg.env, **env_kw}})
    overrides: dict[str, Any] = {}
    if args.map is not None:
        overrides.update(map=args.map, start=args.start, goal=args.goal)
    elif args.start is not None or args.goal is not None:
        overrides.update(start=args.start or cfg.start, goal=args.goal or cfg.goal)
    if args.start_goal is not None:
        overrides["start_goal"] = args.start_goal
    env = env_from_config(cfg, world=world, **overrides)
    if env.observation_space.shape[0] != agent.spec.obs_dim:
        raise UserError(
            f"agent expects observations of size {agent.spec.obs_dim}, env gives "
            f"{env.observation_space.shape[0]}"
        )
    result = evaluate(env, agent_policy(agent), episodes=args.episodes, seed=args.seed)
    env.close()
    out = args.json or (args.run_dir / "eval.json")
    if out.exists() and out.is_dir():
        raise UserError(f"{out}: is a directory")
    result["world"] = world
    result["map"] = args.map or (cfg.map if isinstance(cfg.map, str) else cfg.map.name)
    write_json(out, result)
    print(f"{'metric':<16} value")
    for key in EVAL_KEYS:
        value = result[key]
        print(f"{key:<16} {value:.3f}" if isinstance(value, float) else f"{key:<16} {value}")
    print(f"-> {out}")
    return 0


def cmd_video(args: argparse.Namespace) -> int:
    """`video`: an MP4 or GIF of a trained run, the A* oracle or a random policy."""
    from dronenav_mj.video import make_video

    if (args.run_dir is None) == (args.policy is None):
        raise UserError("give either a RUN_DIR or --policy astar|random")
    if args.out.suffix.lower() not in (".mp4", ".gif"):
        raise UserError(f"{args.out}: output must end in .mp4 or .gif")
    if args.out.is_dir():
        raise UserError(f"{args.out}: is a directory")
    env_kwargs = {}
    if args.overrides:
        from dronenav_mj.train import load_run_config, split_overrides

        world = args.world or (load_run_config(args.run_dir).world if args.run_dir else "grid")
        agent, reward, env_kwargs = split_overrides(args.overrides, world)
        if agent or reward:
            raise UserError(f"video --set takes env keys only, got {sorted({**agent, **reward})}")
    result = make_video(
        out=args.out,
        run_dir=args.run_dir,
        policy=args.policy,
        world=args.world,
        map_spec=args.map,
        start=args.start,
        goal=args.goal,
        camera=args.camera,
        size=args.size,
        episodes=args.episodes,
        seed=args.seed,
        fps=args.fps,
        progress=not args.no_progress,
        max_steps=args.max_steps,
        env_kwargs=env_kwargs,
    )
    print(f"wrote {result['frames']} frames ({', '.join(result['outcomes'])}) -> {args.out}")
    return 0


def cmd_watch(args: argparse.Namespace) -> int:
    """`watch`: a policy flying the physics world, streamed to the browser."""
    from dronenav_mj.watch import watch

    if (args.run_dir is None) == (args.policy is None):
        raise UserError("give either a RUN_DIR or --policy astar|random")
    if not 1 <= args.port <= 65535:
        raise UserError(f"--port {args.port}: not a TCP port (1..65535)")
    result = watch(
        run_dir=args.run_dir,
        policy=args.policy,
        world=args.world,
        map_spec=args.map,
        start=args.start,
        goal=args.goal,
        episodes=args.episodes,
        seed=args.seed,
        port=args.port,
        speed=args.speed,
        replays=args.replays,
    )
    print(f"watched {result['label']}: {', '.join(result['outcomes']) or 'no episode finished'}")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    """`plot`: the paper's figures as PNGs."""
    from dronenav_mj.plots import make_plots

    written = make_plots(args.run_dirs, args.out)
    for path in written:
        print(path)
    return 0


def cmd_multi(args: argparse.Namespace) -> int:
    """`multi train|eval|video`: several drones on one map (cli_multi)."""
    from dronenav_mj.cli_multi import cmd_multi as run

    return run(args)


def cmd_reproduce(args: argparse.Namespace) -> int:
    """`reproduce`: run or resume the whole experiment and write the report."""
    from dronenav_mj.experiments.reproduce import reproduce

    payload = reproduce(
        args.profile or "quick",
        args.out,
        workers=args.workers,
        backend=args.backend,
        address=args.address,
        progress=not args.no_progress,
        video=not args.no_video,
        interim=args.interim,
        with_algos=tuple(args.with_algo),
        group_size=args.group_size,
        sb3=not args.no_sb3,
        sections=args.sections,
    )
    print((args.out / ("report-interim.md" if args.interim else "report.md")).read_text())
    if payload["errors"]:
        print(f"{len(payload['errors'])} trial(s) failed; see the report", file=sys.stderr)
        return 1
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """`sweep`: every trial of a sweep file, locally or on Ray."""
    from dronenav_mj.experiments.sweep import run_sweep

    payload = run_sweep(
        args.file,
        args.out,
        args.backend,
        args.workers,
        args.address,
        not args.no_progress,
        group_size=args.group_size,
    )
    print((args.out / "sweep.md").read_text())
    return 1 if payload["errors"] else 0


def cmd_maps(args: argparse.Namespace) -> int:
    """`maps list` and `maps show MAP`."""
    from dronenav_mj.maps import BUILTIN_DESCRIPTIONS, load_map

    if args.maps_command == "list":
        for name, desc in BUILTIN_DESCRIPTIONS.items():
            print(f"{name:<24} {desc}")
        return 0
    if args.scen is not None or args.agents is not None or load_map(args.map).agents:
        return _show_scenario(args)
    grid = load_map(args.map, args.start, args.goal)
    info = grid.to_dict()
    if args.json:
        print(
            json.dumps(
                {
                    k: info[k]
                    for k in (
                        *("size", "height", "obstacles", "start", "goal", "movers"),
                        *("optimal_length", "optimal_path"),
                    )
                    if k in info
                }
            )
        )
        return 0
    print(grid.drawing_layers() if grid.height else grid.drawing(), end="")
    print(f"size {grid.shape_text}, {len(grid.obstacles)} obstacles")
    if grid.movers:
        print(f"{len(grid.movers)} movers (digit: cell at step 0, o: route), period {grid.period}")
    print(f"start {grid.start}, goal {grid.goal}, A* optimal length {info['optimal_length']}")
    return 0


def _show_scenario(args: argparse.Namespace) -> int:
    """`maps show MAP --scen FILE --agents K`: the drones and the MAPF optimum (CBS)."""
    from dronenav_mj.mapf import solve
    from dronenav_mj.scenarios import load_scenario

    if args.start is not None or args.goal is not None:
        raise UserError("--start/--goal name one drone; a scenario names every drone's")
    scenario = load_scenario(args.map, args.scen, args.agents)
    plan = solve(scenario.grid, scenario.starts, scenario.goals)
    pairs = [[list(s), list(g)] for s, g in zip(scenario.starts, scenario.goals)]
    if args.json:
        grid = scenario.grid
        info = {"size": grid.size, "obstacles": sorted([list(c) for c in grid.obstacles])}
        print(json.dumps({**info, "agents": pairs, **plan.to_dict()}))
        return 0
    print(scenario.grid.to_text(), end="")
    for i, (s, g) in enumerate(zip(scenario.starts, scenario.goals)):
        print(f"drone_{i}: {s} -> {g}, {len(plan.paths[i]) - 1} steps")
    kind = "optimum (CBS)" if plan.optimal else "plan (prioritized, not proven optimal)"
    print(f"{kind}: sum of costs {plan.sum_of_costs}, makespan {plan.makespan}")
    return 0


def cmd_algos(args: argparse.Namespace) -> int:
    """`algos`: every algorithm name, where it comes from, and its `--set` keys with defaults."""
    from dataclasses import fields

    from dronenav_mj.agents.registry import REGISTRY, known_algos

    for name in known_algos():
        config_cls, agent_cls, preset = REGISTRY[name]
        defaults = {f.name: getattr(config_cls(), f.name) for f in fields(config_cls)}
        settings = " ".join(f"{k}={v}" for k, v in {**defaults, **preset}.items())
        print(f"{name:<14} {agent_cls.__module__}.{agent_cls.__qualname__}")
        print(f"{'':<14} {settings}")
    return 0
