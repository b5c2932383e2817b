"""Gymnasium registration of DroneNav/Grid-v0 and DroneNav/Quad-v0 (each with its vector env)."""

import gymnasium as gym

GRID_ID = "DroneNav/Grid-v0"
QUAD_ID = "DroneNav/Quad-v0"


def register_envs() -> None:
    """Register both worlds once (the time limit is the env's own 4·N² default)."""
    if GRID_ID not in gym.registry:
        gym.register(
            id=GRID_ID,
            entry_point="dronenav_mj.envs.grid:GridNavEnv",
            vector_entry_point="dronenav_mj.envs.grid_vector:GridNavVectorEnv",
        )
    if QUAD_ID not in gym.registry:
        gym.register(
            id=QUAD_ID,
            entry_point="dronenav_mj.envs.physics:QuadNavEnv",
            vector_entry_point="dronenav_mj.envs.physics_vector:QuadNavVectorEnv",
        )
