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
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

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


@dataclass
class Trial:
    """A training run and the evaluations that follow it; its name is its directory."""

    name: str
    run: dict[str, Any]
    evals: list[EvalSpec] = field(default_factory=list)
    eval_every: int = 0
    curve_pairs: list[list[list[int]]] | None = None
    tags: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Trial:
        """Inverse of to_dict."""
        d = dict(d)
        d["evals"] = [EvalSpec(**e) for e in d.get("evals", [])]
        return cls(**d)


def _strip(result: dict[str, Any]) -> dict[str, Any]:
    """Evaluation summary without the per-episode rollouts (kept: the first path)."""
    out = {k: v for k, v in result.items() if k != "rollouts"}
    rollouts = result.get("rollouts") or []
    if rollouts:
        out["first_path"] = rollouts[0]["cells"]
    return out


def learning_curve(evals: list[tuple[int, int, float, bool]]) -> dict[str, Any]:
    """From periodic greedy evaluations (episode, env_steps, wall_s, success): when it was solved.

    Solved = the first evaluation from which every later evaluation succeeds.
    """
    solved_at = None
    for i in range(len(evals)):
        if all(s for *_, s in evals[i:]):
            solved_at = evals[i]
            break
    return {
        "evaluations": [list(e) for e in evals],
        "solved": solved_at is not None,
        "episodes_to_solve": solved_at[0] if solved_at else None,
        "steps_to_solve": solved_at[1] if solved_at else None,
        "wall_to_solve": solved_at[2] if solved_at else None,
    }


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
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return {
            "name": trial.name,
            "error": f"{type(exc).__name__}: {message}",
            "traceback": traceback.format_exc(limit=8),
            "tags": trial.tags,
        }


def _train_and_evaluate(trial: Trial, run_dir: Path) -> dict[str, Any]:
    from dronenav_mj.train import RunConfig

    if "invalid" in trial.run:
        raise ValueError(trial.run["invalid"])
    cfg = RunConfig.from_dict(trial.run)
    cfg.validate()
    if cfg.algo == "sb3-dqn":
        from dronenav_mj.experiments.sb3_reference import train_sb3

        policy_factory, summary, curve = train_sb3(
            cfg, run_dir, trial.eval_every, trial.curve_pairs
        )
    else:
        policy_factory, summary, curve = _train_ours(
            cfg, run_dir, trial.eval_every, trial.curve_pairs
        )
    evals = {}
    for spec in trial.evals:
        evals[spec.name] = _strip(_evaluate(cfg, spec, policy_factory))
    return {
        "name": trial.name,
        "tags": trial.tags,
        "config": cfg.to_dict(),
        "summary": summary,
        "curve": curve,
        "evals": evals,
    }


def _train_ours(
    cfg: Any, run_dir: Path, eval_every: int, curve_pairs: list | None
) -> tuple[Callable, dict, dict]:
    """Train with train.train_run (resuming an interrupted run); greedy evaluation every
    `eval_every` episodes on a separate env, logged as the `greedy_success` metrics column."""
    from dronenav_mj.agents.registry import load_agent
    from dronenav_mj.evaluate import agent_policy, evaluate
    from dronenav_mj.train import CHECKPOINT, env_from_config, partial_dir, train_run

    eval_env = env_from_config(cfg, start_goal="fixed") if eval_every else None
    pairs = [(tuple(s), tuple(g)) for s, g in curve_pairs] if curve_pairs else None

    def on_episode(row: dict[str, Any], agent: Any) -> None:
        row["greedy_success"] = math.nan
        if row["episode"] % eval_every == 0:
            res = evaluate(eval_env, agent_policy(agent), len(pairs) if pairs else 1, 0, pairs)
            row["greedy_success"] = float(res["success_rate"] == 1.0)

    try:
        if not (run_dir / "agent.pt").is_file():
            if run_dir.exists():
                shutil.rmtree(run_dir)
            resume = (partial_dir(run_dir) / CHECKPOINT).is_file()
            train_run(
                None if resume else cfg,
                run_dir,
                progress=False,
                on_episode=on_episode if eval_every else None,
                resume=resume,
            )
    finally:
        if eval_env is not None:
            eval_env.close()
    summary = json.loads((run_dir / "summary.json").read_text())
    curve = learning_curve(_curve_points(run_dir / "metrics.csv"))
    agent = load_agent(run_dir / "agent.pt")
    return (lambda env: agent_policy(agent)), summary, curve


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
    from dronenav_mj.evaluate import evaluate
    from dronenav_mj.train import env_from_config

    overrides: dict[str, Any] = {"start_goal": "fixed"}
    if spec.map is not None:
        overrides.update(map=spec.map, start=None, goal=None)
    saved_env = cfg.env
    cfg.env = {**cfg.env, **spec.env}
    try:
        env = env_from_config(cfg, world=spec.world, **overrides)
    finally:
        cfg.env = saved_env
    pairs = [(tuple(s), tuple(g)) for s, g in spec.pairs] if spec.pairs else None
    episodes = max(spec.episodes, len(pairs) if pairs else 1)
    try:
        return evaluate(env, policy_factory(env), episodes, spec.seed, pairs)
    finally:
        env.close()


def run_trials(
    trials: Sequence[Trial],
    out_dir: str | Path,
    backend: str = "local",
    workers: int = 1,
    address: str | None = None,
    progress: bool = True,
    on_result: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Run every trial (skipping completed ones); results in the order of `trials`.

    `on_result` sees each result as it arrives (in completion order)."""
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
    if backend == "ray":
        return _run_ray(dicts, str(out_dir), address, progress, on_result)
    return _run_local(dicts, str(out_dir), workers, progress, on_result)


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
    dicts: list[dict], out_dir: str, workers: int, progress: bool, on_result: Callable | None
) -> list[dict]:
    results: list[dict | None] = [None] * len(dicts)
    bar = EpisodeProgress(dicts, out_dir, progress, "episodes")
    if workers == 1:
        for i, d in enumerate(dicts):
            results[i] = run_trial(d, out_dir)
            bar.finished(i)
            if on_result is not None:
                on_result(results[i])
    else:
        import multiprocessing as mp

        with ProcessPoolExecutor(
            max_workers=workers,
            mp_context=mp.get_context("spawn"),
            initializer=_exit_with_parent,
            initargs=(os.getpid(),),
        ) as pool:
            pending = {pool.submit(run_trial, d, out_dir): i for i, d in enumerate(dicts)}
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    i = pending.pop(fut)
                    results[i] = fut.result()
                    bar.finished(i)
                    if on_result is not None:
                        on_result(results[i])
    bar.close()
    return [r for r in results if r is not None]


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
    dicts: list[dict], out_dir: str, address: str | None, progress: bool, on_result: Callable | None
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
        remote = ray.remote(num_cpus=1)(run_trial)
        refs = [remote.remote(d, out_dir) for d in dicts]
        index = {ref: i for i, ref in enumerate(refs)}
        results: list[dict | None] = [None] * len(dicts)
        bar = EpisodeProgress(dicts, out_dir, progress, "episodes (ray)")
        remaining = list(refs)
        while remaining:
            done, remaining = ray.wait(remaining, num_returns=1)
            for ref in done:
                results[index[ref]] = ray.get(ref)
                bar.finished(index[ref])
                if on_result is not None:
                    on_result(results[index[ref]])
        bar.close()
        return [r for r in results if r is not None]
    finally:
        if started:
            ray.shutdown()
