"""Grid maps: the GridMap type, built-in layouts, text and Moving AI parsing, shortest paths."""

from __future__ import annotations

import heapq
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

Cell = tuple[int, int]

MAX_SIZE = 512
"""Largest accepted N: a bigger map is almost certainly a typo, and would not fit a physics scene."""

NEIGHBOURS: tuple[Cell, ...] = ((0, 1), (0, -1), (-1, 0), (1, 0))

TEXT_FREE, TEXT_OBSTACLE, TEXT_START, TEXT_GOAL = ".", "#", "S", "G"
AGENT_PREFIX = "agent:"
"""A line `agent: sx,sy gx,gy` after the grid adds a drone (docs: the multi-drone world)."""
MOVINGAI_PASSABLE = frozenset(".GS")
MOVINGAI_BLOCKED = frozenset("@OTW")


@dataclass(frozen=True)
class GridMap:
    """An N×N map: obstacle cells, a start and a goal; validated on construction."""

    size: int
    obstacles: frozenset[Cell]
    start: Cell
    goal: Cell
    name: str = field(default="", compare=False)
    agents: tuple[tuple[Cell, Cell], ...] = ()
    """The (start, goal) of each drone named by `agent:` lines; empty for a one-drone map."""

    def __post_init__(self) -> None:
        if isinstance(self.size, bool) or not isinstance(self.size, (int, np.integer)):
            raise ValueError(f"map size must be an integer, got {self.size!r}")
        if self.size < 2:
            raise ValueError(f"map size must be at least 2, got {self.size}")
        if self.size > MAX_SIZE:
            raise ValueError(f"map size {self.size} exceeds the maximum {MAX_SIZE}")
        object.__setattr__(self, "size", int(self.size))
        obstacles = frozenset(_as_cell(c, "obstacle") for c in self.obstacles)
        object.__setattr__(self, "obstacles", obstacles)
        object.__setattr__(self, "start", _as_cell(self.start, "start"))
        object.__setattr__(self, "goal", _as_cell(self.goal, "goal"))
        for cell in obstacles:
            if not self.in_bounds(cell):
                raise ValueError(f"obstacle {cell} lies outside the {self.size}x{self.size} grid")
        self.check_pair(self.start, self.goal)
        agents = tuple(
            (_as_cell(s, "agent start"), _as_cell(g, "agent goal")) for s, g in self.agents
        )
        object.__setattr__(self, "agents", agents)
        for i, (s, g) in enumerate(agents):
            self.check_agent(s, g, agents[:i])

    def check_agent(self, start: Cell, goal: Cell, others: Iterable[tuple[Cell, Cell]]) -> None:
        """check_pair, and ValueError when the start or goal is another drone's."""
        self.check_pair(start, goal)
        for s, g in others:
            if s == start:
                raise ValueError(f"two drones start in {start}")
            if g == goal:
                raise ValueError(f"two drones have the goal {goal}")

    def in_bounds(self, cell: Cell) -> bool:
        """Whether a cell lies inside the grid."""
        return 0 <= cell[0] < self.size and 0 <= cell[1] < self.size

    def is_free(self, cell: Cell) -> bool:
        """Whether a cell lies inside the grid and holds no obstacle."""
        return self.in_bounds(cell) and cell not in self.obstacles

    def check_pair(self, start: Cell, goal: Cell) -> None:
        """Raise ValueError unless start/goal are inside, free, distinct and connected."""
        for label, cell in (("start", start), ("goal", goal)):
            if not self.in_bounds(cell):
                raise ValueError(f"{label} {cell} lies outside the {self.size}x{self.size} grid")
            if cell in self.obstacles:
                raise ValueError(f"{label} {cell} is on an obstacle")
        if start == goal:
            raise ValueError(f"start and goal are the same cell {start}")
        if bfs_path(self, start, goal) is None:
            raise ValueError(f"goal {goal} is not reachable from start {start}")

    def with_start_goal(self, start: Cell | None = None, goal: Cell | None = None) -> GridMap:
        """A copy with another start and/or goal (validated)."""
        return GridMap(
            self.size,
            self.obstacles,
            self.start if start is None else start,
            self.goal if goal is None else goal,
            self.name,
            self.agents,
        )

    def occupancy(self) -> np.ndarray:
        """Boolean array indexed [y, x], True where an obstacle stands."""
        occ = np.zeros((self.size, self.size), dtype=bool)
        for x, y in self.obstacles:
            occ[y, x] = True
        return occ

    def free_cells(self) -> list[Cell]:
        """All free cells, row by row from the south."""
        return [
            (x, y)
            for y in range(self.size)
            for x in range(self.size)
            if (x, y) not in self.obstacles
        ]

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
        """Free 4-connected neighbours of a cell."""
        x, y = cell
        for dx, dy in NEIGHBOURS:
            nxt = (x + dx, y + dy)
            if self.is_free(nxt):
                yield nxt

    def to_text(self) -> str:
        """The ASCII text format (first line = northernmost row)."""
        rows = []
        for y in range(self.size - 1, -1, -1):
            row = []
            for x in range(self.size):
                c = (x, y)
                if c == self.start:
                    row.append(TEXT_START)
                elif c == self.goal:
                    row.append(TEXT_GOAL)
                elif c in self.obstacles:
                    row.append(TEXT_OBSTACLE)
                else:
                    row.append(TEXT_FREE)
            rows.append("".join(row))
        rows += [f"{AGENT_PREFIX} {s[0]},{s[1]} {g[0]},{g[1]}" for s, g in self.agents]
        return "\n".join(rows) + "\n"

    def to_dict(self) -> dict:
        """JSON-ready description (size, obstacles, start, goal, optimal_length)."""
        return {
            "name": self.name,
            "size": self.size,
            "obstacles": sorted([list(c) for c in self.obstacles]),
            "start": list(self.start),
            "goal": list(self.goal),
            "optimal_length": optimal_length(self),
        }


def _as_cell(value: object, label: str) -> Cell:
    try:
        x, y = value  # type: ignore[misc]
    except (TypeError, ValueError):
        raise ValueError(f"{label} must be an (x, y) pair, got {value!r}") from None
    for v in (x, y):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise ValueError(f"{label} must have integer coordinates, got {value!r}")
    return int(x), int(y)


# ---------------------------------------------------------------- shortest paths


def astar_path(
    grid: GridMap, start: Cell | None = None, goal: Cell | None = None
) -> list[Cell] | None:
    """A* on the 4-connected grid (Manhattan heuristic): the cells from start to goal, or None."""
    start = grid.start if start is None else start
    goal = grid.goal if goal is None else goal
    gx, gy = goal

    def h(c: Cell) -> int:
        return abs(c[0] - gx) + abs(c[1] - gy)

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


def bfs_path(
    grid: GridMap, start: Cell | None = None, goal: Cell | None = None
) -> list[Cell] | None:
    """Breadth-first shortest path on the 4-connected grid, or None when unreachable."""
    start = grid.start if start is None else start
    goal = grid.goal if goal is None else goal
    return _bfs(grid.size, grid.obstacles, start, goal)


def _bfs(n: int, obstacles: frozenset[Cell], start: Cell, goal: Cell) -> list[Cell] | None:
    parent: dict[Cell, Cell] = {}
    seen = {start}
    queue = deque([start])
    while queue:
        cell = queue.popleft()
        if cell == goal:
            return _unwind(parent, start, goal)
        x, y = cell
        for dx, dy in NEIGHBOURS:
            nxt = (x + dx, y + dy)
            if 0 <= nxt[0] < n and 0 <= nxt[1] < n and nxt not in obstacles and nxt not in seen:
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


def optimal_length(grid: GridMap, start: Cell | None = None, goal: Cell | None = None) -> int:
    """Number of moves on the A* shortest path (ValueError when unreachable)."""
    path = astar_path(grid, start, goal)
    if path is None:
        raise ValueError(f"goal {goal or grid.goal} is not reachable from {start or grid.start}")
    return len(path) - 1


def path_actions(path: list[Cell]) -> list[int]:
    """The action indices (0 up, 1 down, 2 left, 3 right) that fly a cell path."""
    actions = []
    for (x0, y0), (x1, y1) in zip(path, path[1:]):
        actions.append(NEIGHBOURS.index((x1 - x0, y1 - y0)))
    return actions


def dead_ends(grid: GridMap) -> list[Cell]:
    """Free cells with exactly one free neighbour (cul-de-sacs), other than start and goal."""
    return [
        c
        for c in grid.free_cells()
        if c not in (grid.start, grid.goal) and len(list(grid.neighbours(c))) == 1
    ]


# ---------------------------------------------------------------- parsing


def parse_text(text: str, source: str = "<text>", name: str = "") -> GridMap:
    """Parse the ASCII format (`.` free, `#` obstacle, `S`, `G`, then `agent:` lines; north first)."""
    lines = [ln.rstrip("\r") for ln in text.split("\n")]
    while lines and (lines[-1].startswith(AGENT_PREFIX) or not lines[-1].strip()):
        lines.pop()
    agent_lines = [
        (i, line.strip())
        for i, line in enumerate(text.split("\n")[len(lines) :], len(lines) + 1)
        if line.strip()
    ]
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
    grid = _build(n, obstacles, start, goal, where, name)
    for i, (s, g) in enumerate(agents):
        try:
            grid.check_agent(s, g, agents[:i])
        except ValueError as exc:
            raise ValueError(f"{source}:{agent_lines[i][0]}: {exc}") from None
    return GridMap(n, grid.obstacles, start, goal, name, tuple(agents))


def _parse_agent(line: str, where: str) -> tuple[Cell, Cell]:
    parts = line[len(AGENT_PREFIX) :].split()
    try:
        if len(parts) != 2:
            raise ValueError
        start, goal = (tuple(int(v) for v in p.split(",")) for p in parts)
        return _as_cell(start, "start"), _as_cell(goal, "goal")
    except ValueError:
        raise ValueError(f"{where}: expected 'agent: sx,sy gx,gy', got {line!r}") from None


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
    n: int, obstacles: set[Cell], start: Cell, goal: Cell, source: str, name: str
) -> GridMap:
    try:
        return GridMap(n, frozenset(obstacles), start, goal, name)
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

BUILTIN_TEXT = {"paper10": PAPER10, "physics5": PHYSICS5}
BUILTIN_DESCRIPTIONS = {
    "paper10": "10x10, 18 pillars, start (0,0), goal (9,9); A* 22 moves (Manhattan 18), two dead ends",
    "open10": "10x10 without obstacles, start (0,0), goal (9,9)",
    "physics5": "5x5, 4 pillars, start (0,0), goal (4,4): small enough to train in physics",
    "random:N:DENSITY:SEED": "N x N with about DENSITY of the cells blocked, solvable, seeded",
}


def builtin_names() -> list[str]:
    """Names accepted by load_map besides file paths."""
    return list(BUILTIN_DESCRIPTIONS)


def random_map(n: int, density: float, seed: int, max_tries: int = 1000) -> GridMap:
    """A solvable N×N map with about `density` of the cells blocked, start (0,0), goal (N-1,N-1)."""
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
            return GridMap(n, obstacles, start, goal, f"random:{n}:{density:g}:{seed}")
    raise ValueError(f"no solvable {n}x{n} map with density {density} in {max_tries} tries")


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
        elif text_spec.startswith("random:"):
            grid = _random_from_spec(text_spec)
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
    if len(parts) != 4:
        raise ValueError(f"random map spec must be random:N:DENSITY:SEED, got {spec!r}")
    try:
        n, density, seed = int(parts[1]), float(parts[2]), int(parts[3])
    except ValueError:
        raise ValueError(f"random map spec must be random:N:DENSITY:SEED, got {spec!r}") from None
    try:
        return random_map(n, density, seed)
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
