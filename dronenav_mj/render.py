"""Frames and videos: the grid world's top-down picture (and, later, MuJoCo frames)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dronenav_mj.maps import Cell, GridMap

FREE_RGB = (236, 236, 232)
GRID_RGB = (200, 200, 196)
PILLAR_RGB = (70, 70, 80)
GOAL_RGB = (60, 180, 75)
START_RGB = (250, 210, 120)
TRAIL_RGB = (120, 160, 230)
DRONE_RGB = (220, 50, 50)


def grid_frame(
    grid: GridMap,
    cell: Cell,
    goal: Cell,
    trail: Sequence[Cell] = (),
    cell_pixels: int = 32,
    drone_xy: tuple[float, float] | None = None,
) -> np.ndarray:
    """Top-down RGB image (north up): cells, pillars, goal, flown trail and the drone."""
    n, p = grid.size, cell_pixels
    img = np.empty((n * p, n * p, 3), dtype=np.uint8)
    img[:] = FREE_RGB

    def box(c: Cell, rgb: tuple[int, int, int], inset: int = 0) -> None:
        x, y = c
        r0 = (n - 1 - y) * p + inset
        c0 = x * p + inset
        img[r0 : r0 + p - 2 * inset, c0 : c0 + p - 2 * inset] = rgb

    for c in trail:
        if grid.in_bounds(c) and c not in grid.obstacles:
            box(c, TRAIL_RGB, p // 4)
    box(grid.start, START_RGB, p // 3)
    box(goal, GOAL_RGB, 2)
    yy, xx = np.mgrid[0:p, 0:p]
    disc = (xx - (p - 1) / 2) ** 2 + (yy - (p - 1) / 2) ** 2 <= (0.3 * p) ** 2
    for x, y in grid.obstacles:
        r0, c0 = (n - 1 - y) * p, x * p
        img[r0 : r0 + p, c0 : c0 + p][disc] = PILLAR_RGB
    img[::p, :] = GRID_RGB
    img[:, ::p] = GRID_RGB
    dx, dy = drone_xy if drone_xy is not None else (float(cell[0]), float(cell[1]))
    cx = (dx + 0.5) * p
    cy = (n - 1 - dy + 0.5) * p
    yy, xx = np.mgrid[0 : n * p, 0 : n * p]
    img[(xx - cx) ** 2 + (yy - cy) ** 2 <= (0.22 * p) ** 2] = DRONE_RGB
    return img
