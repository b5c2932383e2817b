"""Grid-world speed, all measured in one run: env vs FrozenLake, Q-learning, our DQN vs SB3's DQN.

.venv/bin/python scripts/bench_grid.py [--json FILE] [--steps N]
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch

import dronenav_mj  # noqa: F401  (registers DroneNav/Grid-v0)
from dronenav_mj.agents.base import EnvSpec
from dronenav_mj.agents.registry import agent_config, make_agent
from dronenav_mj.envs.grid import GridNavEnv
from dronenav_mj.experiments.sb3_reference import sb3_dqn_kwargs
from dronenav_mj.train import fit


def env_steps_per_s(env: gym.Env, steps: int, repeats: int = 3) -> float:
    """Best-of-`repeats` steps/s of an unwrapped env under a pre-generated random action stream."""
    actions = np.random.default_rng(0).integers(0, env.action_space.n, size=steps).tolist()
    best = 0.0
    for _ in range(repeats):
        env.reset(seed=0)
        t0 = time.perf_counter()
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        best = max(best, steps / (time.perf_counter() - t0))
    return best


def qlearning_steps_per_s(episodes: int) -> float:
    """Env steps/s of Q-learning training on paper10 (the whole loop: act, step, learn)."""
    env = GridNavEnv("paper10")
    agent = make_agent("qlearning", EnvSpec.of_env(env), seed=0)
    t0 = time.perf_counter()
    rows = fit(agent, env, episodes, seed=0)
    return rows[-1]["env_steps"] / (time.perf_counter() - t0)


DQN_BENCH = {
    "train_freq": 4,
    "batch_size": 32,
    "target_update_interval": 1000,
    "learning_starts": 1000,
}
"""Settings shared by both DQNs in the comparison (SB3's defaults for these four)."""


def dqn_steps_per_s(steps: int) -> float:
    """Env steps/s of our DQN training on DroneNav/Grid-v0 (paper10, relative obs)."""
    env = GridNavEnv("paper10", obs_mode="relative")
    agent = make_agent("dqn", EnvSpec.of_env(env), DQN_BENCH, seed=0)
    done = 0
    obs, _ = env.reset(seed=0)
    t0 = time.perf_counter()
    while done < steps:
        action = agent.act(obs, explore=True)
        nxt, reward, terminated, truncated, _ = env.step(action)
        agent.observe(obs, action, float(reward), nxt, terminated, truncated)
        obs = nxt
        done += 1
        if terminated or truncated:
            agent.end_episode()
            obs, _ = env.reset()
    return steps / (time.perf_counter() - t0)


def sb3_dqn_steps_per_s(steps: int) -> float:
    """Env steps/s of Stable-Baselines3's DQN with the same network and schedule."""
    from stable_baselines3 import DQN

    env = gym.make("DroneNav/Grid-v0", map="paper10", obs_mode="relative")
    cfg = agent_config("dqn", DQN_BENCH)
    model = DQN("MlpPolicy", env, seed=0, verbose=0, **sb3_dqn_kwargs(cfg, steps))
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    return steps / (time.perf_counter() - t0)


def main() -> None:
    """Run every measurement, print the table, write JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", default=None, help="write the figures to this file")
    parser.add_argument("--steps", type=int, default=20_000, help="env steps per DQN measurement")
    parser.add_argument(
        "--env-steps", type=int, default=200_000, help="env steps per env measurement"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)

    grid = env_steps_per_s(GridNavEnv("paper10"), args.env_steps)
    frozen = env_steps_per_s(gym.make("FrozenLake-v1").unwrapped, args.env_steps)
    ql = qlearning_steps_per_s(2000)
    ours = dqn_steps_per_s(args.steps)
    sb3 = sb3_dqn_steps_per_s(args.steps)
    result = {
        "grid_steps_per_s": grid,
        "frozenlake_steps_per_s": frozen,
        "grid_vs_frozenlake": grid / frozen,
        "qlearning_steps_per_s": ql,
        "dqn_steps_per_s": ours,
        "sb3_dqn_steps_per_s": sb3,
        "dqn_vs_sb3": ours / sb3,
    }
    print(f"{'measurement':<34} {'value':>14}")
    print(f"{'GridNavEnv steps/s':<34} {grid:>14,.0f}")
    print(f"{'FrozenLake-v1 steps/s':<34} {frozen:>14,.0f}")
    print(f"{'grid / FrozenLake (goal >= 1.5)':<34} {grid / frozen:>14.2f}")
    print(f"{'Q-learning training steps/s':<34} {ql:>14,.0f}")
    print(f"{'our DQN training steps/s':<34} {ours:>14,.0f}")
    print(f"{'SB3 DQN training steps/s':<34} {sb3:>14,.0f}")
    print(f"{'ours / SB3 (goal >= 2)':<34} {ours / sb3:>14.2f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=2)


if __name__ == "__main__":
    main()
