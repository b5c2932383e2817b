"""dronenav-mj: the grid MDP of a DQN-vs-Q-learning drone paper, in a grid world and in MuJoCo."""

import os as _os
import sys as _sys

from dronenav_mj.numerics import pin as _pin

_pin()  # before torch computes anything: the same kernels, so the same numbers, on any machine

if (
    "MUJOCO_GL" not in _os.environ
    and _sys.platform.startswith("linux")
    and not _os.environ.get("DISPLAY")
):
    _os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"

from dronenav_mj.registration import register_envs as _register_envs  # noqa: E402

_register_envs()


def parallel_env(
    map: object = "open10",
    agents: int | None = None,
    scen: object = None,
    world: str = "grid",
    **kwargs: object,
) -> object:
    """K drones on one map as a PettingZoo ParallelEnv: `world` "grid" or "physics"."""
    if world == "grid":
        from dronenav_mj.envs.multi_grid import MultiGridEnv

        return MultiGridEnv(map, agents, scen, **kwargs)  # type: ignore[arg-type]
    if world == "physics":
        from dronenav_mj.envs.multi_physics import MultiQuadEnv

        return MultiQuadEnv(map, agents, scen, **kwargs)  # type: ignore[arg-type]
    raise ValueError(f"unknown world {world!r} (choose from grid, physics)")
