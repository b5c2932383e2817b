"""What both vector envs share: the autoreset-mode argument, the action batch check, masked info."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode


def parse_autoreset_mode(value: AutoresetMode | str) -> AutoresetMode:
    """An AutoresetMode from an enum member or its value, or ValueError listing the choices."""
    try:
        return AutoresetMode(value)
    except ValueError:
        names = ", ".join(m.value for m in AutoresetMode)
        raise ValueError(f"unknown autoreset_mode {value!r} ({names})") from None


def check_actions(actions: Any, num_envs: int) -> np.ndarray:
    """The actions as an intp array of shape (B,), or ValueError naming the bad value."""
    a = np.asarray(actions)
    b = num_envs
    if a.shape != (b,):
        if a.size != b or b != 1:
            raise ValueError(f"actions must have shape ({b},), got {a.shape}")
        a = a.reshape(1)
    if a.dtype != np.intp:
        if a.dtype.kind not in "iu":
            try:
                ai = a.astype(np.intp)
            except (TypeError, ValueError):
                raise ValueError(f"actions must be integers in 0..3, got {a!r}") from None
            if not np.array_equal(ai, a):
                raise ValueError(f"actions must be integers in 0..3, got {a!r}")
            a = ai
        elif a.dtype.kind == "u" or a.dtype.itemsize > np.dtype(np.intp).itemsize:
            if a.max() > 3:
                raise ValueError(f"actions must be integers in 0..3, got {a.max()!r}")
        a = a.astype(np.intp)
    if (a.view(np.uintp) > 3).any():  # negatives wrap to huge values
        bad = a[(a < 0) | (a > 3)][0]
        raise ValueError(f"actions must be integers in 0..3, got {bad!r}")
    return a


def masked(values: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, np.ndarray]:
    """Info entries with their `_key` masks, zeroed (None) where `mask` is False."""
    info: dict[str, np.ndarray] = {}
    off = np.flatnonzero(~mask)
    for key, value in values.items():
        value = value.copy()
        value[off] = None if value.dtype == object else 0
        info[key], info["_" + key] = value, mask.copy()
    return info
