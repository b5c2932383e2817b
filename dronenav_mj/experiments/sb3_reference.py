"""Stable-Baselines3's DQN on DroneNav/Grid-v0 as an external reference row (same net, budget, seeds)."""

from __future__ import annotations

import math
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from dronenav_mj.train import metrics_row


class EpisodeLog(gym.Wrapper):
    """Records one metrics row per finished episode (same columns as train.fit)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.rows: list[dict[str, Any]] = []
        self._ret, self._len, self._off, self._steps = 0.0, 0, 0, 0
        self._t0 = time.perf_counter()
        self.epsilon = math.nan

    def reset(self, **kwargs: Any) -> Any:
        self._ret, self._len, self._off = 0.0, 0, 0
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> Any:
        obs, reward, terminated, truncated, info = self.env.step(int(action))
        self._ret += float(reward)
        self._len += 1
        self._steps += 1
        self._off += bool(info.get("off_grid"))
        if terminated or truncated:
            row = metrics_row(
                len(self.rows) + 1,
                self._steps,
                self._ret,
                self._len,
                info.get("is_success"),
                info.get("collision"),
                self._off,
                {"epsilon": self.epsilon},
                time.perf_counter() - self._t0,
                extras=False,
            )
            self.rows.append(row)
        return obs, reward, terminated, truncated, info


def sb3_dqn_kwargs(agent_cfg: Any, total_timesteps: int) -> dict[str, Any]:
    """SB3 DQN arguments equal to our DQNConfig (SB3's loss is always Huber)."""
    import torch

    return dict(
        learning_rate=agent_cfg.lr,
        buffer_size=agent_cfg.buffer_size,
        learning_starts=agent_cfg.learning_starts,
        batch_size=agent_cfg.batch_size,
        tau=agent_cfg.tau,
        gamma=agent_cfg.gamma,
        train_freq=agent_cfg.train_freq,
        gradient_steps=agent_cfg.gradient_steps,
        target_update_interval=agent_cfg.target_update_interval,
        exploration_fraction=min(1.0, agent_cfg.epsilon_decay_steps / max(total_timesteps, 1)),
        exploration_initial_eps=agent_cfg.epsilon_start,
        exploration_final_eps=agent_cfg.epsilon_end,
        max_grad_norm=agent_cfg.max_grad_norm if agent_cfg.max_grad_norm > 0 else 1e9,
        policy_kwargs={"net_arch": list(agent_cfg.hidden), "activation_fn": torch.nn.ReLU},
        device="cpu",
    )


def train_sb3(
    cfg: Any, run_dir: Path, eval_every: int = 0, curve_pairs: list | None = None
) -> tuple[Callable, dict, dict]:
    """Train SB3 DQN for cfg.episodes episodes; write the run directory; return a policy factory."""
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback

    from dronenav_mj.agents.registry import agent_config
    from dronenav_mj.evaluate import evaluate, learning_curve
    from dronenav_mj.runlog import RunLog
    from dronenav_mj.train import (
        env_from_config,
        metrics_csv,
        prepare_out_dir,
        training_summary,
        write_json,
    )

    if cfg.max_env_steps:
        raise ValueError("max_env_steps: the SB3 reference trains by episodes only")
    agent_cfg = agent_config("dqn", cfg.agent)
    env = EpisodeLog(env_from_config(cfg))
    horizon = env.unwrapped.max_episode_steps
    total = cfg.episodes * horizon
    model = DQN("MlpPolicy", env, seed=cfg.seed, verbose=0, **sb3_dqn_kwargs(agent_cfg, total))
    eval_env = env_from_config(cfg, start_goal="fixed") if eval_every else None
    pairs = [(tuple(s), tuple(g)) for s, g in curve_pairs] if curve_pairs else None
    points: list[tuple[int, int, float, bool]] = []

    def greedy(obs: np.ndarray, info: dict) -> int:
        return int(model.predict(obs, deterministic=True)[0])

    class StopAfterEpisodes(BaseCallback):
        def _on_step(self) -> bool:
            env.epsilon = float(model.exploration_rate)
            n = len(env.rows)
            while len(log.rows) < n:
                log.episode(env.rows[len(log.rows)])
            if eval_env is not None and n and n % eval_every == 0 and self.locals["dones"][0]:
                row = env.rows[-1]
                res = evaluate(eval_env, greedy, len(pairs) if pairs else 1, 0, pairs)
                points.append((n, row["env_steps"], row["wall_s"], res["success_rate"] == 1.0))
            return n < cfg.episodes

    if run_dir.exists():
        shutil.rmtree(run_dir)
    tmp = prepare_out_dir(run_dir)
    log = RunLog(tmp, [])
    t0 = time.perf_counter()
    try:
        model.learn(total_timesteps=total, callback=StopAfterEpisodes())
    finally:
        log.close()
    wall = time.perf_counter() - t0
    config = cfg.to_dict()
    config["agent_config"] = {
        "sb3": True,
        **sb3_dqn_kwargs(agent_cfg, total),
        "policy_kwargs": None,
    }
    write_json(tmp / "config.json", config)
    (tmp / "metrics.csv").write_text(metrics_csv(env.rows))
    summary = training_summary(env.rows, wall)
    write_json(tmp / "summary.json", summary)
    curve = learning_curve(points)
    write_json(tmp / "curve.json", curve)
    tmp.rename(run_dir)
    env.close()
    return (lambda _env: greedy), summary, curve
