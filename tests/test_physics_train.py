"""An agent of the grid issue, unchanged, trained in the physics world reaches the goal greedily."""

from pathlib import Path

from dronenav_mj.agents.registry import load_agent
from dronenav_mj.evaluate import agent_policy, rollout
from dronenav_mj.train import RunConfig, env_from_config, train_run


def test_qlearning_trained_in_physics_reaches_the_goal(tmp_path: Path):
    cfg = RunConfig(
        algo="qlearning",
        world="physics",
        map="physics5",
        episodes=80,
        seed=0,
        agent={"epsilon_decay_episodes": "40"},
    )
    summary = train_run(cfg, tmp_path / "run", progress=False)
    assert summary["total_successes"] > 0
    agent = load_agent(tmp_path / "run" / "agent.pt")
    env = env_from_config(cfg)
    result = rollout(env, agent_policy(agent), seed=0)
    assert result["success"] and result["path_ratio"] == 1.0
    assert result["physics_steps"] > 0 and result["min_clearance"] > 0.0
    # the same policy flown in the grid world takes the same cells
    grid = rollout(env_from_config(cfg, world="grid"), agent_policy(agent), seed=0)
    assert grid["cells"] == result["cells"]
