"""Grid maps: the GridMap type (planar or a stack of layers), built-in layouts, parsing, shortest paths."""

from __future__ import annotations

import heapq
import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

Cell = tuple[int, ...]
"""(x, y) on a planar map, (x, y, z) on a stack of layers (z = layer index from the bottom)."""
Route = tuple[Cell, ...]
"""A mover's cyclic route: it is in cell `t mod len(route)` at step t."""

MAX_SIZE = 512
"""Largest accepted N: a bigger map is almost certainly a typo, and would not fit a physics scene."""

NEIGHBOURS: tuple[Cell, ...] = ((0, 1), (0, -1), (-1, 0), (1, 0))
NEIGHBOURS_3D: tuple[Cell, ...] = (
    (0, 1, 0),
    (0, -1, 0),
    (-1, 0, 0),
    (1, 0, 0),
    (0, 0, 1),
    (0, 0, -1),
)
"""The six moves of a stack: up (+y), down (-y), left (-x), right (+x), ascend (+z), descend (-z)."""
MAX_HEIGHT = 64
"""Most layers a stack may have (a bigger one is almost certainly a typo)."""
LAYER_SEPARATOR = "---"
"""The line between two layers of a stack (bottom layer first)."""
HOVER = 4
"""The optional hover action (`allow_wait=True`): the last action id, the drone holds its cell."""
MOVER_PREFIX = "mover"
MOVER_LINE = "mover:"
MOVER_SYMBOLS = "0123456789abcdefghijklmnopqrstuvwxyz"
TEXT_ROUTE = "o"

TEXT_FREE, TEXT_OBSTACLE, TEXT_START, TEXT_GOAL = ".", "#", "S", "G"
AGENT_PREFIX = "agent:"
"""A line `agent: sx,sy gx,gy` after the grid adds a drone (docs: the multi-drone world)."""
MOVINGAI_PASSABLE = frozenset(".GS")
MOVINGAI_BLOCKED = frozenset("@OTW")


@dataclass(frozen=True)
class GridMap:
    """An N×N map: obstacle cells, a start, a goal and moving obstacles; validated on construction."""

    size: int
    obstacles: frozenset[Cell]
    start: Cell
    goal: Cell
    name: str = field(default="", compare=False)
    agents: tuple[tuple[Cell, Cell], ...] = ()
    """The (start, goal) of each drone named by `agent:` lines; empty for a one-drone map."""
    movers: tuple[Route, ...] = ()
    """Routes of the moving obstacles (empty: a static map)."""
    height: int = 0
    """0 for a planar map (cells (x, y)); H >= 2 for a stack of H layers (cells (x, y, z))."""

    def __post_init__(self) -> None:
        if isinstance(self.size, bool) or not isinstance(self.size, (int, np.integer)):
            raise ValueError(f"map size must be an integer, got {self.size!r}")
        if self.size < 2:
            raise ValueError(f"map size must be at least 2, got {self.size}")
        if self.size > MAX_SIZE:
            raise ValueError(f"map size {self.size} exceeds the maximum {MAX_SIZE}")
        object.__setattr__(self, "size", int(self.size))
        self._check_height()
        dims = self.dims
        obstacles = frozenset(_as_cell(c, "obstacle", dims) for c in self.obstacles)
        object.__setattr__(self, "obstacles", obstacles)
        object.__setattr__(self, "start", _as_cell(self.start, "start", dims))
        object.__setattr__(self, "goal", _as_cell(self.goal, "goal", dims))
        for cell in obstacles:
            if not self.in_bounds(cell):
                raise ValueError(f"obstacle {cell} lies outside the {self.shape_text} grid")
        if self.height and (self.movers or self.agents):
            raise ValueError("movers and agent lines need a planar map, not a stack of layers")
        movers = tuple(
            tuple(_as_cell(c, f"mover {i} cell") for c in route)
            for i, route in enumerate(self.movers)
        )
        object.__setattr__(self, "movers", movers)
        for i, route in enumerate(movers):
            try:
                check_route(self.size, obstacles, self.start, route)
            except ValueError as exc:
                raise ValueError(f"mover {i}: {exc}") from None
        self.check_pair(self.start, self.goal)
        agents = tuple(
            (_as_cell(s, "agent start"), _as_cell(g, "agent goal")) for s, g in self.agents
        )
        object.__setattr__(self, "agents", agents)
        for i, (s, g) in enumerate(agents):
            self.check_agent(s, g, agents[:i])

    def _check_height(self) -> None:
        h = self.height
        if isinstance(h, bool) or not isinstance(h, (int, np.integer)):
            raise ValueError(f"map height must be an integer, got {h!r}")
        if h != 0 and not 2 <= h <= MAX_HEIGHT:
            raise ValueError(f"a stack needs 2 to {MAX_HEIGHT} layers, got {h}")
        object.__setattr__(self, "height", int(h))

    @property
    def dims(self) -> int:
        """2 for a planar map, 3 for a stack of layers."""
        return 3 if self.height else 2

    @property
    def moves(self) -> tuple[Cell, ...]:
        """The cell offset of every move action: NEIGHBOURS, or NEIGHBOURS_3D on a stack."""
        return NEIGHBOURS_3D if self.height else NEIGHBOURS

    @property
    def shape_text(self) -> str:
        """`NxN`, or `NxNxH` for a stack."""
        n = self.size
        return f"{n}x{n}x{self.height}" if self.height else f"{n}x{n}"

    def check_agent(self, start: Cell, goal: Cell, others: Iterable[tuple[Cell, Cell]]) -> None:
        """check_pair, and ValueError when the start or goal is another drone's."""
        self.check_pair(start, goal)
        for s, g in others:
            if s == start:
                raise ValueError(f"two drones start in {start}")
            if g == goal:
                raise ValueError(f"two drones have the goal {goal}")

    def in_bounds(self, cell: Cell) -> bool:
        """Whether a cell lies inside the grid (and the stack)."""
        inside = 0 <= cell[0] < self.size and 0 <= cell[1] < self.size
        return inside and (not self.height or 0 <= cell[2] < self.height)

    def is_free(self, cell: Cell) -> bool:
        """Whether a cell lies inside the grid and holds no obstacle."""
        return self.in_bounds(cell) and cell not in self.obstacles

    def check_pair(self, start: Cell, goal: Cell) -> None:
        """Raise ValueError unless start/goal are inside, free, distinct and connected."""
        for label, cell in (("start", start), ("goal", goal)):
            if len(cell) != self.dims or not self.in_bounds(cell):
                raise ValueError(f"{label} {cell} lies outside the {self.shape_text} grid")
            if cell in self.obstacles:
                raise ValueError(f"{label} {cell} is on an obstacle")
        if start == goal:
            raise ValueError(f"start and goal are the same cell {start}")
        if bfs_path(self, start, goal) is None:
            raise ValueError(f"goal {goal} is not reachable from start {start}")
        if self.movers:
            hit = self.movers_at(0)
            if start in hit:
                raise ValueError(f"start {start} holds mover {hit.index(start)} at step 0")
            if astar_path(self, start, goal) is None:
                raise ValueError(f"goal {goal} is not reachable from start {start} past the movers")

    @cached_property
    def block_names(self) -> dict[Cell, str]:
        """A stack's obstacle voxel -> the name of the box of its vertical run (obstacle_name)."""
        return {
            (x, y, z): block_name(x, y, z0, z1)
            for x, y, z0, z1 in vertical_runs(self)
            for z in range(z0, z1 + 1)
        }

    # ------------------------------------------------------------ movers in time

    @cached_property
    def period(self) -> int:
        """L: the least common multiple of the route lengths (1 without movers)."""
        return math.lcm(*(len(r) for r in self.movers)) if self.movers else 1

    @cached_property
    def _schedule(self) -> tuple[tuple[Cell, ...], ...]:
        return tuple(tuple(r[t % len(r)] for r in self.movers) for t in range(self.period))

    def movers_at(self, t: int) -> tuple[Cell, ...]:
        """Every mover's cell at step t (an empty tuple without movers)."""
        return self._schedule[t % self.period]

    def mover_hit(self, cell: Cell, nxt: Cell, t: int) -> int | None:
        """The first mover that a drone going from `cell` (step t) to `nxt` (step t+1) hits, or None.

        A hit is a vertex collision (the mover's cell at t+1 is `nxt`) or a swap (the mover goes
        from `nxt` to `cell`), checked for every mover; the movers and the drone move at once.
        """
        if not self.movers:
            return None
        now, then = self.movers_at(t), self.movers_at(t + 1)
        for i, (a, b) in enumerate(zip(now, then)):
            if b == nxt or (a == nxt and b == cell and nxt != cell):
                return i
        return None

    def with_start_goal(self, start: Cell | None = None, goal: Cell | None = None) -> GridMap:
        """A copy with another start and/or goal (validated)."""
        return GridMap(
            self.size,
            self.obstacles,
            self.start if start is None else start,
            self.goal if goal is None else goal,
            self.name,
            self.agents,
            self.movers,
            self.height,
        )

    def occupancy(self) -> np.ndarray:
        """Boolean array indexed [y, x] ([z, y, x] on a stack), True where an obstacle stands."""
        shape = (self.height,) * (self.dims - 2) + (self.size, self.size)
        occ = np.zeros(shape, dtype=bool)
        for cell in self.obstacles:
            occ[cell[::-1]] = True
        return occ

    def cells(self) -> list[Cell]:
        """Every cell, row by row from the south (and layer by layer from the bottom)."""
        n = self.size
        if self.height:
            return [(x, y, z) for z in range(self.height) for y in range(n) for x in range(n)]
        return [(x, y) for y in range(n) for x in range(n)]

    def free_cells(self) -> list[Cell]:
        """All free cells, row by row from the south (and layer by layer from the bottom)."""
        return [c for c in self.cells() if c not in self.obstacles]

    def reachable_from(self, cell: Cell) -> set[Cell]:
        """Free cells 4-connected to `cell` (itself included)."""
        seen = {cell}
        queue = deque([cell])
        while queue:
            for nxt in self.neighbours(queue.popleft()):
                if nxt not in seen:
                    seen.add(nxt)
                    queue.append(nxt)
        return seen

    def neighbours(self, cell: Cell) -> Iterable[Cell]:
        """Free 4-connected (6-connected on a stack) neighbours of a cell."""
        if self.height:
            x, y, z = cell
            for dx, dy, dz in NEIGHBOURS_3D:
                nxt = (x + dx, y + dy, z + dz)
                if self.is_free(nxt):
                    yield nxt
            return
        x, y = cell
        for dx, dy in NEIGHBOURS:
            nxt = (x + dx, y + dy)
            if self.is_free(nxt):
                yield nxt

    def to_text(self) -> str:
        """The ASCII text format (first line = northernmost row; a stack's layers bottom first)."""
        if self.height:
            layers = [self._layer_rows(z) for z in range(self.height)]
            return f"\n{LAYER_SEPARATOR}\n".join("\n".join(rows) for rows in layers) + "\n"
        rows = self._layer_rows(None)
        rows += [f"{AGENT_PREFIX} {s[0]},{s[1]} {g[0]},{g[1]}" for s, g in self.agents]
        rows += [route_line(r) for r in self.movers]
        return "\n".join(rows) + "\n"

    def _layer_rows(self, z: int | None) -> list[str]:
        """The text rows of layer z (None: the planar map), north row first."""
        rows = []
        for y in range(self.size - 1, -1, -1):
            row = []
            for x in range(self.size):
                c = (x, y) if z is None else (x, y, z)
                if c == self.start:
                    row.append(TEXT_START)
                elif c == self.goal:
                    row.append(TEXT_GOAL)
                elif c in self.obstacles:
                    row.append(TEXT_OBSTACLE)
                else:
                    row.append(TEXT_FREE)
            rows.append("".join(row))
        return rows

    def drawing(self) -> str:
        """to_text() with every mover drawn: its index at its step-0 cell, `o` on the rest of its route."""
        if not self.movers:
            return self.to_text()
        rows = [list(r) for r in self.to_text().split("\n")[: self.size]]
        for i, route in enumerate(self.movers):
            for k, (x, y) in enumerate(route):
                ch = rows[self.size - 1 - y][x]
                if k == 0:
                    rows[self.size - 1 - y][x] = MOVER_SYMBOLS[i % len(MOVER_SYMBOLS)]
                elif ch == TEXT_FREE:
                    rows[self.size - 1 - y][x] = TEXT_ROUTE
        lines = ["".join(r) for r in rows] + [route_line(r) for r in self.movers]
        return "\n".join(lines) + "\n"

    def drawing_layers(self) -> str:
        """A stack's layers top first, each under a `layer z` heading (what `maps show` prints)."""
        blocks = [
            f"layer {z}"
            + (" (top)" if z == self.height - 1 else " (bottom)" if z == 0 else "")
            + "\n"
            + "\n".join(self._layer_rows(z))
            for z in range(self.height - 1, -1, -1)
        ]
        return "\n".join(blocks) + "\n"

    def to_dict(self) -> dict:
        """JSON-ready description (size, obstacles, start, goal, movers, optimal length and path).

        A stack adds `height`; its cells are [x, y, z].
        """
        path = astar_path(self)
        assert path is not None  # validated on construction
        layers = {"height": self.height} if self.height else {}
        return {
            "name": self.name,
            "size": self.size,
            **layers,
            "obstacles": sorted([list(c) for c in self.obstacles]),
            "start": list(self.start),
            "goal": list(self.goal),
            "movers": [[list(c) for c in r] for r in self.movers],
            "optimal_length": len(path) - 1,
            "optimal_path": [list(c) for c in path],
        }


def _as_cell(value: object, label: str, dims: int = 2) -> Cell:
    try:
        coords = tuple(value)  # type: ignore[arg-type]
    except TypeError:
        coords = ()
    if len(coords) != dims:
        what = "an (x, y) pair" if dims == 2 else "an (x, y, z) triple"
        raise ValueError(f"{label} must be {what}, got {value!r}") from None
    for v in coords:
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise ValueError(f"{label} must have integer coordinates, got {value!r}")
    return tuple(int(v) for v in coords)


def check_route(size: int, obstacles: frozenset[Cell], start: Cell, route: Route) -> None:
    """ValueError unless a route is non-empty, on the grid, free, stepwise (cyclically) and off start."""
    if not route:
        raise ValueError("a mover needs at least one cell")
    for cell in route:
        if not (0 <= cell[0] < size and 0 <= cell[1] < size):
            raise ValueError(f"unknown cell {cell}: outside the {size}x{size} grid")
        if cell in obstacles:
            raise ValueError(f"route passes through the pillar at {cell}")
    for i, (a, b) in enumerate(zip(route, route[1:] + route[:1])):
        if abs(a[0] - b[0]) + abs(a[1] - b[1]) > 1:
            where = "back to its first cell" if i == len(route) - 1 else "to"
            raise ValueError(f"route jumps more than one cell, from {a} {where} {b}")
    if route[0] == start:
        raise ValueError(f"route is on the start cell {start} at step 0")


def route_line(route: Route) -> str:
    """The text format's line of a mover: `mover: x0,y0 x1,y1 ...`."""
    return "mover: " + " ".join(f"{x},{y}" for x, y in route)


def pillar_name(cell: Cell) -> str:
    """Name of the pillar standing on an obstacle cell (its `info["collision_with"]` and geom)."""
    return f"pillar_{cell[0]}_{cell[1]}"


def block_name(x: int, y: int, z0: int, z1: int) -> str:
    """Name of the box of a stack's vertical obstacle run at (x, y), layers z0..z1 (its geom)."""
    return f"block_{x}_{y}_{z0}_{z1}"


def vertical_runs(grid: GridMap) -> list[tuple[int, int, int, int]]:
    """Every maximal vertical run of a stack's obstacle voxels as (x, y, z0, z1), z1 inclusive."""
    runs = []
    for x, y, z in sorted(grid.obstacles, key=lambda c: (c[0], c[1], c[2])):
        if runs and runs[-1][:2] == (x, y) and runs[-1][3] == z - 1:
            runs[-1] = (x, y, runs[-1][2], z)
        else:
            runs.append((x, y, z, z))
    return runs


def obstacle_name(grid: GridMap, cell: Cell) -> str:
    """What a collision with an obstacle cell reports: its pillar, or on a stack its run's box."""
    if not grid.height:
        return pillar_name(cell)
    return grid.block_names[cell]


def mover_name(index: int) -> str:
    """The name of mover `index` (its `info["collision_with"]` and its MuJoCo geom)."""
    return f"{MOVER_PREFIX}{index}"


# ---------------------------------------------------------------- shortest paths


def astar_path(
    grid: GridMap,
    start: Cell | None = None,
    goal: Cell | None = None,
    *,
    phase: int = 0,
    allow_wait: bool = False,
) -> list[Cell] | None:
    """Shortest path from start to goal (at step `phase`) as a list of cells, or None.

    Without movers: A* on the 4-connected grid (6-connected on a stack; Manhattan heuristic,
    in 3D on a stack). With movers: A* over
    (cell, t mod L), every action one step; a drone holds its cell only by a move off the grid
    at an edge (a repeated cell in the path), or by hovering when `allow_wait`; a move that
    meets a mover (vertex or swap, `GridMap.mover_hit`) is never taken.
    """
    start = grid.start if start is None else start
    goal = grid.goal if goal is None else goal
    if grid.movers:
        return _timed_astar(grid, start, goal, phase % grid.period, allow_wait)

    def h(c: Cell) -> int:
        return sum(abs(a - b) for a, b in zip(c, goal))

    g_cost = {start: 0}
    parent: dict[Cell, Cell] = {}
    heap = [(h(start), 0, start)]
    while heap:
        _, g, cell = heapq.heappop(heap)
        if cell == goal:
            return _unwind(parent, start, goal)
        if g > g_cost[cell]:
            continue
        for nxt in grid.neighbours(cell):
            ng = g + 1
            if ng < g_cost.get(nxt, 1 << 30):
                g_cost[nxt] = ng
                parent[nxt] = cell
                heapq.heappush(heap, (ng + h(nxt), ng, nxt))
    return None


def _timed_astar(
    grid: GridMap, start: Cell, goal: Cell, phase: int, allow_wait: bool
) -> list[Cell] | None:
    """A* over (cell, phase) states; see astar_path."""
    n, period = grid.size, grid.period
    gx, gy = goal
    root = (start, phase)
    g_cost = {root: 0}
    parent: dict[tuple[Cell, int], tuple[Cell, int]] = {}
    heap = [(abs(start[0] - gx) + abs(start[1] - gy), 0, start, phase)]
    while heap:
        _, g, cell, p = heapq.heappop(heap)
        if cell == goal:
            path = [(cell, p)]
            while path[-1] != root:
                path.append(parent[path[-1]])
            return [c for c, _ in reversed(path)]
        if g > g_cost[(cell, p)]:
            continue
        x, y = cell
        q = (p + 1) % period
        seen: set[Cell] = set()
        for dx, dy in NEIGHBOURS:
            nxt = (x + dx, y + dy)
            if not (0 <= nxt[0] < n and 0 <= nxt[1] < n):
                nxt = cell
            elif nxt in grid.obstacles:
                continue
            seen.add(nxt)
        if allow_wait:
            seen.add(cell)
        for nxt in sorted(seen):
            if grid.mover_hit(cell, nxt, p) is not None:
                continue
            state, ng = (nxt, q), g + 1
            if ng < g_cost.get(state, 1 << 30):
                g_cost[state] = ng
                parent[state] = (cell, p)
                h = abs(nxt[0] - gx) + abs(nxt[1] - gy)
                heapq.heappush(heap, (ng + h, ng, nxt, q))
    return None


def bfs_path(
    grid: GridMap, start: Cell | None = None, goal: Cell | None = None
) -> list[Cell] | None:
    """Breadth-first shortest path on the 4-connected grid (6 on a stack) ignoring movers, or None."""
    start = grid.start if start is None else start
    goal = grid.goal if goal is None else goal
    return _bfs(grid.size, grid.obstacles, start, goal, grid.height)


def _bfs(
    n: int, obstacles: frozenset[Cell], start: Cell, goal: Cell, height: int = 0
) -> list[Cell] | None:
    """BFS on the N×N grid, or on the N×N×H stack when `height` (6-connected)."""
    moves = NEIGHBOURS_3D if height else NEIGHBOURS
    limits = (n, n, height) if height else (n, n)
    parent: dict[Cell, Cell] = {}
    seen = {start}
    queue = deque([start])
    while queue:
        cell = queue.popleft()
        if cell == goal:
            return _unwind(parent, start, goal)
        for step in moves:
            nxt = tuple(c + d for c, d in zip(cell, step))
            if nxt in seen or nxt in obstacles:
                continue
            if all(0 <= v < lim for v, lim in zip(nxt, limits)):
                seen.add(nxt)
                parent[nxt] = cell
                queue.append(nxt)
    return None


def _unwind(parent: dict[Cell, Cell], start: Cell, goal: Cell) -> list[Cell]:
    path = [goal]
    while path[-1] != start:
        path.append(parent[path[-1]])
    path.reverse()
    return path


def optimal_length(
    grid: GridMap,
    start: Cell | None = None,
    goal: Cell | None = None,
    *,
    phase: int = 0,
    allow_wait: bool = False,
) -> int:
    """Number of actions on the oracle's shortest path (ValueError when unreachable)."""
    path = astar_path(grid, start, goal, phase=phase, allow_wait=allow_wait)
    if path is None:
        raise ValueError(f"goal {goal or grid.goal} is not reachable from {start or grid.start}")
    return len(path) - 1


def path_actions(path: list[Cell], size: int | None = None, allow_wait: bool = False) -> list[int]:
    """The action indices (0 up, 1 down, 2 left, 3 right, 4 hover) that fly a cell path.

    On a stack ((x, y, z) cells) the six moves of NEIGHBOURS_3D (4 ascend, 5 descend).
    A repeated cell (a hold) is the hover action when `allow_wait`, else the first move that
    leaves an N = `size` grid from that cell (ValueError when the cell is not at an edge).
    """
    if path and len(path[0]) == 3:
        return [NEIGHBOURS_3D.index(_offset(a, b)) for a, b in zip(path, path[1:])]
    actions = []
    for (x0, y0), (x1, y1) in zip(path, path[1:]):
        if (x0, y0) != (x1, y1):
            actions.append(NEIGHBOURS.index((x1 - x0, y1 - y0)))
            continue
        if allow_wait:
            actions.append(HOVER)
            continue
        off = [
            a
            for a, (dx, dy) in enumerate(NEIGHBOURS)
            if size is not None and not (0 <= x0 + dx < size and 0 <= y0 + dy < size)
        ]
        if not off:
            raise ValueError(f"the path holds cell {(x0, y0)}, which is not at an edge")
        actions.append(off[0])
    return actions


def _offset(a: Cell, b: Cell) -> Cell:
    return tuple(q - p for p, q in zip(a, b))


def dead_ends(grid: GridMap) -> list[Cell]:
    """Free cells with exactly one free neighbour (cul-de-sacs), other than start and goal."""
    return [
        c
        for c in grid.free_cells()
        if c not in (grid.start, grid.goal) and len(list(grid.neighbours(c))) == 1
    ]


# ---------------------------------------------------------------- parsing


def parse_text(text: str, source: str = "<text>", name: str = "") -> GridMap:
    """Parse the ASCII format (`.` free, `#` obstacle, `S`, `G`; first line is the north row).

    Lines holding only `---` separate the layers of a stack, bottom layer first (_parse_layers).

    Lines after the grid: `agent: sx,sy gx,gy` adds a drone (the multi-drone world) and
    `mover: x0,y0 x1,y1 ...` a moving obstacle (see check_route).
    """
    lines = [ln.rstrip("\r") for ln in text.split("\n")]
    first_extra = next(
        (i for i, ln in enumerate(lines) if ln.strip().startswith((AGENT_PREFIX, MOVER_LINE))),
        len(lines),
    )
    extra = [(i, ln.strip()) for i, ln in enumerate(lines[first_extra:], first_extra + 1)]
    extra = [(i, ln) for i, ln in extra if ln]
    lines = lines[:first_extra]
    while lines and not lines[-1].strip():
        lines.pop()
    for i, line in extra:
        if not line.startswith((AGENT_PREFIX, MOVER_LINE)):
            raise ValueError(
                f"{source}:{i}: expected an 'agent: ...' or 'mover: x0,y0 x1,y1 ...' line, "
                f"got {line!r}"
            )
    if any(ln.strip() == LAYER_SEPARATOR for ln in lines):
        if extra:
            i, line = extra[0]
            raise ValueError(
                f"{source}:{i}: movers and agent lines need a planar map, not a stack of layers"
            )
        return _parse_layers(lines, source, name)
    agent_lines = [(i, line) for i, line in extra if line.startswith(AGENT_PREFIX)]
    mover_lines = [(i, line) for i, line in extra if line.startswith(MOVER_LINE)]
    agents = [_parse_agent(line, f"{source}:{i}") for i, line in agent_lines]
    if not lines:
        raise ValueError(f"{source}: empty map")
    width = len(lines[0])
    if width == 0:
        raise ValueError(f"{source}:1: empty first row")
    if len(lines) != width:
        raise ValueError(f"{source}: map must be square, got {len(lines)} rows of {width} columns")
    n = width
    obstacles: set[Cell] = set()
    starts: list[tuple[Cell, int, int]] = []
    goals: list[tuple[Cell, int, int]] = []
    for i, line in enumerate(lines):
        if len(line) != width:
            raise ValueError(
                f"{source}:{i + 1}: row has {len(line)} columns, expected {width} (ragged rows)"
            )
        y = n - 1 - i
        for x, ch in enumerate(line):
            if ch == TEXT_OBSTACLE:
                obstacles.add((x, y))
            elif ch == TEXT_START:
                starts.append(((x, y), i + 1, x + 1))
            elif ch == TEXT_GOAL:
                goals.append(((x, y), i + 1, x + 1))
            elif ch != TEXT_FREE:
                raise ValueError(f"{source}:{i + 1}:{x + 1}: unknown character {ch!r}")
    where = source
    if agents and not starts and not goals:
        start, goal = agents[0]
        where = f"{source}:{agent_lines[0][0]}"
    else:
        start = _single(starts, "S", source)
        goal = _single(goals, "G", source)
    movers = _parse_movers(mover_lines, n, frozenset(obstacles), start, source)
    grid = _build(n, obstacles, start, goal, where, name, movers)
    for i, (s, g) in enumerate(agents):
        try:
            grid.check_agent(s, g, agents[:i])
        except ValueError as exc:
            raise ValueError(f"{source}:{agent_lines[i][0]}: {exc}") from None
    if not agents:
        return grid
    return GridMap(n, grid.obstacles, start, goal, name, tuple(agents), movers)


def _parse_layers(lines: list[str], source: str, name: str) -> GridMap:
    """A stack of equal N×N layers, bottom first, between `---` lines; S and G once in the stack.

    Errors name the file, line and column (where there is one) and the layer.
    """
    layers: list[list[tuple[int, str]]] = [[]]
    seps = [0]
    for i, line in enumerate(lines, 1):
        if line.strip() == LAYER_SEPARATOR:
            layers.append([])
            seps.append(i)
        else:
            layers[-1].append((i, line))
    for rows in layers:
        while rows and not rows[0][1].strip():
            rows.pop(0)
        while rows and not rows[-1][1].strip():
            rows.pop()
    if len(layers) > MAX_HEIGHT:
        raise ValueError(f"{source}: {len(layers)} layers exceed the maximum {MAX_HEIGHT}")
    for z, rows in enumerate(layers):
        if not rows:
            raise ValueError(f"{source}:{max(seps[z], 1)}: layer {z} is empty")
    first_line, first_row = layers[0][0]
    n = len(first_row)
    if len(layers[0]) != n:
        raise ValueError(
            f"{source}:{first_line}: layer 0 has {len(layers[0])} rows of {n} columns; "
            "a layer must be square"
        )
    obstacles: set[Cell] = set()
    found: dict[str, list[tuple[Cell, int, int, int]]] = {TEXT_START: [], TEXT_GOAL: []}
    for z, rows in enumerate(layers):
        if len(rows) != n:
            raise ValueError(
                f"{source}:{rows[0][0]}: layer {z} has {len(rows)} rows, expected {n} "
                "(every layer is the same N×N square)"
            )
        for k, (i, line) in enumerate(rows):
            if len(line) != n:
                raise ValueError(
                    f"{source}:{i}: layer {z}: row has {len(line)} columns, expected {n}"
                )
            y = n - 1 - k
            for x, ch in enumerate(line):
                if ch == TEXT_OBSTACLE:
                    obstacles.add((x, y, z))
                elif ch in found:
                    found[ch].append(((x, y, z), z, i, x + 1))
                elif ch != TEXT_FREE:
                    raise ValueError(f"{source}:{i}:{x + 1}: layer {z}: unknown character {ch!r}")
    for ch, hits in found.items():
        if not hits:
            raise ValueError(f"{source}: no '{ch}' cell in any of the {len(layers)} layers")
        if len(hits) > 1:
            (_, z1, l1, c1), (_, z2, l2, c2) = hits[0], hits[1]
            raise ValueError(
                f"{source}:{l2}:{c2}: layer {z2}: second '{ch}' "
                f"(first in layer {z1}, line {l1}, column {c1})"
            )
    (start, *_), (goal, gz, gl, gc) = found[TEXT_START][0], found[TEXT_GOAL][0]
    if _bfs(n, frozenset(obstacles), start, goal, len(layers)) is None:
        raise ValueError(
            f"{source}:{gl}:{gc}: layer {gz}: goal {goal} is not reachable from start {start}"
        )
    return _build(n, obstacles, start, goal, source, name, height=len(layers))


def _parse_agent(line: str, where: str) -> tuple[Cell, Cell]:
    parts = line[len(AGENT_PREFIX) :].split()
    try:
        if len(parts) != 2:
            raise ValueError
        start, goal = (tuple(int(v) for v in p.split(",")) for p in parts)
        return _as_cell(start, "start"), _as_cell(goal, "goal")
    except ValueError:
        raise ValueError(f"{where}: expected 'agent: sx,sy gx,gy', got {line!r}") from None


def _parse_movers(
    lines: list[tuple[int, str]], n: int, obstacles: frozenset[Cell], start: Cell, source: str
) -> tuple[Route, ...]:
    """Routes of the (line number, `mover:` line) pairs, validated with errors naming the line."""
    routes = []
    for i, text in lines:
        where = f"{source}:{i}"
        route = []
        for token in text[len(MOVER_LINE) :].split():
            parts = token.split(",")
            if len(parts) != 2 or not all(p.strip().lstrip("-").isdigit() for p in parts):
                raise ValueError(f"{where}: unknown cell {token!r} (expected X,Y)")
            route.append((int(parts[0]), int(parts[1])))
        try:
            check_route(n, obstacles, start, tuple(route))
        except ValueError as exc:
            raise ValueError(f"{where}: mover {len(routes)}: {exc}") from None
        routes.append(tuple(route))
    return tuple(routes)


def parse_movingai(
    text: str,
    source: str = "<text>",
    start: Cell | None = None,
    goal: Cell | None = None,
    name: str = "",
) -> GridMap:
    """Parse the Moving AI Lab `.map` format; it has no start/goal, so both must be given."""
    lines = [ln.rstrip("\r") for ln in text.split("\n")]
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].strip().lower() != "map":
        line = lines[i].strip()
        if line:
            parts = line.split()
            if len(parts) != 2 or parts[0] not in ("type", "height", "width"):
                raise ValueError(f"{source}:{i + 1}: bad header line {line!r}")
            header[parts[0]] = parts[1]
        i += 1
    if i == len(lines):
        raise ValueError(f"{source}: no 'map' line (not a Moving AI .map file)")
    for key in ("height", "width"):
        if key not in header:
            raise ValueError(f"{source}: header lacks '{key}'")
        if not header[key].isdigit():
            raise ValueError(f"{source}: header '{key}' is not a number: {header[key]!r}")
    h, w = int(header["height"]), int(header["width"])
    if h != w:
        raise ValueError(f"{source}: map must be square, header says {h}x{w}")
    rows = lines[i + 1 : i + 1 + h]
    if len(rows) < h:
        raise ValueError(f"{source}: expected {h} map rows, found {len(rows)}")
    obstacles: set[Cell] = set()
    for r, row in enumerate(rows):
        lineno = i + 2 + r
        if len(row) != w:
            raise ValueError(f"{source}:{lineno}: row has {len(row)} columns, expected {w}")
        y = h - 1 - r
        for x, ch in enumerate(row):
            if ch in MOVINGAI_BLOCKED:
                obstacles.add((x, y))
            elif ch not in MOVINGAI_PASSABLE:
                raise ValueError(f"{source}:{lineno}:{x + 1}: unknown character {ch!r}")
    if start is None or goal is None:
        raise ValueError(f"{source}: a .map file has no start/goal; pass --start X,Y --goal X,Y")
    return _build(w, obstacles, start, goal, source, name)


def _single(found: list[tuple[Cell, int, int]], ch: str, source: str) -> Cell:
    if not found:
        raise ValueError(f"{source}: no '{ch}' cell")
    if len(found) > 1:
        (_, l1, c1), (_, l2, c2) = found[0], found[1]
        raise ValueError(f"{source}:{l2}:{c2}: second '{ch}' (first at line {l1}, column {c1})")
    return found[0][0]


def _build(
    n: int,
    obstacles: set[Cell],
    start: Cell,
    goal: Cell,
    source: str,
    name: str,
    movers: tuple[Route, ...] = (),
    height: int = 0,
) -> GridMap:
    try:
        return GridMap(n, frozenset(obstacles), start, goal, name, movers=movers, height=height)
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None


# ---------------------------------------------------------------- built-in layouts

PAPER10 = """\
.........G
.....#....
..........
....#..###
.......#..
..#..#....
....#....#
####.##...
......##..
S.........
"""

PHYSICS5 = """\
....G
.#.#.
.#...
...#.
S....
"""

DETOUR3D = """\
G.......
........
...#....
#####.##
#####.##
......#.
.#......
S.......
---
........
........
...#....
########
########
......#.
.#......
........
---
........
........
........
##......
##......
........
........
........
---
........
........
........
##......
##......
........
........
........
"""
"""8×8×4: a wall two layers high across the map (y 3-4), over it at layer 2 beside the two
western columns that reach the top, or under it through a ground-level tunnel at x = 5."""

BUILTIN_TEXT = {"paper10": PAPER10, "physics5": PHYSICS5, "detour3d": DETOUR3D}
BUILTIN_DESCRIPTIONS = {
    "paper10": "10x10, 18 pillars, start (0,0), goal (9,9); A* 22 moves (Manhattan 18), two dead ends",
    "open10": "10x10 without obstacles, start (0,0), goal (9,9)",
    "physics5": "5x5, 4 pillars, start (0,0), goal (4,4): small enough to train in physics",
    "paper10-movers": "paper10's pillars plus 3 movers drawn by random_movers (seed 0); A* 24 moves",
    "random:N:DENSITY:SEED": "N x N with about DENSITY of the cells blocked, solvable, seeded",
    "random:N:DENSITY:SEED:MOVERS": "the same pillars plus MOVERS patrolling movers, solvable",
    "detour3d": "8x8x4, start (0,0,0), goal (0,7,0); A* 15 over a wall (Manhattan 7, tunnel 17)",
    "random3d:N:H:DENSITY:SEED": "N x N x H layers: columns, beams and overhangs, solvable, seeded",
}
MAX_RANDOM_LEG = 3
"""A random mover patrols a walk of 1..MAX_RANDOM_LEG steps and back (routes of 2, 4 or 6 cells)."""


def builtin_names() -> list[str]:
    """Names accepted by load_map besides file paths."""
    return list(BUILTIN_DESCRIPTIONS)


def random_map(
    n: int, density: float, seed: int, max_tries: int = 1000, movers: int = 0
) -> GridMap:
    """A solvable N×N map with about `density` of the cells blocked, start (0,0), goal (N-1,N-1).

    `movers` adds that many patrolling movers (random_movers) to the same pillars.
    """
    if not 0.0 <= density < 0.9:
        raise ValueError(f"random map density must be in [0, 0.9), got {density}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 2 <= n <= MAX_SIZE:
        raise ValueError(f"map size must be an integer in [2, {MAX_SIZE}], got {n!r}")
    start, goal = (0, 0), (n - 1, n - 1)
    rng = np.random.default_rng(seed)
    count = int(round(density * n * n))
    cells = [(x, y) for y in range(n) for x in range(n) if (x, y) not in (start, goal)]
    count = min(count, len(cells) - (2 * n - 3))  # leave room for at least one path
    for _ in range(max_tries):
        idx = rng.choice(len(cells), size=count, replace=False)
        obstacles = frozenset(cells[i] for i in idx)
        if _bfs(n, obstacles, start, goal) is not None:
            grid = GridMap(n, obstacles, start, goal, f"random:{n}:{density:g}:{seed}")
            return random_movers(grid, movers, seed, max_tries) if movers else grid
    raise ValueError(f"no solvable {n}x{n} map with density {density} in {max_tries} tries")


def random_map_3d(n: int, height: int, density: float, seed: int, max_tries: int = 1000) -> GridMap:
    """A solvable N×N×H stack with about `density` of the voxels blocked, seeded.

    Start (0, 0, 0), goal (N-1, N-1, H-1). The obstacles are structures, not single voxels:
    columns from the floor (random height), overhangs from the ceiling (random depth) and
    horizontal beams of 2..N/2 cells along x or y in one layer; drawn until BFS solves the map.
    """
    if not 0.0 <= density < 0.9:
        raise ValueError(f"random map density must be in [0, 0.9), got {density}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 2 <= n <= MAX_SIZE:
        raise ValueError(f"map size must be an integer in [2, {MAX_SIZE}], got {n!r}")
    if (
        isinstance(height, bool)
        or not isinstance(height, (int, np.integer))
        or not 2 <= height <= MAX_HEIGHT
    ):
        raise ValueError(f"map height must be an integer in [2, {MAX_HEIGHT}], got {height!r}")
    start, goal = (0, 0, 0), (n - 1, n - 1, height - 1)
    rng = np.random.default_rng(seed)
    room = 2 * (n - 1) + height - 1 + 1  # at least one path's cells stay free
    target = min(int(round(density * n * n * height)), n * n * height - room)
    for _ in range(max_tries):
        blocked: set[Cell] = set()
        while len(blocked) < target:
            for voxel in _random_structure(rng, n, height):
                if voxel not in (start, goal) and len(blocked) < target:
                    blocked.add(voxel)
        obstacles = frozenset(blocked)
        if _bfs(n, obstacles, start, goal, height) is not None:
            name = f"random3d:{n}:{height}:{density:g}:{seed}"
            return GridMap(n, obstacles, start, goal, name, height=height)
    raise ValueError(
        f"no solvable {n}x{n}x{height} map with density {density} in {max_tries} tries"
    )


def _random_structure(rng: np.random.Generator, n: int, height: int) -> list[Cell]:
    """The voxels of one random column, overhang or beam (random3d maps)."""
    x, y = (int(v) for v in rng.integers(n, size=2))
    kind = float(rng.random())
    if kind < 0.45:  # a column standing on the floor
        return [(x, y, z) for z in range(int(rng.integers(1, height + 1)))]
    if kind < 0.65:  # an overhang hanging from the ceiling
        return [(x, y, z) for z in range(int(rng.integers(1, height)), height)]
    z = int(rng.integers(height))
    length = int(rng.integers(2, max(3, n // 2 + 1)))
    if rng.random() < 0.5:
        return [(x + k, y, z) for k in range(length) if x + k < n]
    return [(x, y + k, z) for k in range(length) if y + k < n]


def random_movers(grid: GridMap, count: int, seed: int, max_tries: int = 1000) -> GridMap:
    """`grid` plus `count` movers, each patrolling a random walk and back, solvable, seeded.

    A route is a self-avoiding walk w0..wk (k uniform in 1..MAX_RANDOM_LEG, shorter when it
    is boxed in) over free cells other than start and goal, followed back: w0..wk, wk-1..w1. Maps are drawn until the oracle solves one.
    """
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0:
        raise ValueError(f"mover count must be a non-negative integer, got {count!r}")
    rng = np.random.default_rng([seed, 1])
    cells = [c for c in grid.free_cells() if c not in (grid.start, grid.goal)]
    free = set(cells)
    if count and not cells:
        raise ValueError("no free cell for a mover")
    for _ in range(max_tries):
        routes = []
        for _ in range(count):
            walk = [cells[int(rng.integers(len(cells)))]]
            for _ in range(int(rng.integers(1, MAX_RANDOM_LEG + 1))):
                x, y = walk[-1]
                options = [
                    (x + dx, y + dy)
                    for dx, dy in NEIGHBOURS
                    if (x + dx, y + dy) in free and (x + dx, y + dy) not in walk
                ]
                if not options:
                    break
                walk.append(options[int(rng.integers(len(options)))])
            routes.append(tuple(walk + walk[-2:0:-1]))
        try:
            return GridMap(
                grid.size,
                grid.obstacles,
                grid.start,
                grid.goal,
                f"{grid.name}:{count}",
                movers=tuple(routes),
            )
        except ValueError:
            continue
    raise ValueError(f"no solvable placement of {count} movers in {max_tries} tries")


def load_map(
    spec: str | Path | GridMap, start: Cell | None = None, goal: Cell | None = None
) -> GridMap:
    """A map from a built-in name, `random:N:DENSITY:SEED`, a `.txt`/`.map` file, or a GridMap."""
    if isinstance(spec, GridMap):
        grid = spec
    else:
        text_spec = str(spec)
        if text_spec in BUILTIN_TEXT:
            grid = parse_text(BUILTIN_TEXT[text_spec], text_spec, text_spec)
        elif text_spec == "open10":
            grid = GridMap(10, frozenset(), (0, 0), (9, 9), "open10")
        elif text_spec == "paper10-movers":  # the generic mover draw, its first seed, unselected
            drawn = random_movers(load_map("paper10"), 3, 0)
            grid = GridMap(
                10, drawn.obstacles, drawn.start, drawn.goal, text_spec, movers=drawn.movers
            )
        elif text_spec.startswith("random:"):
            grid = _random_from_spec(text_spec)
        elif text_spec.startswith("random3d:"):
            grid = _random3d_from_spec(text_spec)
        else:
            grid = _load_file(Path(text_spec), start, goal)
    if start is not None or goal is not None:
        try:
            grid = grid.with_start_goal(start, goal)
        except ValueError as exc:
            where = (grid.name or "map") if isinstance(spec, GridMap) else spec
            raise ValueError(f"{where}: {exc}") from None
    return grid


def _random_from_spec(spec: str) -> GridMap:
    parts = spec.split(":")
    usage = f"random map spec must be random:N:DENSITY:SEED[:MOVERS], got {spec!r}"
    if len(parts) not in (4, 5):
        raise ValueError(usage)
    try:
        n, density, seed = int(parts[1]), float(parts[2]), int(parts[3])
        movers = int(parts[4]) if len(parts) == 5 else 0
    except ValueError:
        raise ValueError(usage) from None
    if movers < 0:
        raise ValueError(usage)
    try:
        return random_map(n, density, seed, movers=movers)
    except ValueError as exc:
        raise ValueError(f"{spec}: {exc}") from None


def _random3d_from_spec(spec: str) -> GridMap:
    parts = spec.split(":")
    usage = f"random 3D map spec must be random3d:N:H:DENSITY:SEED, got {spec!r}"
    if len(parts) != 5:
        raise ValueError(usage)
    try:
        n, height, density, seed = int(parts[1]), int(parts[2]), float(parts[3]), int(parts[4])
    except ValueError:
        raise ValueError(usage) from None
    try:
        return random_map_3d(n, height, density, seed)
    except ValueError as exc:
        raise ValueError(f"{spec}: {exc}") from None


def _load_file(path: Path, start: Cell | None, goal: Cell | None) -> GridMap:
    if not path.exists():
        known = ", ".join(builtin_names())
        raise ValueError(f"map {str(path)!r} is neither a built-in map ({known}) nor a file")
    if path.is_dir():
        raise ValueError(f"{path}: is a directory, not a map file")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ({exc.strerror})") from None
    if b"\x00" in raw:
        raise ValueError(f"{path}: binary data, not a text map")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ValueError(f"{path}:{line}: not UTF-8 text (byte {exc.start})") from None
    name = path.stem
    if path.suffix.lower() == ".map" or text.lstrip().startswith("type"):
        return parse_movingai(text, str(path), start, goal, name)
    return parse_text(text, str(path), name)
