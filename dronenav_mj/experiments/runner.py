"""Trials (train, then evaluate by the protocol) and the backends that run many: local pool or Ray."""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from dronenav_mj.evaluate import learning_curve

BACKENDS = ("local", "ray")


@dataclass
class EvalSpec:
    """One greedy evaluation of a trained run: which world, map and start/goal pairs."""

    name: str
    world: str = "grid"
    map: str | None = None
    pairs: list[list[list[int]]] | None = None
    episodes: int = 1
    env: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    seeded: bool = False
    """Reset episode i with seed + i (two worlds then draw the same slips episode by episode)
    and keep every episode's outcome and length."""


@dataclass
class Trial:
    """A training run and the evaluations that follow it; its name is its directory."""

    name: str
    run: dict[str, Any]
    evals: list[EvalSpec] = field(default_factory=list)
    eval_every: int = 0
    curve_pairs: list[list[list[int]]] | None = None
    tags: dict[str, Any] = field(default_factory=dict)
    eval_every_steps: int = 0
    """Env steps between the curve's greedy evaluations instead of `eval_every` episodes (one
    after each episode that crosses a multiple; 0: by episodes)."""
    tensorboard: bool | None = None
    """TensorBoard event files of the run (None: when installed; metrics.csv holds the same
    scalars, and a run of many short episodes spends much of its time writing them)."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Trial:
        """Inverse of to_dict."""
        d = dict(d)
        d["evals"] = [EvalSpec(**e) for e in d.get("evals", [])]
        return cls(**d)


def _strip(result: dict[str, Any], outcomes: bool = False) -> dict[str, Any]:
    """Evaluation summary without the per-episode rollouts (kept: the first path, and with
    `outcomes` each episode's [outcome, length])."""
    out = {k: v for k, v in result.items() if k != "rollouts"}
    rollouts = result.get("rollouts") or []
    if rollouts:
        out["first_path"] = rollouts[0]["cells"]
    if outcomes:
        out["outcomes"] = [[r["outcome"], r["length"]] for r in rollouts]
    return out


def run_trial(trial_dict: dict[str, Any], out_dir: str) -> dict[str, Any]:
    """Train and evaluate one trial into out_dir/<name>; returns its result (or its error)."""
    import torch

    torch.set_num_threads(1)
    trial = Trial.from_dict(trial_dict)
    root = Path(out_dir)
    run_dir = root / trial.name
    result_path = run_dir / "result.json"
    if result_path.is_file():
        return json.loads(result_path.read_text())
    t0 = time.perf_counter()
    try:
        result = _train_and_evaluate(trial, run_dir)
        result["trial_wall_s"] = time.perf_counter() - t0
        from dronenav_mj.train import write_json

        write_json(result_path, result)
        return json.loads(result_path.read_text())
    except Exception as exc:  # a failing trial is recorded and does not stop the others
        return _error(trial.name, trial.tags, exc)


def _train_and_evaluate(trial: Trial, run_dir: Path) -> dict[str, Any]:
    if trial.run.get("task") == "multi":
        from dronenav_mj.experiments.multi import run_multi_trial

        return run_multi_trial(trial.name, trial.run, trial.tags, run_dir)
    cfg = _trial_config(trial)
    if cfg.algo == "sb3-dqn":
        from dronenav_mj.experiments.sb3_reference import train_sb3

        policy_factory, summary, curve = train_sb3(
            cfg, run_dir, trial.eval_every, trial.curve_pairs
        )
    else:
        policy_factory, summary, curve = _train_ours(
            cfg,
            run_dir,
            trial.eval_every,
            trial.curve_pairs,
            trial.eval_every_steps,
            trial.tensorboard,
        )
    return _evaluated(trial, cfg, policy_factory, summary, curve)


def _trial_config(trial: Trial) -> Any:
    from dronenav_mj.train import RunConfig

    if "invalid" in trial.run:
        raise ValueError(trial.run["invalid"])
    cfg = RunConfig.from_dict(trial.run)
    cfg.validate()
    return cfg


def _evaluated(
    trial: Trial,
    cfg: Any,
    policy_factory: Callable,
    summary: dict,
    curve: dict,
    flown: dict[str, dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """A trained trial's result: its evaluations (those of `flown` already made), summary and
    learning curve; without `flown`, its physics evaluations are flown together."""
    if flown is None:
        jobs = [(cfg, spec, policy_factory) for spec in trial.evals]
        made = _physics_together(jobs)
        flown = {spec.name: r for spec, r in zip(trial.evals, made, strict=True) if r is not None}
    evals = {}
    for spec in trial.evals:
        result = flown[spec.name] if spec.name in flown else _evaluate(cfg, spec, policy_factory)
        evals[spec.name] = _strip(result, spec.seeded)
    return {
        "name": trial.name,
        "tags": trial.tags,
        "config": cfg.to_dict(),
        "summary": summary,
        "curve": curve,
        "evals": evals,
    }


def _greedy_hook(
    cfg: Any, eval_every: int, curve_pairs: list | None, every_steps: int = 0
) -> tuple[Callable[[dict[str, Any], Any], None] | None, Callable[[], None]]:
    """(hook, close): every `eval_every` episodes (or, with `every_steps`, after each episode
    that crosses a multiple of that many env steps) the hook evaluates the agent greedily on a
    separate env and logs it as the `greedy_success` metrics column."""
    from dronenav_mj.evaluate import agent_policy, evaluate
    from dronenav_mj.train import env_from_config

    if not eval_every and not every_steps:
        return None, lambda: None
    eval_env = env_from_config(cfg, start_goal="fixed")
    pairs = _curve_pairs(curve_pairs)

    def on_episode(row: dict[str, Any], agent: Any) -> None:
        row["greedy_success"] = math.nan
        if _due(row, eval_every, every_steps):
            if callable(agent) and not hasattr(agent, "act"):
                agent = agent()  # a lockstep lane hands over a factory
            res = evaluate(eval_env, agent_policy(agent), len(pairs) if pairs else 1, 0, pairs)
            row["greedy_success"] = float(res["success_rate"] == 1.0)

    return on_episode, eval_env.close


def _curve_pairs(curve_pairs: list | None) -> list[tuple[tuple, tuple]] | None:
    return [(tuple(s), tuple(g)) for s, g in curve_pairs] if curve_pairs else None


def _due(row: dict[str, Any], eval_every: int, every_steps: int) -> bool:
    """Whether the curve's greedy evaluation follows this episode (see _greedy_hook)."""
    steps = row["env_steps"]
    if every_steps:
        return steps // every_steps > (steps - row["length"]) // every_steps
    return bool(eval_every) and row["episode"] % eval_every == 0


class GroupCurves:
    """The periodic greedy evaluations of a lockstep group's trials, batched over lanes.

    Each trial's evaluations are due after the same episodes as _greedy_hook's; at that
    moment its lane's greedy layers are copied, and once as many evaluations wait as the
    group has unfinished lanes (or its last lane has finished) they all run at once
    (evaluate.evaluate_nets: one forward for every waiting evaluation per step, each on its
    own env), giving each row the `greedy_success` _greedy_hook gives it. `hold(row)` tells
    train_group which rows are still waiting. Lanes without greedy layers (Q-learning) are
    evaluated at once, as _greedy_hook does.
    """

    def __init__(self, cfgs: list[Any], trials: list[Trial]) -> None:
        self.cfgs, self.trials = cfgs, trials
        self.pairs = [_curve_pairs(t.curve_pairs) for t in trials]
        self.envs: list[list[Any]] = [[] for _ in trials]
        """Each lane's eval envs; a lane with several waiting evaluations uses several."""
        self.waiting: list[tuple[int, dict[str, Any], list]] = []
        self.open = set(range(len(trials)))

    def _env(self, lane: int, n: int) -> Any:
        """The lane's n-th eval env (made on first need)."""
        from dronenav_mj.train import env_from_config

        envs = self.envs[lane]
        while len(envs) <= n:
            envs.append(env_from_config(self.cfgs[lane], start_goal="fixed"))
        return envs[n]

    def __call__(self, lane: int, row: dict[str, Any], agent: Any) -> None:
        trial, cfg = self.trials[lane], self.cfgs[lane]
        if trial.eval_every or trial.eval_every_steps:
            row["greedy_success"] = math.nan
        if _due(row, trial.eval_every, trial.eval_every_steps):
            layers = agent.greedy_layers()
            if layers is None:
                from dronenav_mj.evaluate import agent_policy, evaluate

                pairs = self.pairs[lane]
                res = evaluate(
                    self._env(lane, 0), agent_policy(agent()), len(pairs) if pairs else 1, 0, pairs
                )
                row["greedy_success"] = float(res["success_rate"] == 1.0)
            else:
                self.waiting.append((lane, row, layers))
        budget_spent = cfg.max_env_steps and row["env_steps"] >= cfg.max_env_steps
        if row["episode"] >= cfg.episodes or budget_spent:
            self.open.discard(lane)
        if self.waiting and len(self.waiting) >= len(self.open):
            self.flush()

    def hold(self, row: dict[str, Any]) -> bool:
        """Whether this row waits for its evaluation."""
        return any(r is row for _, r, _ in self.waiting)

    def flush(self) -> None:
        """Run every waiting evaluation."""
        from dronenav_mj.evaluate import evaluate_nets

        waiting, self.waiting = self.waiting, []
        used: dict[int, int] = {}
        envs = []
        for lane, _, _ in waiting:
            envs.append(self._env(lane, used.get(lane, 0)))
            used[lane] = used.get(lane, 0) + 1
        episodes = evaluate_nets(
            envs, [layers for _, _, layers in waiting], [self.pairs[lane] for lane, _, _ in waiting]
        )
        for (_, row, _), done in zip(waiting, episodes):
            row["greedy_success"] = float(all(e["success"] for e in done))

    def close(self) -> None:
        """Close the eval envs."""
        for envs in self.envs:
            for env in envs:
                env.close()


def _train_ours(
    cfg: Any,
    run_dir: Path,
    eval_every: int,
    curve_pairs: list | None,
    every_steps: int = 0,
    tensorboard: bool | None = None,
) -> tuple[Callable, dict, dict]:
    """Train with train.train_run (resuming an interrupted run), with periodic greedy
    evaluation (_greedy_hook)."""
    from dronenav_mj.train import CHECKPOINT, partial_dir, train_run

    on_episode, close = _greedy_hook(cfg, eval_every, curve_pairs, every_steps)
    try:
        if not (run_dir / "agent.pt").is_file():
            if run_dir.exists():
                shutil.rmtree(run_dir)
            resume = (partial_dir(run_dir) / CHECKPOINT).is_file()
            train_run(
                None if resume else cfg,
                run_dir,
                progress=False,
                on_episode=on_episode,
                resume=resume,
                tensorboard=tensorboard,
            )
    finally:
        close()
    return _trained(run_dir)


def _trained(run_dir: Path) -> tuple[Callable, dict, dict]:
    """(policy factory, summary, learning curve) of a finished run directory."""
    from dronenav_mj.agents.registry import load_agent
    from dronenav_mj.evaluate import agent_policy

    summary = json.loads((run_dir / "summary.json").read_text())
    curve = learning_curve(_curve_points(run_dir / "metrics.csv"))
    agent = load_agent(run_dir / "agent.pt")
    return (lambda env: agent_policy(agent)), summary, curve


def _error(name: str, tags: dict, exc: Exception) -> dict[str, Any]:
    message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return {
        "name": name,
        "error": f"{type(exc).__name__}: {message}",
        "traceback": traceback.format_exc(limit=8),
        "tags": tags,
    }


DEFAULT_GROUP_SIZE = 10
"""Trials per lockstep group in reproduce and sweep (1: every trial on its own)."""


def trial_units(dicts: list[dict[str, Any]], group_size: int) -> list[list[int]]:
    """Trial indices in the units a backend runs: lockstep groups of up to `group_size`
    trials that share algorithm, agent config and observation size, and single trials."""
    from dronenav_mj.lockstep import group_key

    if isinstance(group_size, bool) or not isinstance(group_size, int) or group_size < 1:
        raise ValueError(f"group size must be a positive integer, got {group_size!r}")
    groups: dict[Any, list[int]] = {}
    units: list[list[int]] = []
    for i, d in enumerate(dicts):
        key = None
        if group_size > 1:
            try:
                key = group_key(_trial_config(Trial.from_dict(d)))
            except (ValueError, TypeError, KeyError):
                key = None  # a bad trial runs alone and reports its error
        if key is None:
            units.append([i])
            continue
        members = groups.setdefault(key, [])
        if not members:
            units.append(members)
        members.append(i)
    out: list[list[int]] = []
    for unit in units:
        out += [unit[j : j + group_size] for j in range(0, len(unit), group_size)]
    return out


def run_unit(trial_dicts: list[dict[str, Any]], out_dir: str) -> list[dict[str, Any]]:
    """Run a unit of trial_units: one trial as run_trial does, or a lockstep group."""
    if len(trial_dicts) == 1:
        return [run_trial(trial_dicts[0], out_dir)]
    return run_group(trial_dicts, out_dir)


def run_group(trial_dicts: list[dict[str, Any]], out_dir: str) -> list[dict[str, Any]]:
    """Train the group's unfinished trials in lockstep, then evaluate each; finished trials
    (result.json) are skipped and trained ones (agent.pt) only evaluated. A killed group
    retrains its untrained trials from scratch, which gives the same numbers."""
    import torch

    from dronenav_mj.lockstep import train_group
    from dronenav_mj.train import partial_dir, write_json

    torch.set_num_threads(1)
    trials = [Trial.from_dict(d) for d in trial_dicts]
    root = Path(out_dir)
    results: list[dict[str, Any] | None] = [None] * len(trials)
    todo = []
    for i, t in enumerate(trials):
        path = root / t.name / "result.json"
        if path.is_file():
            results[i] = json.loads(path.read_text())
        else:
            todo.append(i)
    t0 = time.perf_counter()
    try:
        cfgs = {i: _trial_config(trials[i]) for i in todo}
        need = [i for i in todo if not (root / trials[i].name / "agent.pt").is_file()]
        curves = GroupCurves([cfgs[i] for i in need], [trials[i] for i in need])
        try:
            for i in need:
                for stale in (root / trials[i].name, partial_dir(root / trials[i].name)):
                    if stale.exists():
                        shutil.rmtree(stale)
            if need:
                train_group(
                    [cfgs[i] for i in need],
                    [root / trials[i].name for i in need],
                    progress=False,
                    on_episode=curves,
                    tensorboard=trials[need[0]].tensorboard,
                    hold=curves.hold,
                )
        finally:
            curves.close()
    except Exception as exc:  # the group's trials are recorded as failed; others go on
        for i in todo:
            results[i] = _error(trials[i].name, trials[i].tags, exc)
        return [r for r in results if r is not None]
    share = (time.perf_counter() - t0) / max(1, len(need))
    trained, flown, flown_share = _group_physics(trials, cfgs, todo, root)
    for i in todo:
        t1 = time.perf_counter()
        try:
            if i not in trained:
                trained[i] = _trained(root / trials[i].name)
            result = _evaluated(trials[i], cfgs[i], *trained[i], flown=flown.get(i))
            result["trial_wall_s"] = share + flown_share + time.perf_counter() - t1
            write_json(root / trials[i].name / "result.json", result)
            results[i] = json.loads((root / trials[i].name / "result.json").read_text())
        except Exception as exc:
            results[i] = _error(trials[i].name, trials[i].tags, exc)
    return [r for r in results if r is not None]


def _group_physics(
    trials: list[Trial], cfgs: dict[int, Any], todo: list[int], root: Path
) -> tuple[dict[int, tuple], dict[int, dict[str, dict]], float]:
    """(trained runs, physics evaluations by spec name, wall time a trial) of a group's trials
    `todo`, every physics evaluation of the group flown together (_physics_together); on an
    error, none, and each trial evaluates on its own."""
    t0 = time.perf_counter()
    try:
        trained = {i: _trained(root / trials[i].name) for i in todo}
        keys = [(i, spec) for i in todo for spec in trials[i].evals]
        made = _physics_together([(cfgs[i], spec, trained[i][0]) for i, spec in keys])
    except Exception:  # the trials' own evaluations name the error
        return {}, {}, 0.0
    flown: dict[int, dict[str, dict]] = {i: {} for i in todo}
    for (i, spec), result in zip(keys, made, strict=True):
        if result is not None:
            flown[i][spec.name] = result
    return trained, flown, (time.perf_counter() - t0) / max(1, len(todo))


def _curve_points(metrics: Path) -> list[tuple[int, int, float, bool]]:
    """(episode, env_steps, wall_s, solved) of every periodic greedy evaluation in metrics.csv."""
    points = []
    with metrics.open() as fh:
        for row in csv.DictReader(fh):
            value = row.get("greedy_success", "")
            if value not in ("", "nan"):
                points.append(
                    (
                        int(row["episode"]),
                        int(row["env_steps"]),
                        float(row["wall_s"]),
                        float(value) == 1.0,
                    )
                )
    return points


def _evaluate(cfg: Any, spec: EvalSpec, policy_factory: Callable) -> dict[str, Any]:
    from dronenav_mj.evaluate import evaluate, rollout, summarize
    from dronenav_mj.train import env_from_config

    cfg, overrides, pairs, episodes = _eval_env(cfg, spec)
    env = env_from_config(cfg, world=spec.world, **overrides)
    try:
        if not spec.seeded:
            return evaluate(env, policy_factory(env), episodes, spec.seed, pairs)
        policy = policy_factory(env)
        options = [{"start": tuple(s), "goal": tuple(g)} for s, g in pairs] if pairs else [None]
        return summarize(
            [
                rollout(env, policy, seed=spec.seed + i, options=options[i % len(options)])
                for i in range(episodes)
            ]
        )
    finally:
        env.close()


def _eval_env(cfg: Any, spec: EvalSpec) -> tuple[Any, dict[str, Any], list | None, int]:
    """(run config with the spec's env, env overrides, start/goal pairs, episodes) of an eval."""
    overrides: dict[str, Any] = {"start_goal": "fixed"}
    if spec.map is not None:
        overrides.update(map=spec.map, start=None, goal=None)
    pairs = [(tuple(s), tuple(g)) for s, g in spec.pairs] if spec.pairs else None
    episodes = max(spec.episodes, len(pairs) if pairs else 1)
    return replace(cfg, env={**cfg.env, **spec.env}), overrides, pairs, episodes


_ENV_FIELDS = ("map", "obs_mode", "reward", "start_goal", "start", "goal", "exclude_pairs", "env")
"""The run config fields that make its env (train.env_from_config)."""


MIN_TOGETHER = 2
"""Fewest episode streams (copies) one QuadNavVectorEnv flies for the physics evaluations of one
env (one alone flies on the QuadNavEnv). What it gives, from scripts/bench_physics_eval.py (CPU
time, 5 seeded episodes a run, load 3.5-4.8): short episodes (A* with deviations, ~13 actions an
episode) 0.88-0.92x for 1 run, where building the vector env costs about what it saves, 1.08x for
2 runs, 1.63x for 4, 1.67-2.07x for 10; long ones (an unsolved Q-learning run on paper10 with slip
0.1, five 100-step timeouts) 1.88x for 1 run, 2.21x for 10."""


def _physics_together(
    jobs: list[tuple[Any, EvalSpec, Callable]], min_copies: int | None = None
) -> list[dict[str, Any] | None]:
    """The physics evaluations `jobs` ((run config, spec, policy factory)) as _evaluate gives
    them, those of one env flown together as the copies of one QuadNavVectorEnv
    (evaluate.vector_rollouts, on one thread, as a worker of the local pool has one core): a
    seeded evaluation one copy an episode, another one copy for all its episodes in turn, as
    evaluate() flies them. None for a job not flown so: of another world, in an env with fewer
    than `min_copies` (default MIN_TOGETHER) streams, or with an episode that ended in a physical
    failure (where the vector env's flight figures may differ: _evaluate flies it again)."""
    from dronenav_mj.evaluate import summarize, vector_rollouts
    from dronenav_mj.train import env_from_config, vector_env_from_config

    out: list[dict[str, Any] | None] = [None] * len(jobs)
    by_env: dict[str, list[int]] = {}
    for j, (cfg, spec, _) in enumerate(jobs):
        if spec.world == "physics":
            env_cfg, overrides, pairs, _ = _eval_env(cfg, spec)
            fields = {k: v for k, v in env_cfg.to_dict().items() if k in _ENV_FIELDS}
            key = [fields, overrides, pairs is not None]
            by_env.setdefault(json.dumps(key, sort_keys=True, default=repr), []).append(j)
    for members in by_env.values():
        streams = []  # (job, seed, episodes' options) per copy
        for j in members:
            cfg, spec, _ = jobs[j]
            _, _, pairs, episodes = _eval_env(cfg, spec)
            options = [{"start": s, "goal": g} for s, g in pairs] if pairs else [None]
            todo = [options[i % len(options)] for i in range(episodes)]
            if spec.seeded:
                streams += [(j, spec.seed + i, [o]) for i, o in enumerate(todo)]
            else:
                streams.append((j, spec.seed, todo))
        if len(streams) < max(2, MIN_TOGETHER if min_copies is None else min_copies):
            continue
        env_cfg, overrides, _, _ = _eval_env(jobs[members[0]][0], jobs[members[0]][1])
        env = env_from_config(env_cfg, world="physics", **overrides)
        venv = vector_env_from_config(
            env_cfg,
            "Disabled",
            num_envs=len(streams),
            world="physics",
            extra={"odometer": True, "threads": 1},
            **overrides,
        )
        try:
            policies = {j: jobs[j][2](env) for j in members}
            flown = vector_rollouts(
                venv,
                [policies[j] for j, _, _ in streams],
                [seed for _, seed, _ in streams],
                [todo for _, _, todo in streams],
            )
        finally:
            venv.close()
            env.close()
        for j in members:
            rollouts = [
                r for (k, _, _), rs in zip(streams, flown, strict=True) if k == j for r in rs
            ]
            if not any(r["unstable"] for r in rollouts):
                out[j] = summarize(rollouts)
    return out


def run_trials(
    trials: Sequence[Trial],
    out_dir: str | Path,
    backend: str = "local",
    workers: int = 1,
    address: str | None = None,
    progress: bool = True,
    on_result: Callable[[dict[str, Any]], None] | None = None,
    group_size: int = 1,
) -> list[dict[str, Any]]:
    """Run every trial (skipping completed ones); results in the order of `trials`.

    Trials that can share a lockstep group are run in groups of up to `group_size`
    (trial_units); a unit is what a worker or a Ray task runs. `on_result` sees each result
    as it arrives (in completion order)."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r} (choose from local, ray)")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    names = [t.name for t in trials]
    if len(set(names)) != len(names):
        raise ValueError("trial names must be unique")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    dicts = [t.to_dict() for t in trials]
    units = trial_units(dicts, group_size)
    if backend == "ray":
        return _run_ray(dicts, units, str(out_dir), address, progress, on_result)
    return _run_local(dicts, units, str(out_dir), workers, progress, on_result)


class EpisodeProgress:
    """A progress bar in training episodes over all trials, running ones included.

    A thread counts the rows of each unfinished trial's live metrics.csv every `poll_s`;
    the postfix shows the finished trials.
    """

    def __init__(
        self, dicts: list[dict], out_dir: str, progress: bool, desc: str, poll_s: float = 2.0
    ) -> None:
        import threading

        from tqdm import tqdm

        self.dirs = [Path(out_dir) / d["name"] for d in dicts]
        self.budget = [int(d["run"].get("episodes", 0)) for d in dicts]
        self.open = set(range(len(dicts)))
        self.bar = tqdm(total=sum(self.budget), disable=not progress, desc=desc, unit="ep")
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._update()
        self._thread = threading.Thread(target=self._poll, args=(poll_s,), daemon=True)
        if progress:
            self._thread.start()

    def _count(self, i: int) -> int:
        from dronenav_mj.runlog import episodes_logged
        from dronenav_mj.train import partial_dir

        if i not in self.open:
            return self.budget[i]
        done = max(episodes_logged(self.dirs[i]), episodes_logged(partial_dir(self.dirs[i])))
        return min(done, self.budget[i])

    def _update(self) -> None:
        with self._lock:
            total = sum(self._count(i) for i in range(len(self.dirs)))
            self.bar.n = total
            self.bar.set_postfix_str(
                f"trials {len(self.dirs) - len(self.open)}/{len(self.dirs)}", refresh=False
            )
            self.bar.refresh()

    def _poll(self, poll_s: float) -> None:
        while not self._stop.wait(poll_s):
            self._update()

    def finished(self, i: int) -> None:
        """Trial i is done (trained and evaluated, or failed)."""
        self.open.discard(i)
        self._update()

    def close(self) -> None:
        """Stop polling and close the bar."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        self.bar.close()


def _run_local(
    dicts: list[dict],
    units: list[list[int]],
    out_dir: str,
    workers: int,
    progress: bool,
    on_result: Callable | None,
) -> list[dict]:
    results: list[dict | None] = [None] * len(dicts)
    bar = EpisodeProgress(dicts, out_dir, progress, "episodes")

    def record(unit: list[int], unit_results: list[dict]) -> None:
        for i, result in zip(unit, unit_results):
            results[i] = result
            bar.finished(i)
            if on_result is not None:
                on_result(result)

    try:
        _run_units(dicts, units, out_dir, workers, record)
    finally:  # an interrupted run stops polling the trials' metrics too
        bar.close()
    return [r for r in results if r is not None]


def _run_units(
    dicts: list[dict], units: list[list[int]], out_dir: str, workers: int, record: Callable
) -> None:
    """Run the units in this process or a worker pool, handing each one's results to `record`."""
    if workers == 1:
        for unit in units:
            record(unit, run_unit([dicts[i] for i in unit], out_dir))
    else:
        import multiprocessing as mp

        pool = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=mp.get_context("spawn"),
            initializer=_worker_init,
            initargs=(os.getpid(),),
        )
        try:
            pending = {
                pool.submit(_unit_in_worker, [dicts[i] for i in unit], out_dir): unit
                for unit in sorted(units, key=lambda u: -_cost(dicts, u))
            }
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    record(pending.pop(fut), fut.result())
        except BaseException:  # Ctrl-C, SIGTERM: stop the workers now, not after their trials
            _stop_workers(pool)
            raise
        pool.shutdown()


def _cost(dicts: list[dict], unit: list[int]) -> float:
    """A rough training cost of a unit, so the pool starts the longest ones first."""
    total = 0.0
    for i in unit:
        run = dicts[i]["run"]
        weight = 1.0 if run.get("algo") == "qlearning" else 10.0
        total += (
            weight
            * float(run.get("episodes", 1))
            * (20.0 if run.get("world") == "physics" else 1.0)
            * float((run.get("multi") or {}).get("agents") or 1)
        )
    return total


def _worker_init(parent: int) -> None:
    """A worker leaves Ctrl-C to the process that started it, stops on SIGTERM (cleaning up
    its temp files on the way), and exits when the process that started it is gone."""
    import signal

    def stop(signum: int, frame: Any) -> None:
        raise SystemExit(143)

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, stop)
    _exit_with_parent(parent)


def _unit_in_worker(unit: list[dict[str, Any]], out_dir: str) -> list[dict[str, Any]]:
    """run_unit in a pool worker; a SIGTERM ends the worker once its trials have unwound."""
    try:
        return run_unit(unit, out_dir)
    except SystemExit:
        os._exit(143)


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Cancel what has not started and terminate the workers (their trials resume on rerun)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        proc.terminate()
    for proc in processes:
        proc.join()


def _exit_with_parent(parent: int, poll_s: float = 0.5) -> None:
    """Worker initializer: leave as soon as the process that started the pool is gone.

    A killed `reproduce` or `sweep` must not leave workers training on, or a rerun would
    resume the very trials they are still writing.
    """
    import threading

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _run_ray(
    dicts: list[dict],
    units: list[list[int]],
    out_dir: str,
    address: str | None,
    progress: bool,
    on_result: Callable | None,
) -> list[dict]:
    try:
        import ray
    except ImportError:
        raise ValueError("the ray backend needs Ray: pip install 'dronenav-mj[ray]'") from None

    started = False
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"log_to_driver": False, "include_dashboard": False}
        if address:
            kwargs["address"] = address
        else:
            kwargs["num_cpus"] = os.cpu_count() or 1
        ray.init(**kwargs)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(run_unit)
        refs = [remote.remote([dicts[i] for i in unit], out_dir) for unit in units]
        index = {ref: unit for ref, unit in zip(refs, units)}
        results: list[dict | None] = [None] * len(dicts)
        bar = EpisodeProgress(dicts, out_dir, progress, "episodes (ray)")
        remaining = list(refs)
        while remaining:
            done, remaining = ray.wait(remaining, num_returns=1)
            for ref in done:
                for i, result in zip(index[ref], ray.get(ref)):
                    results[i] = result
                    bar.finished(i)
                    if on_result is not None:
                        on_result(result)
        bar.close()
        return [r for r in results if r is not None]
    finally:
        if started:
            ray.shutdown()
