"""Moving obstacles in MuJoCo: where each mover's mocap pillar is during a grid action.

During the action taken at step t every mover glides from its cell at step t to its cell at
step t+1 (`GridMap.movers_at`) over the first MOVER_TIME seconds of the action, along the
quintic smoothstep s(u) = 10u³ − 15u⁴ + 6u⁵ (u = elapsed / MOVER_TIME), and then stands
still; an action on a mover map lasts at least MOVER_TIME. The profile is the drone's own:
flying one cell from a hover, the controller covers about 14% / 53% / 86% of the way after
0.25 / 0.45 / 0.65 s, s(u) 13% / 50% / 87% for MOVER_TIME = 0.9 s. So a mover that leads or follows the
drone keeps a cell's distance, and only the grid's collisions (same new cell, or a swap) bring
a mover's pillar within the drone's reach.
"""

from __future__ import annotations

import math

import numpy as np

from dronenav_mj.maps import GridMap

MOVER_TIME = 0.9
"""Seconds of each grid action over which the movers move to their next cells."""


def min_ticks(grid: GridMap, max_action_time: float, control_dt: float) -> int:
    """Controller ticks an action lasts at least: MOVER_TIME's on a mover map, else 0."""
    if not grid.movers:
        return 0
    if max_action_time < MOVER_TIME:
        raise ValueError(
            f"max_action_time must be at least the movers' {MOVER_TIME} s on a mover map, "
            f"got {max_action_time!r}"
        )
    return math.ceil(MOVER_TIME / control_dt - 1e-9)


def smoothstep(u: float) -> float:
    """The quintic 10u³ − 15u⁴ + 6u⁵ on [0, 1] (1 beyond it, 0 before)."""
    if u <= 0.0:
        return 0.0
    if u >= 1.0:
        return 1.0
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


def mover_xy(grid: GridMap, t: int, cell_size: float) -> np.ndarray:
    """World (x, y) of every mover's cell centre at step t, shape (movers, 2)."""
    cells = np.array(grid.movers_at(t), dtype=np.float64).reshape(-1, 2)
    return (cells + 0.5) * cell_size


class MoverTrack:
    """The movers' world (x, y) during one grid action, written into MjData.mocap_pos."""

    def __init__(self, grid: GridMap, mocaps: tuple[int, ...], cell_size: float) -> None:
        self.grid = grid
        self.mocaps = list(mocaps)
        self.cell_size = cell_size
        self._from = np.zeros((len(mocaps), 2))
        self._to = np.zeros((len(mocaps), 2))

    def _xy(self, t: int) -> np.ndarray:
        return mover_xy(self.grid, t, self.cell_size)

    def place(self, mocap_pos: np.ndarray, t: int) -> None:
        """Stand every mover on its cell of step t."""
        self._from = self._to = self._xy(t)
        mocap_pos[self.mocaps, :2] = self._from

    def start(self, t: int) -> None:
        """Begin the action taken at step t: movers go from their step-t to their step-t+1 cells."""
        self._from, self._to = self._xy(t), self._xy(t + 1)

    def segment(self) -> tuple[np.ndarray, np.ndarray]:
        """(from, to): the movers' (x, y) at the start and the end of the current action."""
        return self._from, self._to

    def move(self, mocap_pos: np.ndarray, elapsed: float) -> None:
        """Put the movers where they are `elapsed` seconds into the action."""
        s = smoothstep(elapsed / MOVER_TIME)
        mocap_pos[self.mocaps, :2] = self._from + s * (self._to - self._from)
