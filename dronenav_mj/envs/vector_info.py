"""What both vector envs share: the autoreset-mode argument, the action batch check, masked info,
and the snapshot of their between-step state that vector training checkpoints."""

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


def check_actions(actions: Any, num_envs: int, count: int = 4) -> np.ndarray:
    """The actions as an intp array of shape (B,) in 0..count-1, or ValueError naming the bad value."""
    top = count - 1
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
                raise ValueError(f"actions must be integers in 0..{top}, got {a!r}") from None
            if not np.array_equal(ai, a):
                raise ValueError(f"actions must be integers in 0..{top}, got {a!r}")
            a = ai
        elif a.dtype.kind == "u" or a.dtype.itemsize > np.dtype(np.intp).itemsize:
            if a.max() > top:
                raise ValueError(f"actions must be integers in 0..{top}, got {a.max()!r}")
        a = a.astype(np.intp)
    if (a.view(np.uintp) > top).any():  # negatives wrap to huge values
        bad = a[(a < 0) | (a > top)][0]
        raise ValueError(f"actions must be integers in 0..{top}, got {bad!r}")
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


def snapshot(env: Any, arrays: tuple[str, ...], values: tuple[str, ...]) -> dict[str, Any]:
    """A vector env's named array attributes as lists, plain values as they are, and its RNG
    state: plain Python data that torch.load(weights_only=True) reads back."""
    return {
        "arrays": {name: getattr(env, name).tolist() for name in arrays},
        "values": {name: getattr(env, name) for name in values},
        "rng": env.np_random.bit_generator.state,
    }


def restore(
    env: Any, state: dict[str, Any], arrays: tuple[str, ...], values: tuple[str, ...]
) -> None:
    """Inverse of snapshot; ValueError when the state belongs to a differently shaped env."""
    try:
        for name in arrays:
            current = getattr(env, name)
            value = np.array(state["arrays"][name], dtype=current.dtype)
            if value.shape != current.shape:
                raise ValueError(f"{name} has shape {value.shape}, the env {current.shape}")
            setattr(env, name, value)
        for name in values:
            setattr(env, name, state["values"][name])
        env.np_random.bit_generator.state = state["rng"]
    except (KeyError, TypeError) as exc:
        raise ValueError(f"not a {type(env).__name__} state ({exc!r})") from None


def generator_from_state(state: dict[str, Any]) -> np.random.Generator:
    """A numpy Generator continuing from a saved `bit_generator.state`."""
    generator = np.random.Generator(getattr(np.random, state["bit_generator"])())
    generator.bit_generator.state = state
    return generator
