"""The two worlds: GridNavEnv (discrete) and QuadNavEnv (MuJoCo physics)."""

from dronenav_mj.envs.grid import GridNavEnv

__all__ = ["GridNavEnv"]
