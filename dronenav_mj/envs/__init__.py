"""The two worlds: GridNavEnv (discrete) and QuadNavEnv (MuJoCo physics)."""

from dronenav_mj.envs.grid import GridNavEnv
from dronenav_mj.envs.grid_vector import GridNavVectorEnv

__all__ = ["GridNavEnv", "GridNavVectorEnv", "QuadNavEnv", "QuadNavVectorEnv"]


def __getattr__(name: str) -> object:
    # QuadNavEnv imports MuJoCo, so it loads on first use and `import dronenav_mj` stays light
    if name == "QuadNavEnv":
        from dronenav_mj.envs.physics import QuadNavEnv

        return QuadNavEnv
    if name == "QuadNavVectorEnv":
        from dronenav_mj.envs.physics_vector import QuadNavVectorEnv

        return QuadNavVectorEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
