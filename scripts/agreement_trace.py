"""Where a trained run's greedy episodes part between the grid and MuJoCo.

Each seeded episode (reset with seed i, as the reproduce sections evaluate them) is rolled out
in both worlds; the script prints each one's outcome, length and slipped steps in both and,
where the actions first differ, the step, the cells, both actions, the observation difference
(physics − grid), the action scores in both (Q-values or an actor's α) and the slips drawn up
to there in each world.

.venv/bin/python scripts/agreement_trace.py RUN_DIR [--episodes 0-4] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from dronenav_mj.agents.registry import load_agent
from dronenav_mj.evaluate import agent_policy, rollout
from dronenav_mj.lockstep import parse_seeds
from dronenav_mj.train import env_from_config, load_run_config, write_json


def trace(env: Any, policy: Any, seed: int) -> dict[str, Any]:
    """One seeded greedy episode: outcome, length, and per step the cell, action, obs, slip."""
    steps: list[dict[str, Any]] = []
    last = {"obs": None}

    def on_reset(obs: np.ndarray, info: dict[str, Any]) -> None:
        last["obs"] = obs

    def seen(obs: np.ndarray, info: dict[str, Any]) -> int:
        last["obs"] = obs
        return policy(obs, info)

    def on_action(cell: tuple, action: int) -> None:
        steps.append({"cell": list(cell), "action": action, "obs": last["obs"].tolist()})

    def on_step(cell: tuple, action: int, reward: float, info: dict[str, Any]) -> None:
        steps[-1]["slipped"] = bool(info.get("slipped"))

    result = rollout(env, seen, seed=seed, on_reset=on_reset, on_action=on_action, on_step=on_step)
    return {"outcome": result["outcome"], "length": result["length"], "steps": steps}


def action_scores(agent: Any, obs: list[float]) -> list[float] | None:
    """What the greedy action is the argmax of: Q-values, or an actor's Dirichlet evidence α."""
    x = np.asarray(obs, dtype=np.float32)
    if hasattr(agent, "q_values"):
        return np.round(np.asarray(agent.q_values(x), dtype=np.float64), 4).tolist()
    if hasattr(agent, "actor"):
        alpha = agent.actor.numpy_alpha(agent.actor.numpy_features(x))
        return np.round(alpha.astype(np.float64), 4).tolist()
    return None


def first_difference(
    grid: dict[str, Any], physics: dict[str, Any], agent: Any
) -> dict[str, Any] | None:
    """The first step whose cell or action differs, with the observations' difference and the
    action scores of both there."""
    for k, (g, p) in enumerate(zip(grid["steps"], physics["steps"])):
        if g["cell"] != p["cell"] or g["action"] != p["action"]:
            return {
                "step": k,
                "grid_cell": g["cell"],
                "physics_cell": p["cell"],
                "grid_action": g["action"],
                "physics_action": p["action"],
                "obs_difference": np.round(np.subtract(p["obs"], g["obs"]), 6).tolist(),
                "grid_scores": action_scores(agent, g["obs"]),
                "physics_scores": action_scores(agent, p["obs"]),
                "slips_before": [
                    [i for i, s in enumerate(grid["steps"][:k]) if s["slipped"]],
                    [i for i, s in enumerate(physics["steps"][:k]) if s["slipped"]],
                ],
            }
    return None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", help="a finished training run (config.json, agent.pt)")
    parser.add_argument("--episodes", default="0-4", help="seeds of the episodes (0-4 or 1,3)")
    parser.add_argument("--json", help="write the traces' summary to this file")
    args = parser.parse_args(argv)
    try:
        seeds = parse_seeds(args.episodes)
        cfg = load_run_config(args.run_dir)
        agent = load_agent(f"{args.run_dir}/agent.pt")
    except (ValueError, OSError) as exc:
        print(f"agreement_trace: {exc}", file=sys.stderr)
        return 2
    policy = agent_policy(agent)
    envs = {w: env_from_config(cfg, world=w, start_goal="fixed") for w in ("grid", "physics")}
    rows = []
    try:
        for seed in seeds:
            g, p = (trace(envs[w], policy, seed) for w in ("grid", "physics"))
            row = {
                "episode": seed,
                "grid": [g["outcome"], g["length"]],
                "physics": [p["outcome"], p["length"]],
                "slipped_steps": [
                    [i for i, s in enumerate(t["steps"]) if s["slipped"]] for t in (g, p)
                ],
                "first_difference": first_difference(g, p, agent),
            }
            rows.append(row)
            print(json.dumps(row))
    finally:
        for env in envs.values():
            env.close()
    if args.json:
        write_json(args.json, {"run": args.run_dir, "episodes": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
