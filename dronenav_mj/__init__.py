"""dronenav-mj: the grid MDP of a DQN-vs-Q-learning drone paper, in a grid world and in MuJoCo."""

import os as _os
import sys as _sys

if (
    "MUJOCO_GL" not in _os.environ
    and _sys.platform.startswith("linux")
    and not _os.environ.get("DISPLAY")
):
    _os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"

from dronenav_mj.registration import register_envs as _register_envs  # noqa: E402

_register_envs()
